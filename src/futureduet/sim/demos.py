"""`futureduet sim demos`: expert demonstrations -> LeRobot v3.0 dataset + oracle targets.

Output directory::

    DIR/meta, DIR/data, DIR/videos   the LeRobot v3.0 dataset (data/lerobot_writer.py), with
                                     meta/norm_stats.json (zscore; `futureduet data stats` recomputes)
    DIR/oracle/                      masks, link positions, camera matrices (sim/oracle.py)
    DIR/demo_report.json             per-task kept/attempted episodes, throughput
    DIR/staging/                     one .npz per finished attempt + attempts.jsonl (resume cache)

Only successful expert episodes are kept; a failed attempt is retried with the next seed, up to
`max_attempts_factor * episodes` attempts per task, and the kept fraction is reported. Workers
write each finished episode to staging/ at once, so a crash loses only the episodes in flight and
re-running the same command resumes; the dataset is assembled from staging/ at the end, in
(task, seed) order, so the result does not depend on the number of workers.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from futureduet.sim.execution_noise import ExecutionNoise
from futureduet.sim.suites import EVAL_SEED_BASE, get_suite, resolve_run

_ENV_CACHE: dict = {}


@dataclass(frozen=True)
class DemoConfig:
    suite: str
    setting: str
    episodes: int
    out: str
    workers: int = 1
    image_size: int = 64
    seed: int = 0
    tasks: tuple[str, ...] = ()
    tail_steps: int = 4
    max_attempts_factor: int = 3
    progress: bool = True
    # DART (sim/execution_noise.py): the executed action is the expert's plus Ornstein-Uhlenbeck
    # noise of this stationary std (action units) and correlation time (steps); the recorded
    # action stays the expert's. 0: clean demos, the protocol of every published anchor.
    action_noise: float = 0.0
    action_noise_tau: float = 10.0


def _cached_env(suite_name: str, task_name: str, setting: str, size: int):
    from futureduet.sim.rollout import make_env

    key = (suite_name, task_name, setting, size)
    if key not in _ENV_CACHE:
        suite = get_suite(suite_name)
        _ENV_CACHE[key] = make_env(suite, suite.task(task_name), setting, size)
    return _ENV_CACHE[key]


def _stage_path(out: Path, task: str, seed: int) -> Path:
    return out / "staging" / task / f"seed_{seed:07d}.npz"


def demo_job(suite: str, task: str, setting: str, size: int, seed: int, out: str,
             tail_steps: int, action_noise: float = 0.0, action_noise_tau: float = 10.0) -> dict:
    """Worker entry: one expert attempt; a success is written to staging/ before returning."""
    from futureduet.sim.rollout import ExpertPolicy, run_episode

    try:
        env = _cached_env(suite, task, setting, size)
        noise = (ExecutionNoise(action_noise, action_noise_tau, env.suite.action_dim)
                 if action_noise > 0 else None)
        res = run_episode(env, ExpertPolicy(env), seed, record=True, oracle=True, tail_steps=tail_steps,
                          execution_noise=noise)
    except Exception as e:  # noqa: BLE001 - reported per attempt; the other attempts carry on
        return {"task": task, "seed": seed, "success": False, "length": 0, "seconds": 0.0,
                "error": f"{type(e).__name__}: {e}"}
    summary = res.summary()
    if res.success:
        path = _stage_path(Path(out), task, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + ".tmp.npz")
        arrays = {f"frames/{k}": v for k, v in res.frames.items()}
        arrays.update({f"oracle/{k}": v for k, v in res.oracle.items()})
        np.savez_compressed(tmp, **arrays)
        tmp.replace(path)  # atomic: a half-written file never looks like a finished episode
    return summary


def _load_attempts(out: Path) -> list[dict]:
    log = out / "staging" / "attempts.jsonl"
    if not log.exists():
        return []
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    # A success only counts if its staged file survived (it is written before the log line).
    return [r for r in rows if not r["success"] or _stage_path(out, r["task"], r["seed"]).exists()]


def run_demos(cfg: DemoConfig) -> dict:
    suite, tasks = resolve_run(cfg.suite, cfg.setting, cfg.tasks, cfg.episodes)
    max_attempts = max(cfg.episodes * cfg.max_attempts_factor, cfg.episodes + 3)
    if cfg.seed < 0 or cfg.seed + max_attempts > EVAL_SEED_BASE:
        raise ValueError(f"demo seeds must lie in [0, {EVAL_SEED_BASE}) (evaluation seeds start there)")
    if cfg.action_noise > 0:  # checked here, before any attempt, with the flags' names
        try:
            ExecutionNoise(cfg.action_noise, cfg.action_noise_tau, suite.action_dim)
        except ValueError as e:
            raise ValueError(f"--action-noise / --action-noise-tau: {e}") from None
    elif cfg.action_noise < 0:
        raise ValueError(f"--action-noise must be >= 0 (got {cfg.action_noise})")
    out = Path(cfg.out)
    (out / "staging").mkdir(parents=True, exist_ok=True)
    _check_same_config(out, cfg)

    attempts = _load_attempts(out)
    tried = {t.name: {r["seed"] for r in attempts if r["task"] == t.name} for t in tasks}
    kept = {t.name: {r["seed"] for r in attempts if r["task"] == t.name and r["success"]} for t in tasks}
    next_seed = {t: (max(s) + 1 if s else cfg.seed) for t, s in tried.items()}
    log = (out / "staging" / "attempts.jsonl").open("a")

    from tqdm import tqdm

    bar = tqdm(total=cfg.episodes * len(tasks), initial=sum(min(len(v), cfg.episodes) for v in kept.values()),
               desc=f"demos {cfg.suite}/{cfg.setting}", unit="ep", disable=not cfg.progress)
    t0, steps, inflight = time.time(), 0, {}
    pool = (ProcessPoolExecutor(cfg.workers, mp_context=get_context("spawn")) if cfg.workers > 1 else None)

    def submit() -> None:
        for t in tasks:
            busy = sum(1 for v in inflight.values() if v == t.name)
            while (len(kept[t.name]) + busy < cfg.episodes and len(tried[t.name]) < max_attempts
                   and (pool is None and not inflight or pool is not None and len(inflight) < 2 * cfg.workers)):
                s = next_seed[t.name]
                next_seed[t.name] += 1
                tried[t.name].add(s)
                args = (cfg.suite, t.name, cfg.setting, cfg.image_size, s, str(out), cfg.tail_steps,
                        cfg.action_noise, cfg.action_noise_tau)
                fut = pool.submit(demo_job, *args) if pool else _Done(demo_job(*args))
                inflight[fut] = t.name
                busy += 1

    try:
        submit()
        while inflight:
            done = [f for f in inflight if isinstance(f, _Done)] or \
                wait(list(inflight), return_when=FIRST_COMPLETED).done
            for fut in done:
                inflight.pop(fut)
                row = fut.result()
                log.write(json.dumps(row) + "\n")
                log.flush()
                steps += row["length"]
                if row["success"]:
                    kept[row["task"]].add(row["seed"])
                    bar.update(1)
                elif row.get("error"):
                    tqdm.write(f"[{row['task']} seed {row['seed']}] {row['error']}")
            bar.set_postfix(attempts=sum(len(v) for v in tried.values()))
            submit()
    finally:
        bar.close()
        log.close()
        if pool:
            pool.shutdown(cancel_futures=True)
    elapsed = time.time() - t0
    report = _assemble(out, cfg, suite, tasks)
    report["generation"] = {"seconds": round(elapsed, 1), "env_steps": steps,
                            "env_steps_per_s": round(steps / max(elapsed, 1e-9), 1),
                            "workers": cfg.workers}
    report["action_noise"] = ({"kind": "ornstein-uhlenbeck (DART)", "sigma": cfg.action_noise,
                               "tau_steps": cfg.action_noise_tau} if cfg.action_noise > 0 else None)
    (out / "demo_report.json").write_text(json.dumps(report, indent=2))
    return report


class _Done:
    """A finished in-process job that looks like a future (workers == 1 runs without a pool)."""

    def __init__(self, value: dict) -> None:
        self.value = value

    def result(self) -> dict:
        return self.value


def _check_same_config(out: Path, cfg: DemoConfig) -> None:
    path = out / "staging" / "config.json"
    keys = ("suite", "setting", "image_size", "tail_steps")
    if cfg.action_noise > 0:  # clean demos keep the record they always had, so old staging resumes
        keys += ("action_noise", "action_noise_tau")
    mine = {k: v for k, v in asdict(cfg).items() if k in keys}
    if path.exists():
        theirs = json.loads(path.read_text())
        if theirs != mine:
            raise ValueError(f"{out} holds demos made with {theirs}; this run asks for {mine}. "
                             "Use another --out directory.")
    else:
        path.write_text(json.dumps(mine))


def dataset_features(suite, image_size: int) -> dict:
    from futureduet.sim.suites import dataset_key

    img = {"dtype": "video", "shape": [image_size, image_size, 3], "names": ["height", "width", "channels"]}
    feats = {dataset_key(k): dict(img) for k in suite.image_keys}
    feats["observation.state"] = {"dtype": "float32", "shape": [suite.state_dim], "names": None}
    feats["action"] = {"dtype": "float32", "shape": [suite.action_dim], "names": None}
    feats["next.success"] = {"dtype": "bool", "shape": [1], "names": None}
    return feats


def _assemble(out: Path, cfg: DemoConfig, suite, tasks) -> dict:
    """Write the LeRobot dataset and oracle files from staging/, first N successes per task."""
    from futureduet.data.lerobot_writer import LeRobotV3Writer
    from futureduet.sim import oracle

    attempts = _load_attempts(out)
    robot = "sawyer" if suite.simulator == "metaworld" else "panda_bimanual"
    writer = LeRobotV3Writer(out, suite.fps, dataset_features(suite, cfg.image_size), robot, overwrite=True)
    index, per_task, ep = {}, {}, 0
    for t in tasks:
        rows = [r for r in attempts if r["task"] == t.name]
        seeds = sorted(r["seed"] for r in rows if r["success"])[: cfg.episodes]
        lengths = []
        for s in seeds:
            with np.load(_stage_path(out, t.name, s), allow_pickle=False) as f:
                frames = {k[len("frames/"):]: f[k] for k in f.files if k.startswith("frames/")}
                orc = {k[len("oracle/"):]: f[k] for k in f.files if k.startswith("oracle/")}
            writer.add_episode(frames, task=t.instruction)
            oracle.save_episode(out, ep, orc)
            index[ep] = {"task": t.name, "seed": int(s), "length": len(frames["action"])}
            lengths.append(len(frames["action"]))
            ep += 1
        n_ok = sum(1 for r in rows if r["success"])
        per_task[t.name] = {"kept": len(seeds), "attempts": len(rows), "successes": n_ok,
                            "expert_success_rate": round(n_ok / max(len(rows), 1), 4),
                            "mean_length": round(float(np.mean(lengths)), 1) if lengths else 0.0}
    if ep == 0:
        raise RuntimeError("the expert produced no successful episode; nothing to write")
    info = writer.finalize()
    oracle.write_index(out, index)
    from futureduet.data.stats import write_dataset_stats

    write_dataset_stats(out)  # so `futureduet train` runs on a fresh dataset (`data stats` recomputes)
    total_ok = sum(v["successes"] for v in per_task.values())
    total = sum(v["attempts"] for v in per_task.values())
    return {"suite": cfg.suite, "setting": cfg.setting, "image_size": cfg.image_size,
            "episodes": ep, "frames": info["total_frames"], "fps": suite.fps,
            "kept_fraction": round(total_ok / max(total, 1), 4), "tasks": per_task}
