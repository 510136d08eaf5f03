"""Image preprocessing shared by the cache builder, the dataloader and `data show`.

One function turns stored frames into model images, so cached latents and the images the model
sees at training and at deployment go through the same resize.

Augmentation: the paper's base (Fast-WAM, both its LIBERO and RoboTwin data configs) uses none;
its train and val transforms are the same `ToTensor + Resize`, and we follow it by default. Two
optional switches, documented in docs/data.md:

* `WristAugment` (`train --augment-wrist`): random-shift crop + brightness jitter on the online
  wrist encoder's input only; it never touches cached targets.
* `MainViewShift` (`train --augment-main`): a random shift of the main view (the tiled image under
  the unified pathway, each tile on its own) applied to the cached pixel-codec latents, exact
  because that codec commutes with a shift (see the class), and to the mask / skeleton targets.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def to_model_images(frames: np.ndarray | torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> float32 (N, 3, h, w) in [-1, 1], bilinear with antialiasing."""
    x = torch.as_tensor(np.ascontiguousarray(frames)) if isinstance(frames, np.ndarray) else frames
    if x.ndim != 4 or x.shape[-1] != 3:
        raise ValueError(f"expected uint8 frames (N, H, W, 3), got {tuple(x.shape)}")
    x = x.permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)
    if tuple(x.shape[-2:]) != tuple(size):
        x = F.interpolate(x, size=tuple(size), mode="bilinear", antialias=True, align_corners=False).clamp_(-1, 1)
    return x


def resize_masks(masks: np.ndarray | torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(N, C, H, W) {0,1} -> (N, C, h, w) uint8 {0,1}; area-average then threshold at 0.5, so thin
    objects survive downsampling about as well as with nearest and without its aliasing."""
    x = torch.as_tensor(np.asarray(masks)).float()
    if tuple(x.shape[-2:]) != tuple(size):
        x = F.interpolate(x, size=tuple(size), mode="area" if x.shape[-1] >= size[1] else "nearest")
    return (x >= 0.5).to(torch.uint8)


class WristAugment:
    """Random shift (pad `pad` px by replication, crop back) + brightness/contrast jitter, the same
    draw for all frames of one sample so motion between history frames is preserved."""

    def __init__(self, pad: int = 4, brightness: float = 0.1, contrast: float = 0.1):
        self.pad, self.brightness, self.contrast = pad, brightness, contrast

    def __call__(self, x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        # x: (..., 3, h, w) in [-1, 1]
        h, w = x.shape[-2:]
        lead = x.shape[:-3]
        flat = x.reshape(-1, 3, h, w)
        if self.pad:
            flat = F.pad(flat, (self.pad,) * 4, mode="replicate")
            dy, dx = torch.randint(0, 2 * self.pad + 1, (2,), generator=gen).tolist()
            flat = flat[:, :, dy : dy + h, dx : dx + w]
        b = (torch.rand((), generator=gen) * 2 - 1) * self.brightness
        c = 1 + (torch.rand((), generator=gen) * 2 - 1) * self.contrast
        flat = ((flat - flat.mean()) * c + flat.mean() + b).clamp(-1, 1)
        return flat.reshape(*lead, 3, h, w)


def shift_image(x: torch.Tensor, dy: int, dx: int, mode: str = "replicate") -> torch.Tensor:
    """Move the content of (..., C, H, W) down by `dy` and right by `dx` pixels; the uncovered border
    repeats the edge (`replicate`, DrQ's random shift) or is 0 (`zeros`, for maps of what is there)."""
    if not (dy or dx):
        return x
    h, w = x.shape[-2:]
    p = max(abs(dy), abs(dx))
    lead = x.shape[:-3]
    flat = x.reshape(-1, *x.shape[-3:])
    flat = F.pad(flat, (p,) * 4, mode="replicate") if mode == "replicate" else F.pad(flat, (p,) * 4)
    return flat[:, :, p - dy : p - dy + h, p - dx : p - dx + w].reshape(*lead, *x.shape[-3:])


class MainViewShift:
    """Random shift of the main view by up to `pad` px, applied to cached latents of the pixel codec.

    The pixel codec (models/codec.py) averages frames over time and then folds each f x f pixel
    block into channels; a spatial shift commutes with both, so unfolding the cached latents to
    pixels, shifting them and folding them back gives exactly the latents of the shifted frames
    (test: tests/data/test_main_view_shift.py). A learned VAE does not commute with a shift, so
    this is refused for it (the targets would have to be re-encoded). One draw per sample for all
    its frames (context and future), as in Diffusion Policy's random crop. Under the unified
    pathway each tile (main view, wrist views) is shifted on its own, so no view leaks into another.
    Mask and skeleton maps cover the main view at a coarser size: the shift is drawn in multiples of
    image/map, so they move exactly with the image (zero fill: what leaves the view is not there).
    """

    def __init__(self, cfg, pad: int = 4):
        from futureduet.models.tiling import wrist_slots

        if cfg.codec.kind != "pixel":
            raise ValueError(f"--augment-main shifts cached latents, which is exact only for the pixel codec; model "
                             f"'{cfg.name}' uses codec '{cfg.codec.kind}' (its targets would need re-encoding)")
        self.f = cfg.codec.spatial_factor
        h, w = cfg.main_image_size
        mh, mw = cfg.aux.map_size
        if h % mh or w % mw or h // mh != w // mw:
            raise ValueError(f"--augment-main: aux.map_size {mh}x{mw} must divide the main image {h}x{w} evenly")
        self.step = h // mh
        self.pad = pad - pad % self.step
        self.regions = [(0, 0, h, w)]
        if cfg.wrist.pathway == "unified":
            self.regions += wrist_slots((h, w), cfg.wrist.num_views)

    def draw(self, gen: torch.Generator) -> list[tuple[int, int]]:
        """One (dy, dx) per region, each a multiple of the map step in [-pad, pad]."""
        n = self.pad // self.step
        v = (torch.randint(-n, n + 1, (2 * len(self.regions),), generator=gen) * self.step).tolist()
        return list(zip(v[0::2], v[1::2]))

    def latents(self, z: torch.Tensor, shifts: list[tuple[int, int]]) -> torch.Tensor:
        """(C, T, h, w) pixel-codec latents -> the latents of the same frames shifted per region."""
        from einops import rearrange

        f = self.f
        px = rearrange(z, "(c p1 p2) t h w -> t c (h p1) (w p2)", p1=f, p2=f)
        out = px.clone()
        for (top, left, rh, rw), (dy, dx) in zip(self.regions, shifts):
            out[..., top : top + rh, left : left + rw] = shift_image(px[..., top : top + rh, left : left + rw], dy, dx)
        return rearrange(out, "t c (h p1) (w p2) -> (c p1 p2) t h w", p1=f, p2=f)

    def maps(self, m: torch.Tensor, shift: tuple[int, int]) -> torch.Tensor:
        """(K, C, mh, mw) main-view maps -> moved with the main view's shift, zero fill."""
        dy, dx = shift
        return shift_image(m, dy // self.step, dx // self.step, mode="zeros")
