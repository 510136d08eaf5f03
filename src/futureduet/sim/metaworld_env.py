"""Meta-World v3 tasks with a fixed scene camera, the gripper camera and the bundled experts.

Conventions (docs/interfaces.md, docs/benchmark.md):
* action (4,): hand xyz delta (scaled by Meta-World's action_scale 1/100 m) + gripper effort,
  clipped to [-1, 1];
* state (4,): hand xyz (m, world) + gripper opening (Meta-World's normalised finger distance);
* main camera `corner`, re-posed to `MAIN_VIEW` (front right, framed on the workspace), and wrist
  camera `gripperPOV`; both are rendered rotated by 180 degrees and turned upright by the CameraRig;
* success is Meta-World's `info["success"]`; episodes stop at the first success (the standard
  protocol counts success at any step) or at the task's `max_steps`.

Object placement: the goal-observable env class is used (the expert reads the goal from the
observation), with `_freeze_rand_vec=False` and `seeded_rand_vec=True` so every reset draws a
fresh start/goal vector from `env.np_random`, which `env.seed(seed)` makes reproducible.
"""

from __future__ import annotations

import warnings

import numpy as np

from futureduet.sim.base_env import BenchEnv
from futureduet.sim.randomize import subtree_geoms

_SKELETON = ["right_arm_base_link", "right_l0", "right_l1", "right_l2", "right_l3", "right_l4",
             "right_l5", "right_l6", "hand", "leftpad", "rightpad"]
_EDGES = [(i, i + 1) for i in range(8)] + [(8, 9), (8, 10)]

# (camera position, point it looks at), world frame (m): the embedded benchmark's main view.
MAIN_VIEW = ((0.65, 0.2, 0.75), (0.0, 0.72, 0.12))


def look_at(pos, target) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo camera (pos, quat) at `pos` looking at `target`, world z up in the image.

    The image comes out rotated by 180 degrees, as Meta-World's own cameras do (the CameraRig
    turns every `rotate180` camera upright), so the x/y axes are negated here."""
    import mujoco

    pos, target = np.asarray(pos, dtype=np.float64), np.asarray(target, dtype=np.float64)
    z = pos - target  # a MuJoCo camera looks along its -z axis
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.stack([-x, -y, z], 1).flatten())
    return pos, quat


class MetaWorldEnv(BenchEnv):
    main_camera = "corner"
    wrist_cameras = ("gripperPOV",)
    rotate180 = ("corner", "corner2", "corner3", "gripperPOV", "topview")
    table = (-0.45, 0.45, 0.4, 0.9, 0.0)

    def _build_sim(self) -> None:
        # Imported here so suites/CLI errors do not pay Meta-World's import time.
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE
        from metaworld.policies import ENV_POLICY_MAP

        key = f"{self.task.env_name}-goal-observable"
        if key not in ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE:
            raise ValueError(f"Meta-World has no environment '{self.task.env_name}'")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[key](seed=0)
        self.env._freeze_rand_vec = False
        self.env.seeded_rand_vec = True
        self.env.max_path_length = max(self.env.max_path_length, self.task.max_steps + 1)
        self.expert = ENV_POLICY_MAP[self.task.env_name]()
        self.model, self.data = self.env.model, self.env.data
        m = self.model
        # The scene camera looks at the workspace from the front right, framed so that every
        # mw10 task's objects and expert trajectory stay in view: at 64x64 the stock `corner` view
        # left the push puck about 2 px wide (docs/recipe.md, "main view").
        cam = m.camera(self.main_camera).id
        m.cam_pos[cam], m.cam_quat[cam] = look_at(*MAIN_VIEW)
        # Hide the bookkeeping sites (end-effector markers, start points) but keep goal markers:
        # in goal-conditioned tasks the marker is the only way an image shows where the goal is.
        keep = {"goal", "mug_goal"}
        for i in range(m.nsite):
            if m.site(i).name not in keep:
                m.site_rgba[i, 3] = 0.0
        self._last_obs: np.ndarray | None = None
        self._last_info: dict | None = None  # the last step's info (None before the first step)

    def _reset_sim(self, seed: int) -> None:
        self.env.seed(int(seed))
        self._last_obs, _ = self.env.reset()
        self._last_info = None

    def _step_sim(self, action: np.ndarray) -> bool:
        self._last_obs, _, _, _, info = self.env.step(action.astype(np.float32))
        self._last_info = info
        return bool(info["success"])

    def progress(self) -> dict[str, float]:
        # Every v3 task reports `obj_to_target` (m, or the button/handle travel left): the quantity
        # its success test thresholds.
        info = self._last_info
        return {"obj_to_target": float(info["obj_to_target"])} if info and "obj_to_target" in info else {}

    def state(self) -> np.ndarray:
        return np.asarray(self._last_obs[:4], dtype=np.float32)

    def expert_action(self) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "constants may be too high": the env clips anyway
            act = self.expert.get_action(self._last_obs)
        return np.clip(np.asarray(act, dtype=np.float32), -1.0, 1.0)

    def skeleton_bodies(self) -> list[str]:
        return list(_SKELETON)

    def skeleton_edges(self) -> list[tuple[int, int]]:
        return list(_EDGES)

    def _robot_geoms(self) -> np.ndarray:
        return subtree_geoms(self.model, [self.model.body("base").id])

    def _avoid_points(self) -> list[np.ndarray]:
        pts = [self.data.xpos[self.model.body(b).id].copy() for b in self.task.object_bodies]
        pts.append(np.asarray(self._last_obs[36:39], dtype=np.float64))  # goal position
        pts.append(np.asarray(self._last_obs[:3], dtype=np.float64))
        return pts
