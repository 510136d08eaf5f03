"""Episodes side by side with batched policy calls (`eval sim --batch N`).

A tiny policy on a CPU spends most of a call on per-operator overhead, not arithmetic: on the
2-core machine one `sample_actions` of the mw10 FutureDuet takes ~119 ms at batch 1 and ~269 ms at
batch 8 (34 ms per episode). So `--batch N` runs N episodes of one task at once, each in its own
thread with its own environment (MuJoCo's offscreen GL context is per thread) and its own policy
session, and `InferenceBatcher` turns their re-planning calls into one `Policy.infer_many` call.

The episodes stay the ones `--batch 1` runs: same seeds, same per-episode noise (each session
draws from its own generator, reseeded at every reset), the same broker and `run_episode`. What
may differ is the rounding of a batched matmul (~1e-7), as with `--compile`. Measured on the
2-core machine: ~12% less CPU time per evaluation, and 2.3-3x less wall time, most of it because
the threads overlap MuJoCo's physics and rendering (which release the GIL) with each other and
with inference, so a spare core gets used (docs/performance.md).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from futureduet.policy import Policy


class InferenceBatcher:
    """Gathers `infer` calls of `active` episode threads; when every active thread is waiting,
    one `Policy.infer_many` answers them all. A thread that stops running episodes calls `leave`."""

    def __init__(self, active: int):
        self._cond = threading.Condition()
        self._active = active
        self._pending: dict[int, tuple[Policy, dict]] = {}
        self._replies: dict[int, dict | BaseException] = {}
        self._next = 0

    def infer(self, session: Policy, obs: dict) -> dict:
        with self._cond:
            ticket = self._next
            self._next += 1
            self._pending[ticket] = (session, obs)
            self._run_if_all_waiting()
            while ticket not in self._replies:
                self._cond.wait()
            reply = self._replies.pop(ticket)
        if isinstance(reply, BaseException):
            raise reply
        return reply

    def leave(self) -> None:
        with self._cond:
            self._active -= 1
            self._run_if_all_waiting()

    def _run_if_all_waiting(self) -> None:
        if not self._pending or len(self._pending) < self._active:
            return
        tickets = list(self._pending)
        sessions, observations = zip(*(self._pending[t] for t in tickets))
        self._pending.clear()
        try:  # a refused observation is that episode's error; the others are answered
            replies = Policy.infer_many(list(sessions), list(observations), return_errors=True)
        except Exception as e:  # noqa: BLE001 - anything else reaches every waiting episode, none hangs
            replies = [e] * len(tickets)
        self._replies.update(zip(tickets, replies))
        self._cond.notify_all()


class BatchedSession:
    """One episode's policy as the broker sees it: its own `Policy` session, whose queries go
    through the batcher; `reset`, `observe` and the metadata are the session's own."""

    def __init__(self, session: Policy, batcher: InferenceBatcher):
        self._session, self._batcher = session, batcher

    @property
    def metadata(self) -> dict:
        return self._session.metadata

    def reset(self) -> None:
        self._session.reset()

    def observe(self, obs: dict) -> None:
        self._session.observe(obs)

    def expect_query_only(self) -> None:
        self._session.expect_query_only()

    def infer(self, obs: dict) -> dict:
        if obs.get("control/observe_only") is True:
            self._session.observe(obs)
            return {"observed": True}
        return self._batcher.infer(self._session, obs)


_THREADS: dict[int, ThreadPoolExecutor] = {}  # per --batch value, long-lived
_LOCAL = threading.local()


def thread_env(key: tuple, make: Callable):
    """This thread's environment for `key` (task, setting, image size); one per thread, replaced
    when the task changes (jobs come task by task), so N threads hold N environments."""
    cached = getattr(_LOCAL, "env", None)
    if cached is None or cached[0] != key:
        if cached is not None and hasattr(cached[1], "close"):
            cached[1].close()
        _LOCAL.env = (key, make())
    return _LOCAL.env[1]


def run_batched(policy: Policy, seeds: list, episode: Callable, batch: int) -> list:
    """Runs `episode(session_policy, item)` for every item of `seeds`, `batch` at a time, each
    thread taking the next item when its episode ends; returns the results in `seeds` order."""
    n = max(1, min(batch, len(seeds)))
    pool = _THREADS.get(batch)  # one pool per batch size: its threads keep their environments
    if pool is None:
        pool = _THREADS[batch] = ThreadPoolExecutor(batch, thread_name_prefix="episode")
    batcher = InferenceBatcher(n)
    queue = list(enumerate(seeds))
    lock = threading.Lock()
    results: list = [None] * len(seeds)

    def lane() -> None:
        session = BatchedSession(policy.new_session(), batcher)
        try:
            while True:
                with lock:
                    if not queue:
                        return
                    i, item = queue.pop(0)
                results[i] = episode(session, item)
        finally:
            batcher.leave()

    for f in [pool.submit(lane) for _ in range(n)]:
        f.result()
    return results
