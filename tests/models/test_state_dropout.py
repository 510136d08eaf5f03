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


def test_only_an_active_dropout_draws_from_the_generator():
    # Off, the step's random stream is the one it always was (the golden test of train() pins its
    # numbers); on, the keep/drop draw comes after the noise draws, so it only adds to the stream.
    batch = fake_batch(_model(0.0).cfg, batch_size=2, seed=0)
    states = []
    for p in (0.0, 0.5):
        g = torch.Generator().manual_seed(0)
        with torch.no_grad():
            _model(p).compute_loss(batch, g)
        states.append(g.get_state())
    assert not torch.equal(states[0], states[1])


@pytest.mark.parametrize("p", [-0.1, 1.0])
def test_out_of_range_is_refused(p):
    cfg = fd.get_config("tiny")
    with pytest.raises(Exception, match=r"state_dropout must be in \[0, 1\)"):
        dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, state_dropout=p)).validate()
