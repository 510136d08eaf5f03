"""Every preset, at tiny size, builds and runs both verbs with the documented shapes."""

import pytest
import torch

import futureduet as fd
from futureduet.configs.presets import miniature
from futureduet.models.futureduet import LOSS_KEYS

PRESETS = ["tiny", "tiny-bimanual", "fastwam-tiny", "tiny-heavy-encoder", "paper-robotwin", "paper-libero",
           "fastwam-robotwin", "fastwam-libero"]


def _small(name):
    cfg = fd.get_config(name)
    return cfg if name.startswith(("tiny", "fastwam-tiny")) else miniature(cfg)


@pytest.mark.parametrize("name", PRESETS)
def test_loss_and_sampling_shapes(name):
    torch.manual_seed(0)
    cfg = _small(name)
    model = cfg.create_model()
    losses = model.compute_loss(cfg.fake_batch(2), generator=torch.Generator().manual_seed(0))
    assert set(losses) == set(LOSS_KEYS)
    assert all(v.ndim == 0 and torch.isfinite(v) for v in losses.values())
    for term in LOSS_KEYS[1:]:
        assert (float(losses[term].detach()) > 0) == (term in model.active_loss_terms()), term
    actions = model.sample_actions(cfg.fake_observation(2), num_steps=2)
    assert actions.shape == (2, cfg.horizon, cfg.action_dim) and torch.isfinite(actions).all()


def test_parts_follow_the_variant():
    m = fd.get_config("tiny").create_model()
    for part in ("video_dit", "action_dit", "wrist_encoder", "task_adapter", "interaction_adapter",
                 "duet_interface", "dpt_decoder", "wrist_predictor"):
        assert getattr(m, part) is not None, part
    base = fd.get_config("fastwam-tiny").create_model()
    for part in ("wrist_encoder", "task_adapter", "interaction_adapter", "duet_interface", "dpt_decoder",
                 "wrist_predictor"):
        assert getattr(base, part) is None, part
    heavy = fd.get_config("tiny-heavy-encoder").create_model()
    assert heavy.wrist_predictor is None and hasattr(heavy.wrist_encoder, "teacher")


def test_bad_batch_names_the_key_and_shapes():
    cfg = fd.get_config("tiny")
    model = cfg.create_model()
    batch = cfg.fake_batch(2)
    batch["actions"] = batch["actions"][:, :5]
    with pytest.raises(ValueError, match=r"batch\['actions'\] has shape \(2, 5, 4\), expected \('B', 16, 4\)"):
        model.compute_loss(batch)
    obs = cfg.fake_observation(1)
    del obs["wrist_images"]
    with pytest.raises(KeyError, match="wrist_images"):
        model.sample_actions(obs)
