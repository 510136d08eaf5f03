"""`futureduet diagnose openloop`: how well a checkpoint's chunks match a dataset's actions.

Underfitting or overfitting, told apart without a simulator: run the policy over recorded
episodes exactly as a client would (reset at the episode start, a query every `replan_steps`
frames, every frame between sent with `observe`, so the wrist history is the deployment one) and
compare the first `replan_steps` actions of each chunk with the actions the dataset executed there.
Run it on the training episodes (the model should fit them far better than the mean action) and
on held-out episodes (the gap between the two is the generalisation gap).

Error unit: mean squared error in the checkpoint's normalised action space (norm_stats.json: z-score
or [-1, 1] per dimension), so dimensions of different units weigh alike. Baselines on the same
rows: `mean_action` predicts the training data's mean action (norm_stats' mean) at every step;
`task_mean` predicts the mean action of the evaluated episodes of that task (an oracle constant).

Scene reliance (`--swap-views main|wrist|all`): each episode is replayed with the camera frames of
another episode of the same task (the next one by index, cyclically; its last frame repeated past
its end), proprioception and prompt kept. A policy that reads the objects' placement from a view
gets worse by as much as that placement matters; one that ignores the view scores the same. It is
the cheap stand-in for training a proprioception-only baseline.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from futureduet.data.lerobot_dataset import LeRobotDataset
from futureduet.policy.spec import PROMPT_KEY, STATE_KEY, camera_key_map

log = logging.getLogger("futureduet.diagnostics")


@dataclass(frozen=True)
class OpenLoopConfig:
    checkpoint: str
    data: str
    out: str
    episodes_per_task: int = 5  # the first N episodes of each task (by index)
    replan_steps: int | None = None  # default: the checkpoint's replan_steps
    split: str = "auto"  # "train", "held-out", or "auto" (from the run's train_config.json)
    seed: int = 0  # the policy's noise seed (reset at every episode)
    num_steps: int | None = None  # flow steps (default: the checkpoint's)
    swap_views: str = "none"  # "none", "main", "wrist" or "all": views taken from another episode
    progress: bool = True


SWAP_CHOICES = ("none", "main", "wrist", "all")


def swapped_keys(cfg, swap: str) -> set[str]:
    """The dataset camera keys whose frames come from another episode under `--swap-views swap`."""
    if swap not in SWAP_CHOICES:
        raise ValueError(f"--swap-views '{swap}': expected one of {', '.join(SWAP_CHOICES)}")
    main, wrists = cfg.main_camera_key, [k for k in camera_key_map(cfg) if k != cfg.main_camera_key]
    if swap == "wrist" and not wrists:
        raise ValueError(f"--swap-views wrist: checkpoint '{cfg.name}' reads no wrist view (only {main!r})")
    return {"none": set(), "main": {main}, "wrist": set(wrists), "all": {main, *wrists}}[swap]


def view_donors(by_task: dict[str, list[int]], evaluated: list[tuple[str, int]]) -> dict[int, int]:
    """episode -> the episode of the same task whose views it is shown: the next one by index,
    cyclically over all of the task's episodes in the dataset."""
    donors = {}
    for task, ep in evaluated:
        eps = by_task[task]
        if len(eps) < 2:
            raise ValueError(f"--swap-views needs >= 2 episodes of every task; '{task}' has {len(eps)} "
                             f"in the dataset")
        donors[ep] = eps[(eps.index(ep) + 1) % len(eps)]
    return donors


def training_data_of(checkpoint: Path) -> Path | None:
    """The dataset a checkpoint was trained on, from its run's train_config.json (RUN/deployed,
    RUN/checkpoints/step_N/model and RUN/checkpoints/step_N are all recognised)."""
    candidates = [checkpoint / "train_config.json", checkpoint.parent / "train_config.json"]
    for root in (checkpoint.parent, checkpoint.parent.parent):
        candidates += sorted((root / "checkpoints").glob("step_*/train_config.json"), reverse=True)
    for c in candidates:
        if c.is_file():
            data = json.loads(c.read_text()).get("data")
            return Path(data).resolve() if data else None
    return None


def resolve_split(cfg: OpenLoopConfig) -> str:
    if cfg.split in ("train", "held-out"):
        return cfg.split
    if cfg.split != "auto":
        raise ValueError(f"--split '{cfg.split}': expected train, held-out or auto")
    trained_on = training_data_of(Path(cfg.checkpoint))
    if trained_on is None:
        return "unknown"
    return "train" if trained_on == Path(cfg.data).resolve() else "held-out"


def _normalise(policy, actions: np.ndarray) -> np.ndarray:
    norm = policy._s.normalizer
    if norm is None or "action" not in norm:
        return np.asarray(actions, dtype=np.float64)
    return np.asarray(norm.normalize("action", np.asarray(actions, dtype=np.float32)), dtype=np.float64)


def _mean_action(policy, action_dim: int) -> np.ndarray:
    """The training data's mean action in normalised units (0 for z-score dimensions)."""
    norm = policy._s.normalizer
    if norm is None or "action" not in norm:
        return np.zeros(action_dim)
    return _normalise(policy, np.asarray(norm.stats["action"].mean, dtype=np.float32)[None])[0]


