"""The diagnostics hooks: attention capture and K/V intervention."""

import torch

import futureduet as fd


def _setup():
    torch.manual_seed(0)
    cfg = fd.get_config("tiny")
    return cfg, cfg.create_model().eval(), cfg.fake_observation(2), torch.randn(2, cfg.horizon, cfg.action_dim)


def test_attention_capture_of_the_last_two_blocks():
    cfg, model, obs, noise = _setup()
    plain = model.sample_actions(obs, num_steps=3, noise=noise)
    with model.capture_attention() as probe:
        out = model.sample_actions(obs, num_steps=3, noise=noise)
    assert torch.equal(plain, out)  # observing does not change the computation
    probs = probe.stacked()  # (steps, layers, B, heads, H, Lc)
    assert probs.shape == (3, 2, 2, cfg.video.num_attention_heads, cfg.horizon, cfg.tokens_per_latent_frame)
    total = probs.sum(-1)
    assert (total > 0).all() and (total < 1).all()  # the rest of the mass goes to action tokens


def test_kv_intervention():
    _, model, obs, noise = _setup()
    plain = model.sample_actions(obs, num_steps=2, noise=noise)
    with model.intervene_kv(torch.tensor([], dtype=torch.long)):
        assert torch.equal(model.sample_actions(obs, num_steps=2, noise=noise), plain)
    with model.intervene_kv(torch.arange(10, 30)):
        edited = model.sample_actions(obs, num_steps=2, noise=noise)
    assert not torch.allclose(edited, plain, atol=1e-5)
    with model.intervene_kv(torch.arange(10, 30), layers=(0,)):
        one = model.sample_actions(obs, num_steps=2, noise=noise)
    assert not torch.allclose(one, edited, atol=1e-6)
