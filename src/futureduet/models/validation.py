"""Shape checks at the model's edge: a wrong batch or observation fails with the key, the expected
shape and the received one, before any compute."""

from __future__ import annotations

import torch

from futureduet.configs.schema import FutureDuetConfig


def _expect(d: dict, key: str, shape: tuple, what: str) -> None:
    if key not in d:
        raise KeyError(f"{what} is missing '{key}' (expected shape {shape}); keys present: {sorted(d)}")
    x = d[key]
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{what}['{key}'] must be a torch.Tensor, got {type(x).__name__}")
    got = tuple(x.shape)
    if len(got) != len(shape) or any(s is not None and s != g for s, g in zip(shape, got)):
        want = tuple("B" if s is None else s for s in shape)
        raise ValueError(f"{what}['{key}'] has shape {got}, expected {want}")


def observation_shapes(c: FutureDuetConfig) -> dict[str, tuple]:
    s = {
        "main_images": (None, 3, *c.main_image_size),
        "state": (None, c.state_dim),
        "text_embeds": (None, None, c.video.text_dim),
        "text_mask": (None, None),
    }
    if c.uses_wrist_views:
        s["wrist_images"] = (None, c.wrist.num_views, c.wrist.history, 3, *c.wrist.image_size)
    return s


def batch_shapes(c: FutureDuetConfig) -> dict[str, tuple]:
    h, w = c.latent_size
    f, k = c.num_latent_frames, c.num_future_latent_frames
    s = {
        "video_latents": (None, c.codec.latent_channels, f, h, w),
        "video_frame_mask": (None, f),
        "actions": (None, c.horizon, c.action_dim),
        "action_mask": (None, c.horizon),
        "state": (None, c.state_dim),
        "text_embeds": (None, None, c.video.text_dim),
        "text_mask": (None, None),
    }
    w_ = c.wrist
    if c.separate_wrist:
        s["wrist_images"] = (None, w_.num_views, w_.history, 3, *w_.image_size)
    if c.has_wrist_predictor and w_.target == "latent":
        s["wrist_latents"] = (None, w_.num_views, w_.teacher.tokens_per_view, w_.teacher.hidden_size)
        s["wrist_latent_mask"] = (None, w_.num_views, w_.teacher.tokens_per_view)
    if c.has_wrist_predictor and w_.target == "rgb":
        s["wrist_rgb"] = (None, w_.num_views, w_.rgb_target_frames, 3, *w_.rgb_target_size)
        s["wrist_rgb_mask"] = (None, w_.num_views, w_.rgb_target_frames)
    if "mask" in c.main_targets:
        s["aux_masks"] = (None, k, c.aux.mask_channels, *c.aux.map_size)
        s["aux_mask_valid"] = (None, k, c.aux.mask_channels)
    if "skeleton" in c.main_targets:
        s["aux_skeletons"] = (None, k, c.aux.skeleton_channels, *c.aux.map_size)
        s["aux_skeleton_valid"] = (None, k)
    if c.samples_offsets:
        s["aux_offsets"] = (None, k)  # delta_k drawn per sample (int64)
    return s


def _check(shapes: dict, d: dict, what: str) -> None:
    if not isinstance(d, dict):
        raise TypeError(f"{what} must be a dict of tensors, got {type(d).__name__}")
    batch = None
    for key, shape in shapes.items():
        _expect(d, key, shape, what)
        b = d[key].shape[0]
        if batch is None:
            batch = b
        elif b != batch:
            raise ValueError(f"{what}['{key}'] has batch size {b}, other entries have {batch}")
    if d["text_embeds"].shape[1] != d["text_mask"].shape[1]:
        raise ValueError(f"{what}: text_embeds length {d['text_embeds'].shape[1]} != text_mask length {d['text_mask'].shape[1]}")


def check_batch(c: FutureDuetConfig, batch: dict) -> None:
    _check(batch_shapes(c), batch, "batch")


def check_observation(c: FutureDuetConfig, obs: dict) -> None:
    _check(observation_shapes(c), obs, "observation")
