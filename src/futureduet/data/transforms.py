"""Image preprocessing shared by the cache builder, the dataloader and `data show`.

One function turns stored frames into model images, so cached latents and the images the model
sees at training and at deployment go through the same resize.

Augmentation: the paper's base (Fast-WAM, both its LIBERO and RoboTwin data configs) uses none;
its train and val transforms are the same `ToTensor + Resize`. Main-view targets are cached, so
main-view augmentation would also have to be cached; we follow the base and do not augment by
default. `WristAugment` (off unless `train --augment-wrist`, i.e. `augment=True` of the dataloader) is an optional
random-shift crop + brightness jitter on the online wrist encoder's input only, documented in
docs/data.md; it never touches cached targets.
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
