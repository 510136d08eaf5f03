"""Jobs on spawned worker processes, on a pool that survives a worker's native crash.

A worker can die where Python cannot catch it: on 2026-12-22 an mw10 `eval sim --workers 2
--batch 4` lost one to a general protection fault inside Mesa's software GL driver
(`swrast_dri.so`, in dmesg), and `ProcessPoolExecutor` then fails every job not yet returned
with `BrokenProcessPool`, which stopped the evaluation. Evaluation episodes are written to disk
as they end and depend only on their seed, so the jobs that had not returned can go to a fresh
pool: an episode the crash interrupted runs again from its start and gives the episode it would
have given. `run_jobs` does that, at most `max_restarts` times, and says so each time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context


class WorkerCrashError(RuntimeError):
    """The pool broke again after its last allowed restart."""


def run_jobs(
    fn: Callable,
    jobs: Sequence[tuple],
    workers: int,
    on_result: Callable[[object], None],
    *,
    remaining: Callable[[tuple], tuple | None] | None = None,
    max_restarts: int = 2,
    warn: Callable[[str], None] = print,
) -> int:
    """Runs `fn(*job)` for every job on `workers` spawned processes and passes each result to
    `on_result` as it arrives. Returns how many times the pool was restarted.

    When a worker dies, the jobs that had not returned are resubmitted to a new pool, each as
    `remaining(job)` (what is left of it, e.g. without the episodes already on disk; None drops
    it) or whole when `remaining` is None. An exception raised by `fn` itself is not a crash: it
    propagates as before. After `max_restarts` restarts a further crash raises WorkerCrashError.
    """
    if max_restarts < 0:
        raise ValueError(f"max_restarts must be >= 0 (got {max_restarts})")
    todo, restarts = list(jobs), 0
    while todo:
        broken = _run_once(fn, todo, workers, on_result)
        if not broken:
            break
        if restarts == max_restarts:
            raise WorkerCrashError(
                f"a worker process died {restarts + 1} times (a native crash, e.g. in the GL driver, or "
                f"the out-of-memory killer; see dmesg); {len(broken)} job(s) did not finish. What "
                "finished is kept: run the same command again to resume, or with fewer workers. "
                "(Calling this from your own script? Workers are spawned and re-import it, so its "
                "top-level code must sit under `if __name__ == '__main__':`.)")
        restarts += 1
        todo = [j for j in (remaining(b) if remaining else b for b in broken) if j is not None]
        warn(f"a worker process died (BrokenProcessPool); restarting the pool for the {len(todo)} "
             f"unfinished job(s) (restart {restarts} of at most {max_restarts})")
    return restarts


def _run_once(fn: Callable, jobs: list[tuple], workers: int, on_result) -> list[tuple]:
    """One pool over `jobs`; the jobs a broken pool left unfinished, in their submission order."""
    broken: list[int] = []
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(fn, *job): i for i, job in enumerate(jobs)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                if isinstance(f.exception(), BrokenProcessPool):
                    broken.append(futures[f])
                else:  # a result, or fn's own exception, raised here as without the pool's guard
                    on_result(f.result())
    return [jobs[i] for i in sorted(broken)]
