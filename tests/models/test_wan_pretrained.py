"""A diffusers Wan checkpoint loads into VideoDiT, and the MoT re-implementation of its blocks
matches diffusers' own forward."""

import dataclasses

import pytest
import torch
from diffusers import WanTransformer3DModel

import futureduet as fd
from futureduet.models import mot


@pytest.fixture(scope="module")
def wan_dir(tmp_path_factory):
    cfg = fd.get_config("tiny")
    torch.manual_seed(0)
    wan = WanTransformer3DModel(**cfg.video.wan_kwargs())
    d = tmp_path_factory.mktemp("wan") / "transformer"
    wan.save_pretrained(d)
    return d, wan


def test_pretrained_wan_loads_without_missing_or_unexpected_keys(wan_dir):
    d, wan = wan_dir
    cfg = fd.get_config("tiny")
    cfg = dataclasses.replace(cfg, video=dataclasses.replace(cfg.video, pretrained_path=str(d)))
    model = cfg.create_model()
    info = model.video_dit.loading_info
    assert info["missing_keys"] == [] and info["unexpected_keys"] == []
    ours, ref = model.video_dit.wan.state_dict(), wan.state_dict()
    assert ours.keys() == ref.keys() and all(torch.equal(ours[k], ref[k]) for k in ref)
    rep = model.action_init_report
    assert rep["interpolated"] > 0 and rep["copied"] > 0


def test_mismatched_wan_checkpoint_is_refused(wan_dir):
    d, _ = wan_dir
    cfg = fd.get_config("tiny")
    bad = dataclasses.replace(cfg.video, pretrained_path=str(d), ffn_dim=512)
    with pytest.raises(ValueError, match="ffn_dim: checkpoint 256 vs config 512"):
        dataclasses.replace(cfg, video=bad).create_model()


def test_blocks_match_diffusers_forward_under_full_attention(wan_dir):
    _, wan = wan_dir
    cfg = fd.get_config("tiny")
    model = cfg.create_model()
    model.video_dit.wan.load_state_dict(wan.state_dict())
    vd = model.video_dit
    lat = torch.randn(1, 48, 2, 16, 16)
    text = torch.randn(1, 5, 384)
    t = torch.tensor([[300.0]]).expand(1, 2 * 64)
    ref = wan(lat, t, text, return_dict=False)[0]
    x = vd.patchify(lat)
    temb, proj = vd.time(t, x.dtype)
    rope = vd.rope(lat.shape, None)
    text_v = vd.text(text)
    for blk in vd.blocks:
        m = mot.modulation(blk, proj)
        q, k, v = mot.expert_qkv(blk, x, m, rope)
        x = mot.expert_finish(blk, x, torch.nn.functional.scaled_dot_product_attention(q, k, v), m, mot.cross_kv(blk, text_v))
    ours = vd.head(x, temb, 2, (16, 16))
    assert torch.allclose(ours, ref, atol=1e-5)


def test_position_features_start_at_zero_load_with_wan_and_mark_each_place(wan_dir):
    d, wan = wan_dir
    cfg = fd.get_config("tiny")
    assert cfg.video.position_features is False  # the paper presets and Fast-WAM: RoPE only
    on = dataclasses.replace(cfg.video, pretrained_path=str(d), position_features=True)
    model = dataclasses.replace(cfg, video=on).create_model()
    vd = model.video_dit
    info = vd.loading_info
    assert info["missing_keys"] == [] and info["unexpected_keys"] == []  # the features live outside `wan`
    lat = torch.randn(2, 48, 3, 16, 16)
    plain = wan.patch_embedding(lat).flatten(2).transpose(1, 2)
    torch.testing.assert_close(vd.patchify(lat), plain, rtol=0, atol=0)  # zero-initialised: Wan unchanged
    torch.manual_seed(1)
    with torch.no_grad():
        vd.position.proj.weight.normal_()
    added = (vd.patchify(lat) - plain).view(2, 3, 64, -1)  # (B, frames, 8 x 8 tokens, D)
    torch.testing.assert_close(added[:, 0], added[:, 2])  # one signal per place, every frame alike
    torch.testing.assert_close(added[0], added[1])  # and every sample alike
    flat = added[0, 0]
    dist = torch.cdist(flat, flat) + torch.eye(64) * 1e9
    assert dist.min() > 1e-3  # no two of the 64 places get the same signal
    # Normalised coordinates: the corner tokens of a 4 x 4 and an 8 x 8 grid get the same signal.
    small = vd.position((4, 4), None, torch.float32)
    big = vd.position((8, 8), None, torch.float32)
    torch.testing.assert_close(small[:, 0, 0], big[:, 0, 0])
    torch.testing.assert_close(small[:, -1, -1], big[:, -1, -1])
    # A config.json written before the field existed reads as "off".
    old = cfg.to_dict()
    del old["video"]["position_features"]
    assert type(cfg).from_dict(old).video.position_features is False


def test_position_features_survive_save_and_load(tmp_path):
    from futureduet.models.futureduet import FutureDuet

    cfg = fd.get_config("tiny")
    cfg = dataclasses.replace(cfg, video=dataclasses.replace(cfg.video, position_features=True))
    torch.manual_seed(0)
    model = cfg.create_model()
    with torch.no_grad():
        model.video_dit.position.proj.weight.normal_()
    model.save_pretrained(tmp_path / "ckpt")
    back = FutureDuet.from_pretrained(tmp_path / "ckpt")
    assert back.cfg.video.position_features is True
    torch.testing.assert_close(back.video_dit.position.proj.weight, model.video_dit.position.proj.weight,
                               rtol=0, atol=0)
