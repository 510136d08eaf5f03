"""One progress line for a running study, with an ETA per arm, read from what the arms write to disk.

Each running job writes `status.json` (its stage) into its run directory; training progress is
the last step in `run/metrics.jsonl`, evaluation progress the finished episode files. Rates come
from this session's own observations (steps or episodes per second since first seen), falling
back to the cost model (budget.py) until a job has moved, so the ETA of a resumed arm counts only
what is left.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from futureduet.studies.budget import Costs


def _last_step(metrics: Path) -> int:
    if not metrics.is_file():
        return 0
    with metrics.open("rb") as f:
        f.seek(0, 2)
        f.seek(max(f.tell() - 4096, 0))
        lines = f.read().decode("utf-8", "replace").splitlines()
    for line in reversed(lines):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line being written, or cut by the 4 KiB window
        if isinstance(row.get("step"), int):
            return row["step"]
    return 0


def _fmt(seconds: float) -> str:
    m = round(seconds / 60)
    return f"{m // 60}h{m % 60:02d}m" if m >= 60 else f"{m}m"


class Progress:
    def __init__(self, name: str, jobs: int, parallel: int, train_steps: int, eval_episodes: int,
                 tasks: int, costs: Costs, batch_size: int = 8):
        self.name, self.jobs, self.parallel = name, jobs, parallel
        self.steps, self.episodes, self.tasks = train_steps, eval_episodes * tasks, tasks
        self.costs, self.batch = costs, batch_size
        self.t0 = time.time()
        self.seen: dict[tuple, tuple[float, int]] = {}  # (job, stage) -> first (time, count)

    def _rate(self, key: tuple, count: int, default: float) -> float:
        now = time.time()
        t, c = self.seen.setdefault(key, (now, count))
        return (now - t) / (count - c) if count > c and now > t else default

    def arm(self, label: str, d: Path) -> tuple[str, float]:
        """'label stage done/total ETA', and the seconds this job has left."""
        st = json.loads((d / "status.json").read_text()).get("stage", "?") if (d / "status.json").is_file() else "?"
        c = self.costs
        train_left = c.train_s_per_step * self.steps * self.batch / 8
        eval_left = c.eval_s_per_episode * self.episodes
        if st == "train":
            step = _last_step(d / "run" / "metrics.jsonl")
            rate = self._rate((label, st), step, c.train_s_per_step * self.batch / 8)
            left = rate * (self.steps - step) + eval_left
            return f"{label} train {step}/{self.steps} ETA {_fmt(left)}", left
        if st == "eval":
            n = sum(1 for _ in (d / "eval" / "episodes").glob("*/*.json")) if (d / "eval").is_dir() else 0
            rate = self._rate((label, st), n, c.eval_s_per_episode)
            left = rate * max(self.episodes - n, 0)
            return f"{label} eval {n}/{self.episodes} ep ETA {_fmt(left)}", left
        left = train_left + eval_left + (c.cache_s_per_demo * 10 * self.tasks if st == "cache" else 0)
        return f"{label} {st} ETA {_fmt(left)}", left

    def line(self, running: dict[str, Path], done: int, queued: int) -> str:
        parts, lefts = [], []
        for label, d in running.items():
            text, left = self.arm(label, d)
            parts.append(text)
            lefts.append(left)
        per_job = self.costs.per_job_s + self.costs.train_s_per_step * self.steps * self.batch / 8 + \
            self.costs.eval_s_per_episode * self.episodes
        rest = (sum(lefts) + queued * per_job) / max(self.parallel, 1)
        head = f"[study {self.name}: {done}/{self.jobs} done, {_fmt(time.time() - self.t0)} elapsed]"
        return f"{head} " + " | ".join(parts) + f" | study ETA ~{_fmt(rest)}"
