"""delta_k: sampled by default (the paper), fixed as a switch; the decoder is told which offset it
predicts, and a batch without (or with impossible) offsets is refused with a clear error."""

import dataclasses

import pytest
import torch

import futureduet as fd


def _fixed(cfg):
    return cfg.replace(aux=dataclasses.replace(cfg.aux, offset_sampling="fixed")).validate()


@pytest.mark.parametrize("name", ["tiny", "tiny-bimanual", "paper-robotwin", "paper-libero"])
def test_presets_sample_offsets(name):
    cfg = fd.get_config(name)
    assert cfg.samples_offsets
    s, tf = cfg.video_stride, cfg.codec.temporal_factor
    # every video frame a future latent frame folds, the last of which is the fixed offset
    assert [c[-1] for c in cfg.future_offset_choices] == list(cfg.future_offsets)
    assert all(len(c) == tf and c[1] - c[0] == s for c in cfg.future_offset_choices)


def test_fixed_switch_keeps_the_offset_blind_decoder():
    cfg = _fixed(fd.get_config("tiny"))
    model = cfg.create_model()
    assert model.dpt_decoder.offset_embed is None
    batch = cfg.fake_batch(2)
    assert "aux_offsets" not in batch
    assert torch.isfinite(model.compute_loss(batch)["mask"])


def test_sampled_maps_depend_on_the_offset_asked_for():
    torch.manual_seed(0)
    cfg = fd.get_config("tiny")
    model = cfg.create_model()
    with torch.no_grad():
        model.dpt_decoder.offset_embed.weight.normal_()
    batch = cfg.fake_batch(2)
    g = torch.Generator
    a = model.training_predictions(batch, g().manual_seed(0))["maps"]["mask"]
    again = model.training_predictions(batch, g().manual_seed(0))["maps"]["mask"]
    choices = torch.tensor(cfg.future_offset_choices)
    other = dict(batch, aux_offsets=torch.where(batch["aux_offsets"] == choices[:, 0], choices[:, 1], choices[:, 0]))
    b = model.training_predictions(other, g().manual_seed(0))["maps"]["mask"]
    torch.testing.assert_close(a, again)
    assert (a - b).abs().amax(dim=(2, 3, 4)).min() > 0  # every (sample, k) map changed


def test_the_mask_loss_trains_the_offset_embedding():
    cfg = fd.get_config("tiny")
    model = cfg.create_model()
    model.compute_loss(cfg.fake_batch(4), torch.Generator().manual_seed(0))["mask"].backward()
    assert model.dpt_decoder.offset_embed.weight.grad.abs().sum() > 0


def test_bad_offsets_are_refused():
    cfg = fd.get_config("tiny")
    model = cfg.create_model()
    batch = cfg.fake_batch(2)
    with pytest.raises(KeyError, match="aux_offsets"):
        model.compute_loss({k: v for k, v in batch.items() if k != "aux_offsets"})
    with pytest.raises(TypeError, match="integer"):
        model.compute_loss(dict(batch, aux_offsets=batch["aux_offsets"].float()))
    with pytest.raises(ValueError, match="outside the choices"):
        model.compute_loss(dict(batch, aux_offsets=batch["aux_offsets"] + 1))


def test_a_config_saved_before_the_switch_reads_as_fixed():
    cfg = fd.get_config("tiny")
    old = cfg.to_dict()
    del old["aux"]["offset_sampling"]
    back = fd.FutureDuetConfig.from_dict(old)
    assert back.aux.offset_sampling == "fixed" and not back.samples_offsets
    assert fd.FutureDuetConfig.from_dict(cfg.to_dict()) == cfg
