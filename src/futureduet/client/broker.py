"""The one chunk executor: hand out one action per control step, re-planning every `replan_steps`.

A FutureDuet chunk holds `horizon` actions; the standard protocols execute only the first
`replan_steps` of them (RoboTwin 24 of 32, LIBERO 10 here / 5 in openpi) before asking for a new
chunk. The broker owns that bookkeeping so every client (LIBERO, RoboTwin, `eval sim`, a real
robot loop) does it the same way, with the same default: the `replan_steps` the checkpoint
publishes in its metadata (`replan_steps_from`; a client's own setting overrides it):

    broker = ActionChunkBroker.for_policy(policy)      # or ActionChunkBroker(policy, replan_steps=8)
    broker.reset()
    for t in range(T):
        action = broker.step(obs)          # (action_dim,) float32
        obs = env.step(action)

`step` calls `policy.infer(obs)` when a new chunk is due and otherwise `policy.observe(obs)`, so
the policy still records every frame in its episode history (each frame is one control step;
policy/history.py). With `observe_between=False` the broker skips those calls (for policies
without `observe`, or to save round trips): an in-process `Policy` is then told that its queries
are `replan_steps` apart (`expect_query_only`), which gives the exact training-time history when
the broker's interval is the published `replan_steps` and `wrist.history_stride` is a multiple of it
(docs/deployment.md, "History contract"). `RemotePolicy` has no such switch: its `reset` makes the
server session exact, so over a websocket keep `observe_between=True`.

Temporal ensembling (ACT, Zhao et al. 2023), off by default: with `temporal_ensemble=m` the broker
keeps every chunk that still covers the current step and executes their weighted mean, weight
exp(-m * i) for the i-th oldest (m = 0.01 in ACT: the oldest plan counts most, so actions change
smoothly). Re-planning still happens every `replan_steps`; `replan_steps=1` is ACT's setting.

Works with an in-process `Policy` and with anything that has `infer(obs) -> {"actions": (H, A)}`,
e.g. openpi-client's `WebsocketClientPolicy` wrapped in `futureduet.client.RemotePolicy`.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class ChunkPolicy(Protocol):
    def infer(self, obs: dict) -> dict: ...

    def reset(self) -> None: ...


def replan_steps_from(metadata: dict | None, override: int | None = None) -> int:
    """Actions executed per query: `override` when given, else the checkpoint's published
    `metadata["replan_steps"]` (every client reads the same default); a ValueError if neither."""
    if override is not None:
        value, source = override, "the replan_steps setting"
    else:
        value, source = (metadata or {}).get("replan_steps"), "the policy's metadata['replan_steps']"
        if value is None:
            raise ValueError("the policy's metadata has no replan_steps: set replan_steps explicitly")
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < 1:
        raise ValueError(f"{source} must be an integer >= 1, got {value!r}")
    return int(value)


def check_temporal_ensemble(m: float | None, name: str = "temporal_ensemble") -> float | None:
    """ACT's weight exponent: None (off) or a finite number >= 0; a ValueError naming `name` else."""
    if m is None:
        return None
    if not (np.isfinite(m) and m >= 0):
        raise ValueError(f"{name} must be a finite number >= 0 (ACT uses 0.01), got {m!r}")
    return float(m)


class ActionChunkBroker:
    @classmethod
    def for_policy(cls, policy: ChunkPolicy, replan_steps: int | None = None, **kwargs) -> ActionChunkBroker:
        """A broker re-planning every `replan_steps` (default: the policy's metadata)."""
        return cls(policy, replan_steps_from(getattr(policy, "metadata", None), replan_steps), **kwargs)

    def __init__(self, policy: ChunkPolicy, replan_steps: int, *, observe_between: bool = True,
                 temporal_ensemble: float | None = None):
        if replan_steps < 1:
            raise ValueError(f"replan_steps must be >= 1, got {replan_steps}")
        self.temporal_ensemble = check_temporal_ensemble(temporal_ensemble)
        self._plans: list[tuple[int, np.ndarray]] = []  # (step it was planned at, chunk), ensembling only
        self._t = 0
        self.policy = policy
        self.replan_steps = int(replan_steps)
        self.observe_between = observe_between and hasattr(policy, "observe")
        self._chunk: np.ndarray | None = None
        self._index = 0
        self.last_reply: dict[str, Any] = {}
        self.num_plans = 0

    def reset(self) -> None:
        """Start a new episode: drop the current chunk and the policy's history."""
        self._chunk = None
        self._index = 0
        self.num_plans = 0
        self._plans, self._t = [], 0
        self.policy.reset()
        if not self.observe_between and hasattr(self.policy, "expect_query_only"):
            self.policy.expect_query_only()  # only planning frames will reach it

    @property
    def needs_plan(self) -> bool:
        return self._chunk is None or self._index >= min(self.replan_steps, len(self._chunk))

    def step(self, obs: dict) -> np.ndarray:
        """One control step: returns the action (action_dim,) to execute now."""
        if self.needs_plan:
            reply = self.policy.infer(obs)
            actions = np.asarray(reply["actions"], dtype=np.float32)
            if actions.ndim != 2 or len(actions) == 0:
                raise ValueError(
                    f"policy returned actions of shape {actions.shape}; expected (H, action_dim)"
                )
            self._chunk, self._index = actions, 0
            self.last_reply = reply
            self.num_plans += 1
            if self.temporal_ensemble is not None:
                self._plans.append((self._t, actions))
        elif self.observe_between:
            self.policy.observe(obs)
        action = self._chunk[self._index] if self.temporal_ensemble is None else self._ensembled()
        self._index += 1
        self._t += 1
        return action

    def _ensembled(self) -> np.ndarray:
        """Weighted mean of every kept chunk's action for this step, oldest plan first."""
        self._plans = [(t0, c) for t0, c in self._plans if self._t - t0 < len(c)]
        acts = np.stack([c[self._t - t0] for t0, c in self._plans])
        w = np.exp(-self.temporal_ensemble * np.arange(len(acts)))
        return ((w[:, None] * acts).sum(0) / w.sum()).astype(np.float32)

    def remaining(self) -> np.ndarray:
        """Actions of the current chunk still to execute before the next re-plan."""
        if self._chunk is None:
            return np.zeros((0, 0), np.float32)
        return self._chunk[self._index : min(self.replan_steps, len(self._chunk))]
