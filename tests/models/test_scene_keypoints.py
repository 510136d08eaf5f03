"""Spatial-softmax scene keypoints: where a map peaks is the position the action expert gets."""

import dataclasses

import pytest
import torch

import futureduet as fd
from futureduet.models.scene_keypoints import SceneKeypoints, token_coordinates


def test_coordinates_are_row_major_and_span_minus_one_to_one():
    c = token_coordinates((2, 3))
    assert c.tolist() == [[-1, -1], [-1, 0], [-1, 1], [1, -1], [1, 0], [1, 1]]
    assert token_coordinates((1, 1)).tolist() == [[0.0, 0.0]]


def test_a_sharp_map_reports_the_token_it_peaks_on():
    torch.manual_seed(0)
    kp = SceneKeypoints(in_dim=8, num_keypoints=2, out_dim=16, grid=(4, 4))
    with torch.no_grad():  # keypoint 0 follows feature 0, keypoint 1 feature 1; no LayerNorm scaling games
        kp.norm.weight.fill_(1.0), kp.norm.bias.zero_()
        kp.heat.weight.zero_(), kp.heat.bias.zero_()
        kp.heat.weight[0, 0] = kp.heat.weight[1, 1] = 1.0
        kp.log_temperature.fill_(3.0)
    h = torch.zeros(2, 16, 8)
    h[0, 5, 0] = h[0, 14, 1] = 10.0  # sample 0: "object" 0 at (row 1, col 1), object 1 at (3, 2)
    h[1, 3, 0] = h[1, 12, 1] = 10.0  # sample 1: at (0, 3) and (3, 0)
    xy = kp.positions(h)
    want = token_coordinates((4, 4))[[5, 14, 3, 12]].view(2, 2, 2)
    torch.testing.assert_close(xy, want, atol=1e-3, rtol=0)
    out = kp(h)
    assert out.shape == (2, 2, 16) and torch.isfinite(out).all()
    assert not torch.allclose(out[0], out[1])  # a moved object is a different token
    with pytest.raises(ValueError, match="9 context tokens, expected 16"):
        kp(torch.zeros(1, 9, 8))


def test_keypoints_reach_the_action_expert_and_get_gradients():
    cfg = fd.get_config("tiny")
    cfg = dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, scene_keypoints=4)).validate()
    torch.manual_seed(0)
    model = cfg.create_model()
    from futureduet.models.fake_data import fake_batch

    batch = fake_batch(cfg, batch_size=2, seed=0)
    loss = model.compute_loss(batch, torch.Generator().manual_seed(0))["total"]
    loss.backward()
    kp = model.scene_keypoints
    assert kp.heat.weight.grad is not None and kp.heat.weight.grad.abs().sum() > 0
    assert kp.encode[0].weight.grad.abs().sum() > 0
    # Deployed, the keypoints stay: they are conditioning, not an auxiliary head.
    dep = model.deploy()
    assert dep.scene_keypoints is not None
    with pytest.raises(Exception, match="scene_keypoints must be >= 0"):
        dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, scene_keypoints=-1)).validate()
