"""Correctly shaped random batches and observations for any config (tests, benchmarks, smoke runs).
Values are random: nothing here is data to learn from."""

from __future__ import annotations

import torch

from futureduet.configs.schema import FutureDuetConfig
from futureduet.models.validation import batch_shapes, observation_shapes


def _rect_masks(g: torch.Generator, shape: tuple[int, ...]) -> torch.Tensor:
    """Random axis-aligned boxes: (..., H, W) in {0, 1}."""
    *_, h, w = shape
    out = torch.zeros(shape)
    flat = out.view(-1, h, w)
    for i in range(flat.shape[0]):
        y0, x0 = torch.randint(0, h // 2, (2,), generator=g).tolist()
        y1 = y0 + int(torch.randint(2, h // 2 + 1, (1,), generator=g))
        x1 = x0 + int(torch.randint(2, w // 2 + 1, (1,), generator=g))
        flat[i, y0:y1, x0:x1] = 1.0
    return out


def fake_batch(c: FutureDuetConfig, batch_size: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    shapes = {k: tuple(batch_size if s is None else s for s in v) for k, v in batch_shapes(c).items()}
    shapes["text_embeds"] = (batch_size, c.text_len, c.video.text_dim)
    shapes["text_mask"] = (batch_size, c.text_len)
    out: dict[str, torch.Tensor] = {}
    for key, shape in shapes.items():
        if key.endswith(("_mask", "_valid")):
            out[key] = torch.ones(shape, dtype=torch.bool)
        elif key in ("wrist_images", "wrist_rgb"):
            out[key] = torch.rand(shape, generator=g) * 2 - 1
        elif key == "aux_masks":
            out[key] = _rect_masks(g, shape)
        elif key == "aux_skeletons":
            out[key] = _rect_masks(g, shape) * 0.9
        elif key == "aux_offsets":
            choices = torch.tensor(c.future_offset_choices)  # (K, T)
            pick = torch.randint(0, choices.shape[1], shape, generator=g)
            out[key] = choices.expand(shape[0], -1, -1).gather(2, pick.unsqueeze(-1)).squeeze(-1)
        else:
            out[key] = torch.randn(shape, generator=g)
    # Exercise the padding paths: the last sample ends inside the window.
    if batch_size > 1:
        out["video_frame_mask"][-1, -1] = False
        out["action_mask"][-1, c.horizon // 2 :] = False
        if "wrist_latent_mask" in out:
            out["wrist_latent_mask"][-1, :, -out["wrist_latent_mask"].shape[-1] // 2 :] = False
    out["text_mask"][:, c.text_len // 2 :] = False
    out["text_embeds"][~out["text_mask"]] = 0.0
    return out


def fake_observation(c: FutureDuetConfig, batch_size: int = 1, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    out = {}
    for key, shape in observation_shapes(c).items():
        shape = tuple(batch_size if s is None else s for s in shape)
        if key == "text_embeds":
            shape = (batch_size, c.text_len, c.video.text_dim)
        if key == "text_mask":
            out[key] = torch.ones(batch_size, c.text_len, dtype=torch.bool)
            out[key][:, c.text_len // 2 :] = False
        elif key in ("main_images", "wrist_images"):
            out[key] = torch.rand(shape, generator=g) * 2 - 1
        else:
            out[key] = torch.randn(shape, generator=g)
    out["text_embeds"][~out["text_mask"]] = 0.0
    return out
