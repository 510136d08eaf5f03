"""Per-episode observation history kept by a policy session, and its contract with clients.

The model reads the current main frame and, per wrist view, `wrist.history` frames taken every
`wrist.history_stride` control steps back from the current one (oldest first; training reads the
same frames: data/windows.py). At the start of an episode, before those frames exist, the
episode's first frame stands in for them (edge padding, as the training windows pad).

Every recorded frame gets the control step it was taken at, so the history can be picked by
time whatever the client sends. Two kinds of session (docs/deployment.md, "History contract"):
- exact (the default in-process, and any client that has used `control/reset` or
  `control/observe_only`): every recorded frame is one control step; the client says when an
  episode starts;
- query-only (a server connection that has not used either extension, e.g. openpi-client's
  `WebsocketClientPolicy` driven as openpi's examples do): it sends only the frames it plans on
  and executes `query_gap` (= the published `replan_steps`) actions per query, so consecutive
  queries are `query_gap` steps apart. A new episode is recognised from a prompt change or from
  the state returning to a start pose this session has seen (`StartPoseDetector`).
When the stride is a multiple of the gap between recorded frames, every frame the model reads was
recorded, so a query-only client gets exactly what an every-frame client gets. Otherwise a missing
step is filled with the latest recorded frame before it.
Frames are stored preprocessed (float32 (3, h, w) in [-1, 1]) so each step costs one resize.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
import torch

# Start-pose test, in normalised state units (z-score or [-1, 1] per dimension, norm_stats.json):
# a query whose state is within START_POSE_TOLERANCE of a known episode start on every dimension,
# after the episode has moved at least START_POSE_LEFT away from it, starts a new episode. A false
# start only shortens the history; a missed one would show the last episode's frames. Meta-World's
# reset pose is not exact: handle-press seed 1,000,006 starts 0.125 (7 mm in x) from the others, so
# 0.05 missed it; an episode that succeeds within 15 steps has moved ~0.3 at its last query.
START_POSE_TOLERANCE = 0.15
START_POSE_LEFT = 0.25
_MAX_START_POSES = 32


class FrameHistory:
    """Frames of one camera within the current episode, keyed by control step."""

    def __init__(self, length: int, stride: int = 1):
        if length < 1 or stride < 1:
            raise ValueError(f"history length and stride must be >= 1, got {length}, {stride}")
        self.length = length
        self.stride = stride
        self._frames: deque[tuple[int, torch.Tensor]] = deque()

    def reset(self) -> None:
        self._frames.clear()

    def __len__(self) -> int:
        return len(self._frames)

    def push(self, frame: torch.Tensor, step: int | None = None) -> None:
        """Record `frame` taken at control `step` (default: one step after the previous frame)."""
        if step is None:
            step = self._frames[-1][0] + 1 if self._frames else 0
        if self._frames and step <= self._frames[-1][0]:
            raise ValueError(f"frame step {step} is not after the previous one ({self._frames[-1][0]})")
        self._frames.append((step, frame))
        # Keep the oldest frame the next pick can still need: the latest one at or before
        # newest - (length - 1) * stride (it fills that slot when the exact step is missing).
        horizon = step - (self.length - 1) * self.stride
        while len(self._frames) > 1 and self._frames[1][0] <= horizon:
            self._frames.popleft()

    def picked_steps(self) -> list[int]:
        """The recorded steps the model reads now, oldest first (for tests and diagnostics)."""
        return [s for s, _ in self._pick()]

    def _pick(self) -> list[tuple[int, torch.Tensor]]:
        if not self._frames:
            raise RuntimeError("no frame recorded yet in this episode")
        frames = list(self._frames)
        newest = frames[-1][0]
        picked, i = [], 0
        for k in range(self.length - 1, -1, -1):  # k strides back from the newest frame
            target = newest - k * self.stride
            while i + 1 < len(frames) and frames[i + 1][0] <= target:
                i += 1
            picked.append(frames[i])  # before the first frame: the first frame (edge padding)
        return picked

    def stacked(self) -> torch.Tensor:
        """(length, 3, h, w), oldest first, the newest frame last; edge-padded at episode start."""
        return torch.stack([f for _, f in self._pick()], dim=0)


class StartPoseDetector:
    """Recognises a new episode in a query-only session from its state: the robot is back at a
    pose some earlier episode of this session started from, after having moved away from it."""

    def __init__(self, tolerance: float = START_POSE_TOLERANCE, left: float = START_POSE_LEFT):
        self.tolerance, self.left = tolerance, left
        self._starts: deque[np.ndarray] = deque(maxlen=_MAX_START_POSES)
        self._moved = False

    def start_episode(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        if not any(np.abs(state - s).max() <= self.tolerance for s in self._starts):
            self._starts.append(state)
        self._moved = False

    def is_new_episode(self, state: np.ndarray) -> bool:
        """Check one query's (normalised) state; `start_episode` must have been called once."""
        if not self._starts:
            return False
        state = np.asarray(state, dtype=np.float64)
        near = min(np.abs(state - s).max() for s in self._starts)
        if near <= self.tolerance and self._moved:
            return True
        self._moved = self._moved or near >= self.left
        return False


