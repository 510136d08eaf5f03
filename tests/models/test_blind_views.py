"""The blind control (action.blind_views): the blinded views reach neither the action loss nor the
deployed chunk; the other inputs still do, and a wrist-only blind needs a separate wrist."""

import dataclasses

import pytest
import torch

import futureduet as fd
from futureduet.configs.schema import ConfigError
from futureduet.models.fake_data import fake_batch, fake_observation


def _model(blind: str, preset: str = "tiny"):
    cfg = fd.get_config(preset)
    cfg = dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, blind_views=blind)).validate()
    torch.manual_seed(0)
    return cfg.create_model()


def _act_loss(model, batch):
    with torch.no_grad():
        return model.compute_loss(batch, torch.Generator().manual_seed(0))["act"]


def _other_views(batch: dict, keys: tuple[str, ...]) -> dict:
    """The same sample with other pixels (context latents / wrist frames) in the named inputs."""
    out = dict(batch)
    if "video_latents" in keys:  # only the clean context frame: the future is the video target
        lat = batch["video_latents"].clone()
        lat[:, :, :1] = torch.randn_like(lat[:, :, :1])
        out["video_latents"] = lat
    for k in keys:
        if k != "video_latents":
            out[k] = torch.rand_like(batch[k]) * 2 - 1
    return out


@pytest.mark.parametrize(
    ("blind", "hidden", "seen"),
    [
        ("all", ("video_latents", "wrist_images"), ()),
        ("main", ("video_latents",), ("wrist_images",)),
        ("wrist", ("wrist_images",), ("video_latents",)),
    ],
)
def test_blinded_views_do_not_reach_the_action_loss(blind, hidden, seen):
    model = _model(blind)
    batch = fake_batch(model.cfg, batch_size=2, seed=0)
    base = _act_loss(model, batch)
    assert torch.equal(base, _act_loss(model, _other_views(batch, hidden)))
    for k in seen:  # the views left open still count
        assert not torch.equal(base, _act_loss(model, _other_views(batch, (k,))))
    assert not torch.equal(base, _act_loss(model, dict(batch, state=batch["state"] + 5.0)))


def test_an_open_model_reads_both_views():
    # The check above can fail: without the control, other pixels move the action loss.
    model = _model("none")
    batch = fake_batch(model.cfg, batch_size=2, seed=0)
    base = _act_loss(model, batch)
    for k in ("video_latents", "wrist_images"):
        assert not torch.equal(base, _act_loss(model, _other_views(batch, (k,))))


def test_the_deployed_blind_chunk_ignores_the_images_and_reads_the_state():
    model = _model("all").deploy()
    obs = fake_observation(model.cfg, batch_size=1, seed=0)
    noise = torch.randn(1, model.cfg.horizon, model.cfg.action_dim, generator=torch.Generator().manual_seed(1))
    ref = model.sample_actions(obs, noise=noise)
    other = dict(obs, main_images=torch.rand_like(obs["main_images"]) * 2 - 1,
                 wrist_images=torch.rand_like(obs["wrist_images"]) * 2 - 1)
    assert torch.equal(ref, model.sample_actions(other, noise=noise))
    assert not torch.equal(ref, model.sample_actions(dict(obs, state=obs["state"] + 5.0), noise=noise))
    open_model = _model("none").deploy()
    assert not torch.equal(open_model.sample_actions(obs, noise=noise), open_model.sample_actions(other, noise=noise))


def test_the_baseline_can_be_blinded_too():
    model = _model("main", "fastwam-tiny")
    batch = fake_batch(model.cfg, batch_size=2, seed=0)
    assert torch.equal(_act_loss(model, batch), _act_loss(model, _other_views(batch, ("video_latents",))))


@pytest.mark.parametrize(("preset", "blind", "match"), [
    ("fastwam-tiny", "wrist", "needs the separate wrist pathway"),
    ("tiny", "eyes", "must be none, main, wrist or all"),
])
def test_invalid_blinds_are_refused(preset, blind, match):
    cfg = fd.get_config(preset)
    with pytest.raises(ConfigError, match=match):
        dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, blind_views=blind)).validate()
