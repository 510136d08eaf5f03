"""Spatial-softmax keypoints of the main view, as extra conditioning tokens of the action expert.

Not in the paper or Fast-WAM (off in every preset: `action.scene_keypoints = 0`). Measured on the
embedded benchmark (docs/recipe.md): the tiny action expert's joint attention over the context
tokens stays spread over the background, so its chunks do not depend on where the objects are.
A spatial softmax (Levine et al., 2016; the image encoders of robomimic and Diffusion Policy) is
the small-data remedy: each of K learned heat maps over the context-frame tokens H^m is turned
into its expected (row, column), a position the action expert reads as a number instead of
having to find it by attention.

Legend: B batch, L = h' * w' context tokens, D VideoDiT width, K keypoints, D_a action width.
"""

from __future__ import annotations

import torch
from torch import nn


def token_coordinates(grid: tuple[int, int]) -> torch.Tensor:
    """(h' * w', 2) row-major (row, column) of every token, each normalised to [-1, 1]."""
    h, w = int(grid[0]), int(grid[1])
    rows = torch.linspace(-1.0, 1.0, h) if h > 1 else torch.zeros(1)
    cols = torch.linspace(-1.0, 1.0, w) if w > 1 else torch.zeros(1)
    return torch.stack(torch.meshgrid(rows, cols, indexing="ij"), dim=-1).reshape(h * w, 2)


def fourier_positions(xy: torch.Tensor, freqs: torch.Tensor) -> torch.Tensor:
    """(..., 2) positions in [-1, 1] -> (..., 2 + 4F): the positions, then sin and cos of each at
    the F frequencies `freqs` (a smooth code an MLP can read finer than the raw number)."""
    ang = xy[..., None] * freqs  # (..., 2, F)
    return torch.cat([xy, ang.sin().flatten(-2), ang.cos().flatten(-2)], dim=-1)


class SceneKeypoints(nn.Module):
    """H^m (B, L, D) -> K tokens (B, K, D_a): per keypoint, a softmax over the L tokens, its
    expected (row, column), Fourier features of it through an MLP, plus a learned embedding of
    the keypoint's index (so the action expert knows which map each position came from)."""

    def __init__(self, in_dim: int, num_keypoints: int, out_dim: int, grid: tuple[int, int], num_freqs: int = 4):
        super().__init__()
        if num_keypoints < 1:
            raise ValueError(f"scene keypoints: need >= 1 keypoint, got {num_keypoints}")
        self.grid = (int(grid[0]), int(grid[1]))
        self.register_buffer("coords", token_coordinates(self.grid), persistent=False)
        self.register_buffer("freqs", torch.pi * 2.0 ** torch.arange(num_freqs).float(), persistent=False)
        self.norm = nn.LayerNorm(in_dim)
        self.heat = nn.Linear(in_dim, num_keypoints)
        self.log_temperature = nn.Parameter(torch.zeros(()))  # learned sharpness of the maps
        n_in = 2 + 4 * num_freqs
        self.encode = nn.Sequential(nn.Linear(n_in, out_dim), nn.GELU(), nn.Linear(out_dim, out_dim))
        self.index_embed = nn.Parameter(torch.randn(num_keypoints, out_dim) * 0.02)

    def heatmaps(self, h_m: torch.Tensor) -> torch.Tensor:
        """(B, L, D) -> (B, K, L) softmax over the tokens."""
        if h_m.shape[1] != self.coords.shape[0]:
            raise ValueError(f"scene keypoints: {h_m.shape[1]} context tokens, expected {self.coords.shape[0]} "
                             f"(a {self.grid[0]} x {self.grid[1]} token grid)")
        logits = self.heat(self.norm(h_m)).transpose(1, 2)  # (B, K, L)
        return (logits * self.log_temperature.exp()).softmax(-1)

    def positions(self, h_m: torch.Tensor) -> torch.Tensor:
        """(B, K, 2) expected (row, column) of each keypoint, in [-1, 1]."""
        return self.heatmaps(h_m).float() @ self.coords  # (B, K, L) @ (L, 2)

    def forward(self, h_m: torch.Tensor) -> torch.Tensor:
        feats = fourier_positions(self.positions(h_m), self.freqs)
        dtype = self.encode[0].weight.dtype
        return self.encode(feats.to(dtype)) + self.index_embed.to(dtype)
