"""The spatial-softmax wrist encoder: a bright spot's place in the wrist frame is the position it
reports, its tokens have the ViT's layout, and the whole model trains, deploys and reloads with it."""

import dataclasses

import pytest
import torch

import futureduet as fd
from futureduet.configs.schema import ConfigError
from futureduet.models.fake_data import fake_batch
from futureduet.models.keypoint_wrist_encoder import KeypointWristEncoder
from futureduet.models.wrist_encoder import OnlineWristEncoder


def _cfg(**kw):
    cfg = fd.get_config("tiny")
    kw = {"online_arch": "spatial_softmax", **kw}
    return dataclasses.replace(cfg, wrist=dataclasses.replace(cfg.wrist, **kw)).validate()


def test_a_sharp_map_reports_where_the_spot_is():
    enc = KeypointWristEncoder(_cfg(keypoints=1).wrist)
    with torch.no_grad():  # the trunk reduced to "how red is this cell": a 4x4-pixel average of channel 0
        for block in enc.trunk:
            conv = block[0]
            conv.weight.zero_(), conv.bias.zero_()
            k = conv.kernel_size[0]
            conv.weight[0, 0, k // 2, k // 2] = 1.0
            block[1] = torch.nn.Identity()  # no per-group normalisation of the single live channel
            block[2] = torch.nn.Identity()
        enc.heat.weight.zero_(), enc.heat.bias.zero_()
        enc.heat.weight[0, 0] = 1.0
        enc.log_temperature.fill_(4.0)
    frames = -torch.ones(2, 3, 64, 64)
    frames[0, 0, 20, 44] = 30.0  # a spot sampled by the stride-4 trunk at map cell (5, 11)
    frames[1, 0, 56, 8] = 30.0  # and at (14, 2)
    xy, what = enc.keypoints(frames)
    coords = enc.coords.view(16, 16, 2)
    torch.testing.assert_close(xy[:, 0], torch.stack([coords[5, 11], coords[14, 2]]), atol=1e-2, rtol=0)
    assert what.shape == (2, 1, 32)


def test_tokens_have_the_vit_layout_and_depend_on_the_spot():
    cfg = _cfg()
    torch.manual_seed(0)
    enc = KeypointWristEncoder(cfg.wrist)
    w = cfg.wrist
    x = torch.rand(2, w.num_views, w.history, 3, *w.image_size) * 2 - 1
    out = enc(x)
    assert out.shape == (2, w.num_views * w.history * w.keypoints, w.encoder_dim) == (2, enc.tokens_per_view, 64)
    assert enc.out_dim == OnlineWristEncoder(w).out_dim
    y = x.clone()
    y[:, :, -1, :, 10:20, 30:40] = 1.0  # a bright patch appears in the current frame only
    assert not torch.allclose(enc(y), out)
    with pytest.raises(ValueError, match="wrist_images must be"):
        enc(x[..., :32])


def test_the_model_trains_through_it_and_deploys_and_reloads_with_it(tmp_path):
    cfg = _cfg()
    torch.manual_seed(0)
    model = cfg.create_model()
    assert isinstance(model.wrist_encoder, KeypointWristEncoder)
    assert model.wrist_predictor is not None  # still trained by the teacher's future latents
    loss = model.compute_loss(fake_batch(cfg, batch_size=2, seed=0), torch.Generator().manual_seed(0))
    loss["total"].backward()
    assert torch.isfinite(loss["wrist"]) and loss["wrist"] > 0
    enc = model.wrist_encoder
    for p in (enc.heat.weight, enc.trunk[0][0].weight, enc.embed.weight, enc.log_temperature):
        assert p.grad is not None and p.grad.abs().sum() > 0
    dep = model.deploy()
    assert dep.wrist_predictor is None and isinstance(dep.wrist_encoder, KeypointWristEncoder)
    dep.save_pretrained(tmp_path / "dep")
    back = fd.FutureDuet.from_pretrained(tmp_path / "dep")
    assert back.cfg.wrist.online_arch == "spatial_softmax"
    for k, v in dep.state_dict().items():
        torch.testing.assert_close(back.state_dict()[k], v)


def test_bad_settings_are_named():
    with pytest.raises(ConfigError, match="online_arch must be"):
        _cfg(online_arch="resnet")
    with pytest.raises(ConfigError, match="wrist.keypoints"):
        _cfg(keypoints=0)
    with pytest.raises(ConfigError, match="deploys the teacher instead"):
        _cfg(encoder="teacher", target="none")
