"""deploy(): nothing auxiliary survives, outputs are unchanged, sampling never touches aux parts."""

import pytest
import torch

import futureduet as fd
from futureduet.configs.presets import miniature

AUX_PREFIXES = ("dpt_decoder.", "wrist_predictor.", "codec.vae.decoder.", "codec.vae.post_quant_conv.")


@pytest.mark.parametrize("cfg", [fd.get_config("tiny"), miniature(fd.get_config("paper-robotwin"))], ids=["tiny", "robotwin"])
def test_deploy_prunes_and_preserves_outputs(cfg):
    torch.manual_seed(0)
    model = cfg.create_model().eval()
    full_keys = set(model.state_dict())
    assert any(k.startswith(AUX_PREFIXES) for k in full_keys)
    obs = cfg.fake_observation(2)
    noise = torch.randn(2, cfg.horizon, cfg.action_dim, generator=torch.Generator().manual_seed(0))

    called = []
    hooks = [m.register_forward_hook(lambda *_: called.append(1))
             for part in (model.dpt_decoder, model.wrist_predictor, getattr(getattr(model.codec, "vae", None), "decoder", None))
             if part is not None for m in part.modules()]
    before = model.sample_actions(obs, noise=noise)
    assert not called, "sample_actions called an auxiliary module"
    for h in hooks:
        h.remove()

    deployed = model.deploy()
    keys = set(deployed.state_dict())
    assert not [k for k in keys if k.startswith(AUX_PREFIXES)]
    assert deployed.dpt_decoder is None and deployed.wrist_predictor is None
    assert keys < full_keys
    after = deployed.sample_actions(obs, noise=noise)
    assert torch.equal(before, after)
    with pytest.raises(RuntimeError, match="deployed"):
        deployed.compute_loss(cfg.fake_batch(1))
    assert model.dpt_decoder is not None  # deploy() copied by default


def test_deployed_futureduet_keeps_the_wrist_pathway():
    m = fd.get_config("tiny").create_model().deploy()
    for part in ("wrist_encoder", "task_adapter", "interaction_adapter", "duet_interface"):
        assert getattr(m, part) is not None


def test_heavy_encoder_variant_deploys_its_teacher():
    m = fd.get_config("tiny-heavy-encoder").create_model().deploy()
    assert any(k.startswith("wrist_encoder.teacher.") for k in m.state_dict())


def test_deployed_heavy_encoder_reads_the_teachers_unpooled_tokens():
    """The teacher's 4x4 (tiny: 2x2) pooling is for the offline cache only; deployed, the heavy
    encoder hands every teacher token to A_int."""
    torch.manual_seed(0)
    cfg = fd.get_config("tiny-heavy-encoder")
    enc = cfg.create_model().deploy().wrist_encoder
    w, t = cfg.wrist, cfg.wrist.teacher
    wrist = cfg.fake_observation(2)["wrist_images"]
    h_w = enc(wrist)
    per_view = (w.history // t.tubelet_size) * (t.crop_size // t.patch_size) ** 2
    assert per_view > (w.history // t.tubelet_size) * t.pool_grid[0] * t.pool_grid[1]
    assert h_w.shape == (2, w.num_views * per_view, w.encoder_dim)
    raw = enc.teacher.tokens(wrist.flatten(0, 1)).flatten(1, 3)  # (B*V, N, D_t)
    z = torch.nn.functional.layer_norm(raw, raw.shape[-1:])
    want = enc.norm((enc.proj(z).unflatten(0, (2, w.num_views)) + enc.view_embed).flatten(1, 2))
    torch.testing.assert_close(h_w, want)
