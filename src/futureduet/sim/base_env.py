"""Simulator-independent part of a benchmark environment: cameras, obs dict, oracle targets.

Subclasses (Meta-World, robosuite) own the physics and the expert; this base turns a MuJoCo
model/data pair into the policy-level observation of docs/interfaces.md and, on request, the
oracle targets of that frame (segmentation masks of the main camera, robot link positions).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import mujoco
import numpy as np

from futureduet.sim.randomize import SceneRandomizer, subtree_geoms
from futureduet.sim.render import CameraRig, tune_model_for_cpu
from futureduet.sim.suites import SuiteSpec, TaskSpec

MASK_CHANNELS = ("object", "target")


@dataclass
class StepResult:
    obs: dict
    success: bool


class BenchEnv(abc.ABC):
    """reset(seed) -> obs; step(action) -> StepResult; expert_action(); oracle_frame()."""

    main_camera: str
    wrist_cameras: tuple[str, ...]  # in the order of suite.wrist_keys
    rotate180: tuple[str, ...] = ()
    table: tuple[float, float, float, float, float]

    def __init__(self, suite: SuiteSpec, task: TaskSpec, setting: str, image_size: int = 64) -> None:
        self.suite, self.task, self.setting = suite, task, setting
        self.image_size = image_size
        self.steps = 0
        self._build_sim()
        m = self.model
        tune_model_for_cpu(m)
        self._object_geoms = subtree_geoms(m, [m.body(b).id for b in task.object_bodies])
        self._target_ids = self._resolve_target()
        self.randomizer = SceneRandomizer(m, self.main_camera, self._object_geoms,
                                          self._robot_geoms(), self.table)
        self.rig = CameraRig(m, image_size, image_size, self.rotate180, self.randomizer.scene_hook)
        self._skel_ids = np.array([m.body(b).id for b in self.skeleton_bodies()], dtype=np.int64)

    # ---- subclass API -------------------------------------------------------------------------
    model: mujoco.MjModel
    data: mujoco.MjData

    @abc.abstractmethod
    def _build_sim(self) -> None:
        """Create the simulator; set self.model / self.data."""

    @abc.abstractmethod
    def _reset_sim(self, seed: int) -> None:
        """Reset physics with a fresh object placement drawn from `seed`."""

    @abc.abstractmethod
    def _step_sim(self, action: np.ndarray) -> bool:
        """Apply one action; return task success after it."""

    @abc.abstractmethod
    def state(self) -> np.ndarray:
        """float32 (state_dim,) proprioception."""

    def progress(self) -> dict[str, float]:
        """Task distances after the last step that success thresholds (a near miss and a far one
        both score 0; these tell them apart in eval reports); {} where the simulator gives none."""
        return {}

    @abc.abstractmethod
    def expert_action(self) -> np.ndarray:
        """float32 (action_dim,) from the scripted expert (uses privileged simulator state)."""

    @abc.abstractmethod
    def skeleton_bodies(self) -> list[str]:
        """Robot bodies whose world positions form the skeleton, in a fixed order."""

    @abc.abstractmethod
    def skeleton_edges(self) -> list[tuple[int, int]]:
        """Index pairs into skeleton_bodies() drawn as bones."""

    @abc.abstractmethod
    def _robot_geoms(self) -> np.ndarray:
        """Geoms of the robot(s), kept out of colour randomisation."""

    @abc.abstractmethod
    def _avoid_points(self) -> list[np.ndarray]:
        """World points distractors must stay clear of (object, goal, hands)."""

    # ---- common behaviour ---------------------------------------------------------------------
    def _resolve_target(self) -> tuple[str, np.ndarray] | None:
        t = self.task.target
        if t is None:
            return None
        kind, name = t
        if kind == "site":
            return ("site", np.array([self.model.site(name).id]))
        return ("geom", subtree_geoms(self.model, [self.model.body(name).id]))

    @property
    def mask_valid(self) -> np.ndarray:
        """bool (2,): channel 1 (target) is only defined for tasks with a target region."""
        return np.array([True, self._target_ids is not None])

    def reset(self, seed: int) -> dict:
        """New episode: object placement, then (randomized setting) appearance, from `seed`."""
        self.steps = 0
        rng = np.random.default_rng([seed, 0xFD])
        self.scene_record = self.randomizer.apply(rng, self.setting == "randomized")
        self._reset_sim(seed)
        mujoco.mj_forward(self.model, self.data)
        if self.setting == "randomized":
            self.randomizer.place_distractors(rng, self._avoid_points())
        return self.observation()

    def step(self, action: np.ndarray) -> StepResult:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (self.suite.action_dim,):
            raise ValueError(f"action has shape {action.shape}, suite '{self.suite.name}' needs "
                             f"({self.suite.action_dim},)")
        success = bool(self._step_sim(np.clip(action, -1.0, 1.0)))
        self.steps += 1
        return StepResult(self.observation(), success)

    @property
    def done_by_time(self) -> bool:
        return self.steps >= self.task.max_steps

    def observation(self) -> dict:
        obs = {"observation/image": self.rig.rgb(self.data, self.main_camera)}
        for key, cam in zip(self.suite.wrist_keys, self.wrist_cameras, strict=True):
            obs[key] = self.rig.rgb(self.data, cam)
        obs["observation/state"] = self.state().astype(np.float32)
        obs["prompt"] = self.task.instruction
        return obs

    def oracle_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """masks uint8 (2, H, W) in {0,1} (object, target) and link positions float32 (L, 3)."""
        seg = self.rig.segmentation(self.data, self.main_camera)
        ids, types = seg[..., 0], seg[..., 1]
        masks = np.zeros((2, self.image_size, self.image_size), dtype=np.uint8)
        masks[0] = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(ids, self._object_geoms)
        if self._target_ids is not None:
            kind, tids = self._target_ids
            objtype = mujoco.mjtObj.mjOBJ_SITE if kind == "site" else mujoco.mjtObj.mjOBJ_GEOM
            masks[1] = (types == int(objtype)) & np.isin(ids, tids)
        return masks, self.data.xpos[self._skel_ids].astype(np.float32)

    def camera_params(self) -> tuple[np.ndarray, np.ndarray]:
        """Main camera (intrinsics (3,3), extrinsics (4,4)) for the stored image, this episode."""
        return self.rig.camera_matrices(self.data, self.main_camera)

    def close(self) -> None:
        self.rig.close()
