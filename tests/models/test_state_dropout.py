"""State dropout: a dropped sample's action loss does not depend on its state; off draws nothing."""

import dataclasses

import pytest
import torch

import futureduet as fd
from futureduet.models.fake_data import fake_batch


def _model(p: float):
    cfg = fd.get_config("tiny")
    cfg = dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, state_dropout=p)).validate()
    torch.manual_seed(0)
    return cfg.create_model()


def _act_loss(model, batch, seed=0):
    with torch.no_grad():
        return model.compute_loss(batch, torch.Generator().manual_seed(seed))["act"]


def test_dropped_states_do_not_reach_the_action_loss():
    model = _model(0.999)  # every sample dropped at this generator seed (drawn: rand >= 0.999 is kept)
    batch = fake_batch(model.cfg, batch_size=2, seed=0)
    moved = dict(batch, state=batch["state"] + 5.0)
    assert torch.equal(_act_loss(model, batch), _act_loss(model, moved))
    model.cfg = dataclasses.replace(model.cfg, action=dataclasses.replace(model.cfg.action, state_dropout=0.0))
    assert not torch.equal(_act_loss(model, batch), _act_loss(model, moved))  # off: the state counts


def test_some_samples_are_kept_and_deployment_always_sees_the_state():
    model = _model(0.5)
    batch = fake_batch(model.cfg, batch_size=8, seed=0)
    g = torch.Generator().manual_seed(3)
    model.compute_loss(batch, g)["total"].backward()
    assert model.proprio_proj.weight.grad.abs().sum() > 0  # kept samples still train the state token
    dep = model.deploy()
    obs = {k: v[:1] for k, v in batch.items() if k in ("text_embeds", "text_mask", "state")}
    ctx = dep._text_context(obs["text_embeds"], obs["text_mask"], obs["state"])
    assert ctx[0, -1].abs().sum() > 0


def test_off_draws_the_same_random_stream_as_before():
    # p = 0 must not draw from the generator: runs without it keep their golden numbers.
    a, b = _model(0.0), _model(0.0)
    batch = fake_batch(a.cfg, batch_size=2, seed=0)
    g1, g2 = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    with torch.no_grad():
        a.compute_loss(batch, g1), b.compute_loss(batch, g2)
    assert torch.equal(g1.get_state(), g2.get_state())
    g3 = torch.Generator().manual_seed(0)
    with torch.no_grad():
        _model(0.5).compute_loss(batch, g3)
    assert not torch.equal(g1.get_state(), g3.get_state())


@pytest.mark.parametrize("p", [-0.1, 1.0])
def test_out_of_range_is_refused(p):
    cfg = fd.get_config("tiny")
    with pytest.raises(Exception, match=r"state_dropout must be in \[0, 1\)"):
        dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, state_dropout=p)).validate()