class EpisodeHistory:
    """Histories of every wrist view plus the latest main frame of one episode, and the session's
    rule for how far apart recorded frames are (exact or query-only, see the module doc)."""

    def __init__(
        self,
        num_wrist_views: int,
        length: int,
        stride: int = 1,
        *,
        query_gap: int = 1,
        state_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    ):
        if query_gap < 1:
            raise ValueError(f"query_gap must be >= 1, got {query_gap}")
        self.wrist = [FrameHistory(length, stride) for _ in range(num_wrist_views)]
        self.main: torch.Tensor | None = None
        self.steps = 0  # frames recorded in this episode
        self.step = -1  # control step of the newest frame
        self.prompt: str | None = None
        self.query_gap = int(query_gap)
        self.query_only = False  # set by `expect_query_only`; cleared by any extension use
        self._state_fn = state_fn or (lambda s: np.asarray(s, dtype=np.float64))
        self._starts = StartPoseDetector()

    def expect_query_only(self) -> None:
        """Treat this session as a plain openpi client until it uses an extension (server side)."""
        self.query_only = True

    def client_used_extension(self) -> None:
        """An explicit reset or an observe-only frame: the client manages episodes and frames."""
        self.query_only = False

    def reset(self) -> None:
        for h in self.wrist:
            h.reset()
        self.main = None
        self.steps = 0
        self.step = -1
        self.prompt = None

    def starts_new_episode(self, state: np.ndarray | None) -> bool:
        """True when a query-only session's query at `state` (raw units) begins a new episode."""
        if not self.query_only or state is None or self.steps == 0:
            return False
        return self._starts.is_new_episode(self._state_fn(state))

    def push(
        self, main: torch.Tensor, wrist: list[torch.Tensor], *, query: bool = False, state: np.ndarray | None = None
    ) -> None:
        """Record one frame: `query` for a frame the client plans on (it may skip steps before it)."""
        if len(wrist) != len(self.wrist):
            raise ValueError(f"expected {len(self.wrist)} wrist frames, got {len(wrist)}")
        if self.steps == 0:
            self.step = 0
            if state is not None:
                self._starts.start_episode(self._state_fn(state))
        else:
            self.step += self.query_gap if (query and self.query_only) else 1
        self.main = main
        for h, frame in zip(self.wrist, wrist):
            h.push(frame, self.step)
        self.steps += 1

    def wrist_stack(self) -> torch.Tensor:
        """(V, T, 3, h, w)."""
        return torch.stack([h.stacked() for h in self.wrist], dim=0)

    def picked_steps(self) -> list[int]:
        """Control steps of the wrist frames the model reads now (all views share them)."""
        return self.wrist[0].picked_steps() if self.wrist else []


def history_contract(cfg) -> dict:
    """What `metadata["history_contract"]` publishes: how frames become the model's history."""
    stride = int(getattr(cfg.wrist, "history_stride", 1))
    replan = int(cfg.replan_steps)
    return {
        "wrist_history": int(cfg.wrist.history),
        "history_stride": stride,
        "replan_steps": replan,
        # A client that sends only its planning frames and executes `replan_steps` actions per
        # query gets the training-time history exactly iff the stride is a multiple of them.
        "query_only_exact": stride % replan == 0,
        "query_only_gap": replan,
        "episode_start": ["control/reset", "prompt change",
                          (f"query-only sessions: state back at a start pose (tolerance "
                           f"{START_POSE_TOLERANCE} normalised, after moving {START_POSE_LEFT} away)")],
        "extensions": ["control/reset", "control/observe_only"],
    }
