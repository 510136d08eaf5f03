"""Where each loss term's gradient goes (the paper's stop-gradient and shared-decoder claims)."""

import dataclasses

import pytest
import torch

import futureduet as fd


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    cfg = fd.get_config("tiny")
    return cfg.create_model(), cfg.fake_batch(2)


def _grad_norms(model, batch, term):
    model.zero_grad(set_to_none=True)
    losses = model.compute_loss(batch, generator=torch.Generator().manual_seed(1))
    losses[term].backward()
    out = {}
    for part in ("video_dit", "action_dit", "wrist_encoder", "task_adapter", "interaction_adapter",
                 "duet_interface", "dpt_decoder", "wrist_predictor"):
        grads = [p.grad.abs().sum() for p in getattr(model, part).parameters() if p.grad is not None]
        out[part] = float(sum(grads)) if grads else 0.0
    return out


def test_wrist_loss_stops_at_the_task_state(setup):
    g = _grad_norms(*setup, "wrist")
    assert g["video_dit"] == 0.0 and g["task_adapter"] == 0.0  # sg[S_task]
    assert g["action_dit"] == 0.0 and g["duet_interface"] == 0.0
    assert g["wrist_encoder"] > 0 and g["wrist_predictor"] > 0


@pytest.mark.parametrize("term", ["mask", "skeleton"])
def test_structured_targets_reach_videodit_through_the_dpt_decoder(setup, term):
    g = _grad_norms(*setup, term)
    assert g["video_dit"] > 0 and g["dpt_decoder"] > 0
    assert g["wrist_encoder"] == 0.0 and g["action_dit"] == 0.0


def test_action_loss_reaches_both_streams_through_the_duet_interface(setup):
    g = _grad_norms(*setup, "act")
    for part in ("action_dit", "video_dit", "duet_interface", "task_adapter", "interaction_adapter", "wrist_encoder"):
        assert g[part] > 0, part
    assert g["dpt_decoder"] == 0.0 and g["wrist_predictor"] == 0.0


def test_rgb_loss_trains_videodit_only(setup):
    g = _grad_norms(*setup, "rgb")
    assert g["video_dit"] > 0
    assert g["action_dit"] == 0.0 and g["wrist_encoder"] == 0.0 and g["duet_interface"] == 0.0


def _arm_configs():
    from futureduet.studies.specs import STUDIES

    out = {f"{s}/{a.name}": a.config("tiny") for s, st in STUDIES.items() for a in st.arms}
    out["tiny-bimanual"] = fd.get_config("tiny-bimanual")
    out["fastwam-tiny-bimanual"] = fd.get_config("fastwam-tiny-bimanual")
    # The training tests' small model lists each of its 2 blocks twice (4 decoder inputs): every
    # reassemble and fusion stage must still be reached.
    small = fd.get_config("tiny")
    out["tiny-2-layers-dpt-0101"] = small.replace(
        video=dataclasses.replace(small.video, num_layers=2), aux=dataclasses.replace(small.aux, dpt_layers=(0, 1, 0, 1))
    ).validate()
    return out


@pytest.mark.parametrize("name,cfg", list(_arm_configs().items()), ids=list(_arm_configs()))
def test_every_trainable_parameter_gets_a_gradient(name, cfg):
    """What lets training run DDP with find_unused_parameters=False (training/config.py): a parameter
    that no loss reaches would hang or fail DDP's gradient reduction."""
    torch.manual_seed(0)
    model = cfg.create_model().train()
    model.compute_loss(cfg.fake_batch(2), generator=torch.Generator().manual_seed(1))["total"].backward()
    unused = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert unused == []


def test_ddp_does_not_search_for_unused_parameters():
    from futureduet.training.config import TrainConfig

    assert TrainConfig.ddp_find_unused is False
