"""A convolutional spatial-softmax variant of the online wrist encoder E^w_omega.

Not in the paper or Fast-WAM (off in every preset: `wrist.online_arch = "tubelet_vit"`). Measured
on the embedded benchmark (docs/recipe.md): the tiny tubelet ViT cuts a 64 x 64 wrist frame into
4 x 4 patches of 16 px, and push's action chunks do not change when its wrist frames are
swapped between episodes, so where the puck sits in the wrist view does not reach the actions.
This is the small-data visuomotor encoder of Levine et al. (2016), robomimic and Diffusion Policy:
a few convolutions at full resolution, then per feature map a spatial softmax whose expected
(x, y) is a position the downstream layers read as a number. Each keypoint of each history frame
becomes one token (its position's Fourier features plus the map's softmax-weighted feature
vector), with learned keypoint, frame and view embeddings; the same transformer layers as the ViT
then let frames and views attend to each other. The output has the ViT's shape, so the
interaction adapter, the wrist predictor and deployment are unchanged. Screened on mw-quick
(docs/recipe.md, row 20): level with the ViT, and push still does not read the wrist.

Legend: B batch, V wrist views, T history frames, K keypoints per frame, C trunk channels,
d_w encoder width.
"""

from __future__ import annotations

import torch
from einops import rearrange
from torch import nn

from futureduet.configs.schema import WristConfig
from futureduet.models.scene_keypoints import fourier_positions, token_coordinates
from futureduet.models.wrist_encoder import check_wrist_images, transformer_layers


def _conv(c_in: int, c_out: int, kernel: int, stride: int) -> nn.Sequential:
    groups = 8 if c_out % 8 == 0 else 1
    return nn.Sequential(nn.Conv2d(c_in, c_out, kernel, stride, kernel // 2), nn.GroupNorm(groups, c_out), nn.GELU())


class KeypointWristEncoder(nn.Module):
    def __init__(self, cfg: WristConfig, num_freqs: int = 4):
        super().__init__()
        self.cfg = cfg
        d, c, k = cfg.encoder_dim, cfg.cnn_channels, cfg.keypoints
        h, w = cfg.image_size
        # Two stride-2 convolutions: a 64 x 64 frame gives 16 x 16 maps (4 px cells, not 16 px).
        self.trunk = nn.Sequential(_conv(3, c, 5, 2), _conv(c, c, 3, 2), _conv(c, c, 3, 1))
        self.map_size = ((h + 1) // 2 + 1) // 2, ((w + 1) // 2 + 1) // 2
        self.register_buffer("coords", token_coordinates(self.map_size), persistent=False)
        self.register_buffer("freqs", torch.pi * 2.0 ** torch.arange(num_freqs).float(), persistent=False)
        self.heat = nn.Conv2d(c, k, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))  # learned sharpness of the maps
        self.embed = nn.Linear(2 + 4 * num_freqs + c, d)
        self.keypoint_embed = nn.Parameter(torch.randn(1, 1, 1, k, d) * 0.02)
        self.frame_embed = nn.Parameter(torch.randn(1, 1, cfg.history, 1, d) * 0.02)
        self.view_embed = nn.Parameter(torch.randn(1, cfg.num_views, 1, 1, d) * 0.02)
        self.layers = transformer_layers(d, cfg.encoder_heads, cfg.encoder_layers)
        self.norm = nn.LayerNorm(d)
        self.tokens_per_view = cfg.history * k
        self.out_dim = d

    def keypoints(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """frames (N, 3, h, w) -> positions (N, K, 2) as (row, column) in [-1, 1], and the
        softmax-weighted trunk features (N, K, C)."""
        feats = self.trunk(frames.to(self.heat.weight.dtype))  # (N, C, h', w')
        if tuple(feats.shape[-2:]) != self.map_size:
            raise ValueError(f"wrist keypoints: trunk maps {tuple(feats.shape[-2:])}, expected {self.map_size}")
        logits = self.heat(feats).flatten(2)  # (N, K, L)
        attn = (logits.float() * self.log_temperature.exp()).softmax(-1)
        xy = attn @ self.coords  # (N, K, L) @ (L, 2)
        what = attn @ feats.flatten(2).transpose(1, 2).float()  # (N, K, C)
        return xy, what

    def forward(self, wrist: torch.Tensor) -> torch.Tensor:
        """wrist (B, V, T, 3, h, w) in [-1, 1] -> H^w (B, V*T*K, d_w)."""
        b, v = wrist.shape[:2]
        check_wrist_images(wrist, self.cfg)
        xy, what = self.keypoints(rearrange(wrist, "b v t c h w -> (b v t) c h w"))
        tok = torch.cat([fourier_positions(xy, self.freqs), what], dim=-1)
        tok = self.embed(tok.to(self.embed.weight.dtype))
        tok = rearrange(tok, "(b v t) k d -> b v t k d", b=b, v=v)
        tok = tok + self.keypoint_embed + self.frame_embed + self.view_embed[:, :v]
        return self.norm(self.layers(tok.flatten(1, 3)))
