"""The evaluation's worker pool survives a worker that dies outside Python (eval/worker_pool.py).

The crash is real: the worker process ends with os._exit, as a segfault in the GL driver would
end it, and ProcessPoolExecutor sees a BrokenProcessPool."""

import json
import os
from pathlib import Path

import pytest

from futureduet.eval.worker_pool import WorkerCrashError, run_jobs


def square_or_die(marker_dir: str, i: int) -> int:
    # Job 2 kills its worker the first time it runs (the marker records that it did).
    marker = Path(marker_dir) / f"died_{i}"
    if i == 2 and not marker.exists():
        marker.write_text("x")
        os._exit(1)
    return i * i


def always_die(i: int) -> int:
    os._exit(1)


def raise_value_error(i: int) -> int:
    raise ValueError(f"job {i} refused")


def test_a_crashed_worker_is_replaced_and_every_job_returns_once(tmp_path):
    results, warnings = [], []
    jobs = [(str(tmp_path), i) for i in range(5)]
    restarts = run_jobs(square_or_die, jobs, 2, results.append, warn=warnings.append)
    assert restarts == 1
    assert sorted(results) == [0, 1, 4, 9, 16]  # job 2 reran; none is reported twice
    assert (tmp_path / "died_2").exists()
    assert len(warnings) == 1 and "restart 1 of at most 2" in warnings[0]


def test_remaining_trims_or_drops_the_unfinished_jobs(tmp_path):
    # After the crash `remaining` sees each unfinished job once; a None drops it (e.g. its
    # episode reached the disk before the worker died).
    seen, results = [], []

    def remaining(job):
        seen.append(job[1])
        return None if job[1] == 2 else job

    run_jobs(square_or_die, [(str(tmp_path), i) for i in range(3)], 2, results.append,
             remaining=remaining, warn=lambda m: None)
    assert 2 in seen and 4 not in results
    assert sorted(set(seen)) == sorted(seen)  # no job is offered twice


def test_a_pool_that_keeps_dying_stops_with_a_clear_error():
    with pytest.raises(WorkerCrashError, match="died 2 times.*run the same command again to resume"):
        run_jobs(always_die, [(0,), (1,)], 2, lambda r: None, max_restarts=1, warn=lambda m: None)
    with pytest.raises(ValueError, match="max_restarts must be >= 0"):
        run_jobs(always_die, [(0,)], 1, lambda r: None, max_restarts=-1)


def test_a_job_that_raises_is_not_taken_for_a_crash():
    with pytest.raises(ValueError, match="job 0 refused"):
        run_jobs(raise_value_error, [(0,)], 2, lambda r: None, warn=lambda m: pytest.fail(m))


def test_eval_reports_episodes_a_crashed_worker_left_on_disk(tmp_path):
    # The recovery's bookkeeping in eval sim: an episode file that reached the disk is reported
    # from it, an unfinished one is kept for the new pool, and a batch job keeps only its rest.
    from futureduet.eval.sim_eval import _unfinished_batch, _unfinished_episode

    class Bar:
        def write(self, m):
            pass

        def update(self, n):
            pass

        def set_postfix(self, **k):
            pass

    row = {"task": "push", "seed": 1000001, "success": True, "length": 40, "seconds": 1.0}
    (tmp_path / "episodes" / "push").mkdir(parents=True)
    (tmp_path / "episodes" / "push" / "seed_1000001.json").write_text(json.dumps(row))
    results = []
    assert _unfinished_episode(({}, "push", 1000001, False), tmp_path, results, Bar()) is None
    assert results == [row]
    job = ({}, "push", 1000002, False)
    assert _unfinished_episode(job, tmp_path, results, Bar()) == job
    left = _unfinished_batch(({}, "push", [(1000001, True), (1000002, False)]), tmp_path, results, Bar())
    assert left == ({}, "push", [(1000002, False)]) and results == [row, row]
    assert _unfinished_batch(({}, "push", [(1000001, False)]), tmp_path, [], Bar()) is None
