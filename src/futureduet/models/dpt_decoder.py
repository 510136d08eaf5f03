"""Training-only DPT-style decoder over noisy intermediate VideoDiT features, with a mask head
(focal-Tversky) and a skeleton head (focal-Dice).

Reassemble: the future-frame main-view tokens of each selected VideoDiT block (with tiled views,
the wrist tiles are cut away first: the targets are maps of the main camera) become a feature map
at the main view's token grid (h', w'), projected and resampled to four scales (x4, x2, x1, x0.5), as in DPT.
Fusion: residual conv units merge the scales coarse to fine. Heads predict, for every future
latent frame k, interaction masks and skeleton maps at the raw offset delta_k, at `aux.map_size`.
With sampled offsets a latent frame folds several candidate frames, so the decoder is told which
one is asked for: a learned embedding of the slot (which of the folded video frames) is added to
the fused features before the heads.
The decoder shares its features across both heads, so both losses shape the same VideoDiT features.

Legend: B batch, K future latent frames, D VideoDiT width, h'/w' token grid, C_m/C_s map channels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from futureduet.configs.schema import AuxConfig


class ResidualConvUnit(nn.Module):
    def __init__(self, ch: int):
        super().__init__()
        self.conv1 = nn.Conv2d(ch, ch, 3, padding=1)
        self.conv2 = nn.Conv2d(ch, ch, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


class FusionBlock(nn.Module):
    def __init__(self, ch: int, with_skip: bool = True):
        super().__init__()
        # The coarsest block starts the chain and has no skip input: giving it a skip unit would
        # leave parameters without gradients (and force DDP's find_unused_parameters).
        self.skip_unit = ResidualConvUnit(ch) if with_skip else None
        self.unit = ResidualConvUnit(ch)
        self.out = nn.Conv2d(ch, ch, 1)

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None, size: tuple[int, int]) -> torch.Tensor:
        if skip is not None:
            if self.skip_unit is None:
                raise ValueError("this fusion block has no skip input")
            x = x + self.skip_unit(skip)
        return self.out(_resize(self.unit(x), size))


class Reassemble(nn.Module):
    """Token map (N, D, h', w') -> (N, features, s*h', s*w') for a scale s in {4, 2, 1, 1/2}."""

    def __init__(self, in_dim: int, mid: int, out: int, scale: float):
        super().__init__()
        self.proj = nn.Conv2d(in_dim, mid, 1)
        if scale >= 2:
            self.resample = nn.ConvTranspose2d(mid, mid, int(scale), stride=int(scale))
        elif scale == 1:
            self.resample = nn.Identity()
        else:
            self.resample = nn.Conv2d(mid, mid, 3, stride=2, padding=1)
        self.out = nn.Conv2d(mid, out, 3, padding=1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.resample(self.proj(x)))


class DPTDecoder(nn.Module):
    SCALES = (4.0, 2.0, 1.0, 0.5)

    def __init__(self, cfg: AuxConfig, in_dim: int, with_mask: bool, with_skeleton: bool, offset_slots: int = 0):
        super().__init__()
        n = len(cfg.dpt_layers)
        scales = self.SCALES[-n:] if n <= 4 else (4.0,) * (n - 3) + self.SCALES[1:]
        f = cfg.dpt_features
        self.map_size = tuple(cfg.map_size)
        self.reassemble = nn.ModuleList(
            Reassemble(in_dim, cfg.dpt_reassemble_dims[i], f, scales[i]) for i in range(n)
        )
        self.fusion = nn.ModuleList(FusionBlock(f, with_skip=i < n - 1) for i in range(n))
        self.mask_head = _head(f, cfg.mask_channels) if with_mask else None
        self.skeleton_head = _head(f, cfg.skeleton_channels) if with_skeleton else None
        self.offset_embed = None
        if offset_slots:
            # Zero init: training starts from the offset-blind decoder; the gradient still reaches it.
            self.offset_embed = nn.Embedding(offset_slots, f)
            nn.init.zeros_(self.offset_embed.weight)

    def forward(self, features: list[torch.Tensor], frames: int, grid: tuple[int, int],
                slots: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """features: per selected block, future tokens (B, K*h'*w', D); slots: (B, K) which folded
        frame each map is asked for (sampled offsets only) -> logits (B, K, C, H_m, W_m)."""
        if (slots is None) != (self.offset_embed is None):
            raise ValueError("the DPT decoder needs offset slots exactly when it samples offsets (aux.offset_sampling)")
        maps = [
            self.reassemble[i](rearrange(x, "b (k h w) d -> (b k) d h w", k=frames, h=grid[0], w=grid[1]))
            for i, x in enumerate(features)
        ]
        x = None
        for i in reversed(range(len(maps))):
            # The finest fusion upsamples x2 (DPT), but never beyond the requested map size.
            final = tuple(min(2 * s, m) for s, m in zip(maps[0].shape[-2:], self.map_size))
            size = maps[i - 1].shape[-2:] if i > 0 else final
            x = self.fusion[i](maps[i] if x is None else x, None if x is None else maps[i], size)
        if slots is not None:
            x = x + self.offset_embed(slots.flatten()).to(x.dtype)[:, :, None, None]  # (B*K, f, 1, 1)
        out = {}
        for name, head in (("mask", self.mask_head), ("skeleton", self.skeleton_head)):
            if head is not None:
                y = _resize(head(x), self.map_size)
                out[name] = rearrange(y, "(b k) c h w -> b k c h w", k=frames)
        return out


def _resize(x: torch.Tensor, size) -> torch.Tensor:
    """Bilinear resize; at the size x already has it is the identity (weights 1 and 0 exactly), so
    the call (and its backward) is skipped: the finest fusion and the heads run at the map size."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def _head(f: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(f, f // 2, 3, padding=1), nn.ReLU(), nn.Conv2d(f // 2, out, 1))