def episode_rows(policy, ds: LeRobotDataset, ep: int, replan: int, *, donor: int | None = None,
                 swapped: frozenset[str] | set[str] = frozenset()) -> tuple[np.ndarray, np.ndarray]:
    """(predicted, recorded) normalised actions, each (N, A): the first `replan` actions of every
    chunk (cut at the episode end) against the dataset's actions at the same frames. The camera
    keys in `swapped` show episode `donor`'s frames instead (its last frame past its end)."""
    cfg = policy.config
    keys = camera_key_map(cfg)
    images = {pk: ds.frames(donor if dk in swapped else ep, dk) for dk, pk in keys.items()}
    states = ds.vector(ep, cfg.state_key)
    actions = ds.vector(ep, cfg.action_key)
    task = ds.task(ep)
    length = len(actions)
    policy.reset()
    pred, true = [], []
    for t in range(length):
        obs = {pk: images[pk][min(t, len(images[pk]) - 1)] for pk in images}
        obs[STATE_KEY] = states[t]
        obs[PROMPT_KEY] = task
        if t % replan:
            policy.observe(obs)
            continue
        chunk = policy.infer(obs)["actions"]
        n = min(replan, len(chunk), length - t)
        pred.append(_normalise(policy, chunk[:n]))
        true.append(_normalise(policy, actions[t : t + n]))
    return np.concatenate(pred), np.concatenate(true)


def run_openloop(cfg: OpenLoopConfig) -> dict:
    import torch

    from futureduet.policy import Policy

    if cfg.episodes_per_task < 1:
        raise ValueError(f"--episodes-per-task must be >= 1, got {cfg.episodes_per_task}")
    split = resolve_split(cfg)
    ds = LeRobotDataset(cfg.data)
    torch.set_num_threads(1)  # tiny models: a second thread only adds contention (bench latency)
    policy = Policy.from_pretrained(cfg.checkpoint, num_steps=cfg.num_steps, seed=cfg.seed)
    pcfg = policy.config
    missing = [k for k in (*camera_key_map(pcfg), pcfg.state_key, pcfg.action_key) if k not in ds.features]
    if missing:
        raise ValueError(f"{cfg.data} has no feature {missing[0]!r}, which checkpoint '{pcfg.name}' reads; "
                         f"dataset features: {sorted(ds.features)}")
    swapped = swapped_keys(pcfg, cfg.swap_views)
    replan = int(cfg.replan_steps or policy.metadata["replan_steps"])
    if replan < 1:
        raise ValueError(f"--replan-steps must be >= 1, got {replan}")
    by_task: dict[str, list[int]] = {}
    for e in sorted(e.index for e in ds.episodes):
        by_task.setdefault(ds.task(e), []).append(e)
    mean_action = _mean_action(policy, pcfg.action_dim)

    from tqdm import tqdm

    todo = [(t, e) for t, eps in sorted(by_task.items()) for e in eps[: cfg.episodes_per_task]]
    donors = view_donors(by_task, todo) if swapped else {}
    rows: dict[str, tuple[list, list, list]] = {}
    for task, ep in tqdm(todo, desc="openloop", unit="ep", disable=not cfg.progress):
        pred, true = episode_rows(policy, ds, ep, replan, donor=donors.get(ep), swapped=swapped)
        p, t_, e_ = rows.setdefault(task, ([], [], []))
        p.append(pred)
        t_.append(true)
        e_.append(ep)
    tasks = {}
    for task, (p, t_, eps) in rows.items():
        pred, true = np.concatenate(p), np.concatenate(t_)
        policy_mse = float(np.mean((pred - true) ** 2))
        mean_mse = float(np.mean((mean_action[None] - true) ** 2))
        task_mse = float(np.mean((true.mean(0, keepdims=True) - true) ** 2))
        tasks[task] = {
            "episodes": eps, "actions": len(true),
            "policy_mse": round(policy_mse, 4), "mean_action_mse": round(mean_mse, 4),
            "task_mean_mse": round(task_mse, 4),
            "policy_over_mean": round(policy_mse / mean_mse, 4) if mean_mse > 0 else None,
            "per_dim_policy_mse": [round(float(v), 4) for v in np.mean((pred - true) ** 2, axis=0)],
        }
    result = {
        "checkpoint": cfg.checkpoint, "data": cfg.data, "split": split, "replan_steps": replan,
        "episodes_per_task": cfg.episodes_per_task, "seed": cfg.seed,
        "swap_views": cfg.swap_views, "view_donors": {str(k): v for k, v in donors.items()},
        "num_inference_steps": policy.metadata["num_inference_steps"],
        "unit": "MSE of normalised actions (norm_stats.json), first replan_steps actions of each chunk",
        "tasks": tasks,
        "mean": {k: round(float(np.mean([v[k] for v in tasks.values()])), 4)
                 for k in ("policy_mse", "mean_action_mse", "task_mean_mse")} if tasks else {},
    }
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "openloop.json").write_text(json.dumps(result, indent=2))
    (out / "openloop.md").write_text(markdown(result))
    return result


def markdown(result: dict) -> str:
    swap = result.get("swap_views", "none")
    shown = "" if swap == "none" else (f" Views swapped: **{swap}** (each episode shown the {swap} camera frames "
                                       f"of the next episode of its task).")
    lines = [f"### Open-loop action error — `{result['checkpoint']}` on `{result['data']}` ({result['split']} episodes)",
             "", f"{result['unit']}; replan {result['replan_steps']}, {result['num_inference_steps']} flow steps.{shown}",
             "", "| task | episodes | actions | policy | mean action | task mean | policy / mean action |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for name, v in result["tasks"].items():
        ratio = "-" if v["policy_over_mean"] is None else f"{v['policy_over_mean']:.2f}"
        lines.append(f"| {name} | {len(v['episodes'])} | {v['actions']} | {v['policy_mse']:.3f} | "
                     f"{v['mean_action_mse']:.3f} | {v['task_mean_mse']:.3f} | {ratio} |")
    m = result.get("mean") or {}
    if m:
        lines.append(f"| **mean over tasks** | | | **{m['policy_mse']:.3f}** | {m['mean_action_mse']:.3f} | "
                     f"{m['task_mean_mse']:.3f} | |")
    return "\n".join(lines) + "\n"
