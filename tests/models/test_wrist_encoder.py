"""The online wrist encoder's tubelet embedding is its Conv3d, computed as a matmul."""

import dataclasses

import pytest
import torch
from einops import rearrange

import futureduet as fd
from futureduet.models.wrist_encoder import OnlineWristEncoder


@pytest.mark.parametrize("preset, wrist", [
    ("tiny", {}),
    ("tiny-bimanual", {}),
    ("tiny", {"patch_size": 8, "history": 4, "tubelet_size": 2}),
    ("tiny", {"patch_size": 12, "history": 3, "tubelet_size": 2}),  # remainders Conv3d drops: 64 = 5 x 12 + 4, 3 = 2 + 1
])
def test_tubelet_embedding_equals_the_conv3d_it_replaces(preset, wrist):
    cfg = fd.get_config(preset)
    w = dataclasses.replace(cfg.wrist, **wrist)
    torch.manual_seed(0)
    enc = OnlineWristEncoder(w)
    x = torch.rand(2, w.num_views, w.history, 3, *w.image_size) * 2 - 1
    ref = enc.patch(rearrange(x, "b v t c h w -> (b v) c t h w"))  # (B*V, d, T', h', w')
    ref = rearrange(ref, "(b v) d t h w -> b v (t h w) d", v=w.num_views)
    got = enc.embed_tubelets(x)
    assert got.shape == ref.shape == (2, w.num_views, enc.tokens_per_view, w.encoder_dim)
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)
    # Gradients reach the same Conv3d weights (training uses the same path).
    got.square().sum().backward()
    g_lin = enc.patch.weight.grad.clone()
    enc.patch.weight.grad = None
    ref.square().sum().backward()  # the Conv3d's own graph, built above
    torch.testing.assert_close(g_lin, enc.patch.weight.grad, atol=1e-4, rtol=1e-4)
