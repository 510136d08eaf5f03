"""Run one episode of a benchmark task with a step policy and record what happened.

Shared by `sim demos` (expert, recording frames and oracle targets) and `eval sim` (any policy,
recording only success and optionally a video). `run_episode` asks its policy for one action per
control step: a chunked model policy goes behind `futureduet.client.ActionChunkBroker`, the one
chunk executor (re-planning every `replan_steps`, observing the frames in between), which the
LIBERO and RoboTwin clients use too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from futureduet.sim.base_env import BenchEnv
from futureduet.sim.execution_noise import ExecutionNoise
from futureduet.sim.suites import SuiteSpec, TaskSpec, dataset_key


class StepPolicy(Protocol):
    """What `run_episode` drives: `ActionChunkBroker` or `ExpertPolicy`."""

    def reset(self) -> None: ...
    def step(self, obs: dict) -> np.ndarray: ...


class ExpertPolicy:
    """The task's scripted expert as a policy (privileged: it reads the simulator state). Also a
    one-action chunk policy (`infer`), so `eval sim --policy expert` runs behind the broker."""

    replan_steps = 1

    def __init__(self, env: BenchEnv) -> None:
        self.env = env

    def reset(self) -> None:
        if hasattr(self.env, "reset_expert"):
            self.env.reset_expert()

    def step(self, obs: dict) -> np.ndarray:
        return self.env.expert_action()

    def infer(self, obs: dict) -> dict:
        return {"actions": self.step(obs)[None]}


def make_env(suite: SuiteSpec, task: TaskSpec, setting: str, image_size: int = 64) -> BenchEnv:
    if suite.simulator == "metaworld":
        from futureduet.sim.metaworld_env import MetaWorldEnv

        return MetaWorldEnv(suite, task, setting, image_size)
    if suite.simulator == "robosuite":
        from futureduet.sim.robosuite_env import RobosuiteEnv

        return RobosuiteEnv(suite, task, setting, image_size)
    raise ValueError(f"unknown simulator '{suite.simulator}'")


@dataclass
class EpisodeResult:
    task: str
    seed: int
    success: bool
    length: int
    seconds: float
    frames: dict[str, np.ndarray] = field(default_factory=dict)  # dataset keys -> (T, ...)
    oracle: dict[str, np.ndarray] = field(default_factory=dict)
    video: list[np.ndarray] = field(default_factory=list)  # side-by-side views, for eval videos
    progress: dict[str, float] = field(default_factory=dict)  # env.progress(): final and min_ values

    def summary(self) -> dict:
        out = {"task": self.task, "seed": self.seed, "success": self.success, "length": self.length,
               "seconds": round(self.seconds, 3)}
        if self.progress:
            out["progress"] = {k: round(v, 5) for k, v in self.progress.items()}
        return out


def side_by_side(obs: dict, keys: tuple[str, ...]) -> np.ndarray:
    """Main view and every wrist view in one row (wrist views resized to the main height)."""
    main = obs[keys[0]]
    views = [main]
    for k in keys[1:]:
        img = obs[k]
        if img.shape[0] != main.shape[0]:
            idx = np.linspace(0, img.shape[0] - 1, main.shape[0]).round().astype(int)
            img = img[idx][:, idx]
        views.append(img)
    return np.concatenate(views, axis=1)


def run_episode(env: BenchEnv, policy: StepPolicy, seed: int, *, record: bool = False, oracle: bool = False, video: bool = False,
                tail_steps: int = 0, execution_noise: ExecutionNoise | None = None) -> EpisodeResult:
    """Reset with `seed`; step until success (+ `tail_steps` expert-free extra steps of the same
    policy, so demos show the settled end state) or the task's time limit. With
    `execution_noise` (DART, sim/execution_noise.py) the env executes the policy's action plus
    noise, and the policy's own action is what is recorded."""
    t0 = time.time()
    obs = env.reset(seed)
    policy.reset()
    if execution_noise is not None:
        execution_noise.reset(seed)
    suite = env.suite
    img_keys = suite.image_keys
    buf: dict[str, list] = {k: [] for k in (*img_keys, "observation/state", "action", "success")}
    masks, links = [], []
    frames_video = [side_by_side(obs, img_keys)] if video else []
    success, extra = False, 0
    progress: dict[str, float] = {}
    env_progress = getattr(env, "progress", dict)  # an env of another kind may have no progress()
    while not env.done_by_time:
        action = np.asarray(policy.step(obs), dtype=np.float32)
        if action.shape != (suite.action_dim,):
            raise ValueError(f"policy returned an action of shape {action.shape}; suite "
                             f"'{suite.name}' needs ({suite.action_dim},)")
        if record:
            for k in (*img_keys, "observation/state"):
                buf[k].append(obs[k])
            buf["action"].append(action)
        if oracle:
            m, p = env.oracle_frame()
            masks.append(m)
            links.append(p)
        step = env.step(action if execution_noise is None else execution_noise.perturb(action))
        obs = step.obs
        success = success or step.success
        for k, v in env_progress().items():  # the last value, and the closest the episode came
            progress[k] = v
            progress[f"min_{k}"] = min(v, progress.get(f"min_{k}", v))
        if record:
            buf["success"].append(success)
        if video:
            frames_video.append(side_by_side(obs, img_keys))
        if success:
            if extra >= tail_steps:
                break
            extra += 1
    result = EpisodeResult(env.task.name, seed, success, env.steps, time.time() - t0, video=frames_video,
                           progress=progress)
    if record:
        for k in (*img_keys, "observation/state"):
            result.frames[dataset_key(k)] = np.stack(buf[k])
        result.frames["action"] = np.stack(buf["action"]).astype(np.float32)
        result.frames["next.success"] = np.asarray(buf["success"], dtype=bool)
    if oracle:
        k, e = env.camera_params()
        result.oracle = {
            "masks": np.stack(masks), "mask_valid": env.mask_valid,
            "link_positions": np.stack(links).astype(np.float32),
            "link_names": np.array(env.skeleton_bodies()),
            "skeleton_edges": np.array(env.skeleton_edges(), dtype=np.int64),
            "intrinsics": k, "extrinsics": e,
            "image_size": np.array([env.image_size, env.image_size], dtype=np.int64),
        }
    return result
