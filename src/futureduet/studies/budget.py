"""What a study costs, and `--budget-hours H`: fit arms x seeds x evaluation episodes into H hours.

The cost model is per unit of work (seconds per training step at batch 8, per evaluation episode,
per demo episode, ...). Its defaults are the rates of a two-arm study measured on the 2-core CPU
(`Costs`); once a study has finished trainings, the medians of its own measured rates replace them
(`measured_costs`). Work already done costs nothing, so re-planning a half-finished study plans
only what is left.

Wall time with P arms at once: shared stages (demos, teacher) + ceil(jobs / P) x one job
(cache + training + evaluation), a conservative reading (jobs of one study have equal budgets).

Cutting order when the plan does not fit (each step only as far as needed, then re-checked):
1. evaluation episodes per task and seed, down to what keeps >= 50 episodes per task and arm
   over all seeds (issue 12's floor), never below 5;
2. training seeds, dropped from the end down to one;
3. evaluation episodes down to 5;
4. arms, in the study's drop order (the arms its main comparison needs least first), down to two.
Training steps and batch size are never cut: they are the study's equal budget per arm.
"""

from __future__ import annotations

import json
import math
import statistics
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from futureduet.training.observe import read_metrics

MIN_TOTAL_EPISODES = 50  # per task and arm, over all seeds (issue 12)
MIN_EPISODES = 5
MIN_ARMS = 2


@dataclass(frozen=True)
class Costs:
    """Seconds per unit of work on one core. Defaults: the mw10 randomized wrist screen (2026-12-17,
    commit 1c4b60c; two jobs at once on the 2-core CPU, one thread each; docs/results.md)."""

    train_s_per_step: float = 0.44  # batch 8, separate-latent (main-only 0.38); linear in the batch size
    eval_s_per_episode: float = 4.5
    cache_s_per_demo: float = 0.36  # with teacher latents (0.13 without)
    demo_s_per_episode: float = 1.0  # 100 episodes in 99 s with 2 sim workers
    teacher_s_per_step: float = 0.18  # 100 steps in 18 s, loading included
    per_job_s: float = 20.0  # process start, model export, deployed-cost measurement
    source: str = "defaults: the mw10 randomized screen's rates (2026-12-17)"


def measured_costs(root: Path, base: Costs | None = None) -> Costs:
    """The study's own measured rates (arms/*/seed_*/timings.json), medians; else `base`."""
    base = base or Costs()
    rows = [json.loads(p.read_text()) for p in sorted(Path(root).glob("arms/*/seed_*/timings.json"))]
    got = {}
    for k in ("train_s_per_step", "eval_s_per_episode", "cache_s_per_demo"):
        vals = [r[k] for r in rows if r.get(k)]
        if vals:
            got[k] = statistics.median(vals)
    if not got:
        return base
    return replace(base, **got, source=f"measured: medians over {len(rows)} finished job(s) of this study")


def spent_seconds(run_dir: Path, eval_dir: Path) -> dict:
    """Seconds one arm-seed has cost, read from what it left behind, not from the clock of
    the command that finished it: a job killed and resumed (even several times) still counts every
    training step (metrics.jsonl's step_time_s, the last record of each step, since a resumed
    training rewrites steps after its last checkpoint) and every evaluation episode (its
    `seconds`). Process start, model loading and checkpoint writes are not in it (about 2%)."""
    steps = {}
    for row in read_metrics(run_dir):  # drops a last line cut by a kill
        if "act" in row and isinstance(row.get("step_time_s"), (int, float)):
            steps[row.get("step")] = row["step_time_s"]
    episodes = 0.0
    for p in sorted(Path(eval_dir).glob("episodes/*/*.json")):
        try:
            episodes += float(json.loads(p.read_text()).get("seconds", 0.0))
        except (OSError, ValueError, TypeError, AttributeError):
            continue
    return {"train_s": round(sum(steps.values()), 1), "eval_s": round(episodes, 1)}


