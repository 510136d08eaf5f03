"""The lightweight online wrist encoder E^w_omega and the deployed-teacher variant.

E^w is a small tubelet ViT over all wrist views at once: each view's history (T frames) is cut into
tubelets x patches, a learned spatio-temporal position and a view embedding (left/right, or a single
wrist) are added, and a few transformer layers let the views attend to each other. It outputs
H^w_t (B, V*N_w, d_w). It is trained online by the action loss and, through P_psi, by the wrist
future objective; it is the only wrist module kept at deployment. `wrist.online_arch =
"spatial_softmax"` swaps it for a CNN + spatial-softmax encoder of the same output shape
(models/keypoint_wrist_encoder.py; not in the paper).

Legend: B batch, V wrist views, T history frames, N_w tokens per view, d_w encoder width.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from futureduet.configs.schema import WristConfig


def transformer_layers(dim: int, heads: int, layers: int) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(
        dim, heads, dim_feedforward=4 * dim, dropout=0.0, activation="gelu", batch_first=True, norm_first=True
    )
    return nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)


class OnlineWristEncoder(nn.Module):
    def __init__(self, cfg: WristConfig):
        super().__init__()
        self.cfg = cfg
        d, p, tb = cfg.encoder_dim, cfg.patch_size, cfg.tubelet_size
        h, w = cfg.image_size
        self.grid = (cfg.history // tb, h // p, w // p)
        self.tokens_per_view = self.grid[0] * self.grid[1] * self.grid[2]
        self.patch = nn.Conv3d(3, d, kernel_size=(tb, p, p), stride=(tb, p, p))
        self.pos = nn.Parameter(torch.randn(1, 1, self.tokens_per_view, d) * 0.02)
        self.view_embed = nn.Parameter(torch.randn(1, cfg.num_views, 1, d) * 0.02)
        self.layers = transformer_layers(d, cfg.encoder_heads, cfg.encoder_layers)
        self.norm = nn.LayerNorm(d)
        self.out_dim = d

    def forward(self, wrist: torch.Tensor) -> torch.Tensor:
        """wrist (B, V, T, 3, h, w) in [-1, 1] -> H^w (B, V*N_w, d_w)."""
        check_wrist_images(wrist, self.cfg)
        x = self.embed_tubelets(wrist)
        x = x + self.pos + self.view_embed[:, : wrist.shape[1]]
        x = self.layers(x.flatten(1, 2))
        return self.norm(x)

    def embed_tubelets(self, wrist: torch.Tensor) -> torch.Tensor:
        """(B, V, T, 3, h, w) -> (B, V, N_w, d_w): the tubelet Conv3d `self.patch`, computed as the
        matmul it is (stride = kernel, so tubelets do not overlap) on flattened tubelets. On CPU,
        oneDNN's Conv3d at these sizes costs ~0.8 ms per deployed call against ~0.2 for the matmul
        (3% of a bimanual tiny call; docs/performance.md); the weights stay the Conv3d's, so
        checkpoints load unchanged and `tests/models/test_wrist_encoder.py` checks it against it."""
        tb, p = self.cfg.tubelet_size, self.cfg.patch_size
        t, h, w = self.grid  # Conv3d drops a remainder that fills no whole tubelet: so does this crop
        x = wrist[:, :, : t * tb, :, : h * p, : w * p].to(self.patch.weight.dtype)
        # (c a p q): the flattening order of Conv3d's weight (out, c, kt, kh, kw)
        x = rearrange(x, "b v (t a) c (h p) (w q) -> b v (t h w) (c a p q)", a=tb, p=p, q=p)
        return F.linear(x, self.patch.weight.flatten(1), self.patch.bias)


class TeacherWristEncoder(nn.Module):
    """The paper's 'deployed heavy encoder' variant: the frozen video teacher reads the wrist history
    at deployment; only a linear projection and the view embeddings are trained. It reads the
    teacher's un-pooled tokens: the 4x4 pooling of the cached targets exists only to keep the cache
    small, and at deployment there is no cache (pooled, the teacher gave 32 tokens per view against
    E^w's 160 on the paper presets)."""

    def __init__(self, cfg: WristConfig):
        super().__init__()
        from futureduet.models.teacher import build_teacher

        self.cfg = cfg
        self.teacher = build_teacher(cfg.teacher)
        t = cfg.teacher
        self.tokens_per_view = (cfg.history // t.tubelet_size) * (t.crop_size // t.patch_size) ** 2
        self.proj = nn.Linear(t.hidden_size, cfg.encoder_dim)
        self.view_embed = nn.Parameter(torch.randn(1, cfg.num_views, 1, cfg.encoder_dim) * 0.02)
        self.norm = nn.LayerNorm(cfg.encoder_dim)
        self.out_dim = cfg.encoder_dim

    def forward(self, wrist: torch.Tensor) -> torch.Tensor:
        b, v = wrist.shape[:2]
        check_wrist_images(wrist, self.cfg)
        with torch.no_grad():
            z = self.teacher.encode_full(wrist.flatten(0, 1))  # (B*V, N, D_t), N = tokens_per_view
        z = self.proj(z.to(self.proj.weight.dtype)).unflatten(0, (b, v)) + self.view_embed[:, :v]
        return self.norm(z.flatten(1, 2))


def check_wrist_images(wrist: torch.Tensor, cfg: WristConfig) -> None:
    want = (cfg.num_views, cfg.history, 3, *cfg.image_size)
    if wrist.ndim != 6 or tuple(wrist.shape[1:]) != want:
        raise ValueError(f"wrist_images must be (B, {', '.join(map(str, want))}), got {tuple(wrist.shape)}")


def build_wrist_encoder(cfg: WristConfig) -> nn.Module:
    if cfg.encoder == "teacher":
        return TeacherWristEncoder(cfg)
    if cfg.online_arch == "spatial_softmax":
        from futureduet.models.keypoint_wrist_encoder import KeypointWristEncoder  # it imports this module

        return KeypointWristEncoder(cfg)
    return OnlineWristEncoder(cfg)
