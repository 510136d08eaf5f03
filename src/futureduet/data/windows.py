"""Training windows over an episode, derived from the config (Fast-WAM convention).

A window starting at raw frame t (every frame of every episode is a start, as in Fast-WAM with
`skip_padding_as_possible=False`):

| what | raw frames | count |
|---|---|---|
| state | t | 1 |
| actions | t .. t+H-1 (a_t moves frame t to t+1) | H = cfg.horizon |
| main video | t, t+s, ..., t+H (s = cfg.video_stride) | cfg.num_video_frames |
| video latents | frame 0 alone, then groups of codec.temporal_factor video frames | cfg.num_latent_frames |
| masks / skeletons | t + delta_k, delta_k drawn from cfg.future_offset_choices[k] | K = cfg.num_future_latent_frames |
| wrist history | t-(T-1)s', ..., t-s', t (T = wrist.history, s' = wrist.history_stride) | T |
| wrist teacher clip | t + c, t + 2c, ..., c = H // teacher.frames_per_clip | teacher.frames_per_clip |
| wrist RGB target | t + r, ..., r = H // wrist.rgb_target_frames | wrist.rgb_target_frames |

Frames past the episode end are padded with the last frame (LeRobot's clamped indexing) and marked
invalid; frames before the start (wrist history) repeat frame 0 and need no mask (the robot was
standing still). A latent frame, teacher tubelet or mask target is valid only if every raw frame it
is made from is real, so the model never learns to predict padding.

delta_k: with `aux.offset_sampling sampled` (the default, as the paper) each sample draws, per
future latent frame k, one of the video frames that latent frame folds (`draw_future_offsets`,
seeded per sample by the dataset); with `fixed` it is always the last one. Masks and skeletons are
cached per frame, so every offset either setting can draw is in the cache.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WindowSpec:
    horizon: int
    video_offsets: tuple[int, ...]
    temporal_factor: int
    future_offsets: tuple[int, ...]
    future_choices: tuple[tuple[int, ...], ...]
    wrist_history: int
    teacher_offsets: tuple[int, ...]
    teacher_tubelet: int
    teacher_tokens_per_tubelet: int
    rgb_offsets: tuple[int, ...]
    wrist_history_stride: int = 1

    @classmethod
    def from_config(cls, cfg) -> WindowSpec:
        h = cfg.horizon
        t_cfg = cfg.wrist.teacher
        c = max(1, h // t_cfg.frames_per_clip)
        r = max(1, h // max(1, cfg.wrist.rgb_target_frames))
        return cls(
            horizon=h,
            video_offsets=tuple(range(0, h + 1, cfg.video_stride)),
            temporal_factor=cfg.codec.temporal_factor,
            future_offsets=tuple(cfg.future_offsets),
            future_choices=tuple(cfg.future_offset_choices),
            wrist_history=cfg.wrist.history,
            wrist_history_stride=int(getattr(cfg.wrist, "history_stride", 1)),
            teacher_offsets=tuple(c * j for j in range(1, t_cfg.frames_per_clip + 1)),
            teacher_tubelet=t_cfg.tubelet_size,
            teacher_tokens_per_tubelet=t_cfg.pool_grid[0] * t_cfg.pool_grid[1],
            rgb_offsets=tuple(r * j for j in range(1, cfg.wrist.rgb_target_frames + 1)),
        )

    @property
    def num_latent_frames(self) -> int:
        return 1 + (len(self.video_offsets) - 1) // self.temporal_factor

    # ------------------------------------------------------------------ indices (clamped) + validity
    @staticmethod
    def _future(t: int, offsets, length: int) -> tuple[np.ndarray, np.ndarray]:
        idx = t + np.asarray(offsets, dtype=np.int64)
        return np.minimum(idx, length - 1), idx <= length - 1

    def actions(self, t: int, length: int):
        """(indices (H,), valid (H,)) of the action rows."""
        return self._future(t, range(self.horizon), length)

    def video(self, t: int, length: int):
        return self._future(t, self.video_offsets, length)

    def latent_valid(self, t: int, length: int) -> np.ndarray:
        """(F,) bool: latent frame 0 (the clean context) always; frame k iff its last raw frame is real."""
        _, v = self.video(t, length)
        groups = [v[:1]] + [
            v[1 + k * self.temporal_factor : 1 + (k + 1) * self.temporal_factor] for k in range(self.num_latent_frames - 1)
        ]
        return np.array([g.all() for g in groups])

    @property
    def samples_offsets(self) -> bool:
        return any(len(c) > 1 for c in self.future_choices)

    def draw_future_offsets(self, rng: np.random.Generator | None) -> np.ndarray:
        """(K,) int64 delta_k: one draw per future latent frame from its choices (None: the fixed,
        last offsets)."""
        if rng is None or not self.samples_offsets:
            return np.asarray(self.future_offsets, dtype=np.int64)
        return np.array([c[int(rng.integers(len(c)))] for c in self.future_choices], dtype=np.int64)

    def future(self, t: int, length: int, offsets=None):
        """(indices (K,), valid (K,)) of the mask/skeleton target frames at delta_k = offsets
        (default: the fixed offsets)."""
        return self._future(t, self.future_offsets if offsets is None else offsets, length)

    def wrist_history_indices(self, t: int) -> np.ndarray:
        s = self.wrist_history_stride
        return np.maximum(t - s * np.arange(self.wrist_history - 1, -1, -1), 0)

    def teacher_clip(self, t: int, length: int):
        """(indices (frames_per_clip,), token valid (tokens_per_view,))."""
        idx, v = self._future(t, self.teacher_offsets, length)
        tub = v.reshape(-1, self.teacher_tubelet).all(1)
        return idx, np.repeat(tub, self.teacher_tokens_per_tubelet)

    def wrist_rgb(self, t: int, length: int):
        return self._future(t, self.rgb_offsets, length)

    def raw_span(self, t: int) -> tuple[int, int]:
        """First and last raw frame a window at t may read (before clamping)."""
        last = max([self.horizon, *self.future_offsets, *self.teacher_offsets, *self.rgb_offsets])
        return t - (self.wrist_history - 1) * self.wrist_history_stride, t + last


def sample_index(lengths: dict[int, int]) -> np.ndarray:
    """(N, 2) int64 array of (episode_index, start frame) for every window start of every episode,
    in episode order: the canonical sample numbering shared by caches and the dataloader."""
    rows = [np.stack([np.full(n, e, dtype=np.int64), np.arange(n, dtype=np.int64)], 1) for e, n in sorted(lengths.items())]
    return np.concatenate(rows) if rows else np.zeros((0, 2), dtype=np.int64)