@dataclass(frozen=True)
class Work:
    """One study's size, with what is already done (job keys: (arm, seed))."""

    arms: tuple[str, ...]
    seeds: tuple[int, ...]
    eval_episodes: int
    tasks: int
    demo_episodes: int  # per task
    train_steps: int
    batch_size: int
    teacher_steps: int
    need_demos: bool
    need_teacher: bool
    cache_groups: dict[str, str]  # arm -> cache name (arms sharing a cache build it once)
    trained: frozenset = frozenset()  # jobs whose training is finished
    evaluated: dict | None = None  # job -> episodes per task already evaluated
    parallel: int = 2
    drop_order: tuple[str, ...] = ()  # arms to drop first when even one seed does not fit


def job_seconds(w: Work, c: Costs, arm: str, seed: int, first_of_cache: bool) -> float:
    s = c.per_job_s
    if first_of_cache:
        s += c.cache_s_per_demo * w.demo_episodes * w.tasks
    if (arm, seed) not in w.trained:
        s += c.train_s_per_step * w.train_steps * w.batch_size / 8
    done = (w.evaluated or {}).get((arm, seed), 0)
    s += c.eval_s_per_episode * max(w.eval_episodes - done, 0) * w.tasks
    return s


def estimate_hours(w: Work, c: Costs) -> float:
    shared = (c.demo_s_per_episode * w.demo_episodes * w.tasks if w.need_demos else 0.0) + \
        (c.teacher_s_per_step * w.teacher_steps if w.need_teacher else 0.0)
    jobs, seen = [], set()
    for seed in w.seeds:
        for arm in w.arms:
            group = w.cache_groups.get(arm, arm)
            jobs.append(job_seconds(w, c, arm, seed, group not in seen))
            seen.add(group)
    # Longest first onto P lanes: the wall time of P arms at once.
    lanes = [0.0] * max(w.parallel, 1)
    for j in sorted(jobs, reverse=True):
        lanes[lanes.index(min(lanes))] += j
    return (shared + max(lanes)) / 3600


def fit(w: Work, c: Costs, hours: float) -> tuple[Work, list[str], float]:
    """The largest plan within `hours` by the cutting order above; (plan, what was cut, estimate)."""
    if hours <= 0:
        raise ValueError(f"--budget-hours must be > 0 (got {hours})")
    start, cur = w, w
    fits = lambda x: estimate_hours(x, c) <= hours
    floor = max(MIN_EPISODES, math.ceil(MIN_TOTAL_EPISODES / len(cur.seeds)))
    while not fits(cur) and cur.eval_episodes > min(floor, start.eval_episodes):
        cur = replace(cur, eval_episodes=cur.eval_episodes - 1)
    while not fits(cur) and len(cur.seeds) > 1:
        cur = replace(cur, seeds=cur.seeds[:-1])
    while not fits(cur) and cur.eval_episodes > min(MIN_EPISODES, start.eval_episodes):
        cur = replace(cur, eval_episodes=cur.eval_episodes - 1)
    order = [a for a in cur.drop_order if a in cur.arms] + [a for a in reversed(cur.arms) if a not in cur.drop_order]
    while not fits(cur) and len(cur.arms) > MIN_ARMS:
        cur = replace(cur, arms=tuple(a for a in cur.arms if a != order[0]))
        order.pop(0)
    est = estimate_hours(cur, c)
    if est > hours:
        raise ValueError(f"--budget-hours {hours:g}: even the smallest plan ({len(cur.arms)} arms, 1 seed, "
                         f"{cur.eval_episodes} evaluation episodes per task) needs {est:.2f} h "
                         f"({c.source}); cut --train-steps or --tasks, or give more hours")
    cut = []
    if cur.eval_episodes != start.eval_episodes:
        cut.append(f"evaluation episodes per task and seed {start.eval_episodes} -> {cur.eval_episodes}")
    if cur.seeds != start.seeds:
        cut.append(f"training seeds {','.join(map(str, start.seeds))} -> {','.join(map(str, cur.seeds))}")
    if cur.arms != start.arms:
        cut.append(f"arms dropped: {', '.join(a for a in start.arms if a not in cur.arms)}")
    return cur, cut, est


def describe(c: Costs) -> dict:
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in asdict(c).items()}
