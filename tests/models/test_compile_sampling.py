"""`FutureDuet.compile_sampling()`: the compiled Euler step agrees with eager within tolerance, and a
compiled model still deep-copies and deploys (the copies run eager)."""

import copy

import pytest
import torch

import futureduet as fd
from futureduet.models.futureduet import _COMPILED_VELOCITY


def _deployed(name="tiny"):
    torch.manual_seed(0)
    cfg = fd.get_config(name)
    return cfg, cfg.create_model().eval().deploy()


def test_compiled_model_copies_and_deploys_eager_without_compiling():
    cfg, model = _deployed()
    model.compile_sampling()  # lazy: nothing is compiled before the first call
    assert model in _COMPILED_VELOCITY
    twin = copy.deepcopy(model)
    assert twin not in _COMPILED_VELOCITY
    obs = cfg.fake_observation(1)
    noise = torch.randn(1, cfg.horizon, cfg.action_dim)
    model.compile_sampling(False)
    assert model not in _COMPILED_VELOCITY
    assert torch.equal(twin.sample_actions(obs, noise=noise), model.sample_actions(obs, noise=noise))
    assert twin.deploy() is not None


@pytest.mark.slow  # inductor compiles the step: about a minute on a 2-core CPU
@pytest.mark.parametrize("name", ["tiny", "fastwam-tiny"])
def test_compiled_sampling_matches_eager(name):
    cfg, model = _deployed(name)
    obs = cfg.fake_observation(2)
    noise = torch.randn(2, cfg.horizon, cfg.action_dim, generator=torch.Generator().manual_seed(1))
    eager = model.sample_actions(obs, noise=noise)
    model.compile_sampling()
    got = model.sample_actions(obs, noise=noise)
    again = model.sample_actions(obs, noise=noise)
    assert got.shape == eager.shape and torch.isfinite(got).all()
    torch.testing.assert_close(got, eager, atol=1e-5, rtol=1e-4)
    assert torch.equal(got, again)
    with model.capture_attention() as probe:  # the probe needs the eager step: it is used
        assert torch.equal(model.sample_actions(obs, noise=noise), eager)
    assert probe.stacked().numel() > 0
