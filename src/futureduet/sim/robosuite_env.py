"""robosuite two-arm tasks (two Pandas side by side, RoboTwin-like) with both wrist cameras.

Conventions (docs/interfaces.md):
* action (14,): per arm [dx, dy, dz, dax, day, daz, gripper] in [-1, 1]; robosuite's BASIC
  controller (OSC_POSE, delta input in the robot base frame) scales them to 5 cm and 0.5 rad per
  control step; gripper +1 closes. TwoArmPegInHole has no grippers: dims 6 and 13 are ignored.
* state (14,): per arm eef xyz (m, world) + eef orientation as axis-angle (rad) + gripper
  opening (finger separation in m; 0 without a gripper).
* main camera `frontview` (moved 20% towards the table), wrists `robot0_eye_in_hand` (left
  image key, robot0 stands at -y) and `robot1_eye_in_hand` (right). MuJoCo's Renderer returns
  these upright, so no flip is needed (robosuite's own renderer is the one that flips).
"""

from __future__ import annotations

import itertools
import logging
import warnings

import numpy as np

from futureduet.sim.base_env import BenchEnv
from futureduet.sim.randomize import subtree_geoms

_ARM = [f"link{i}" for i in range(8)] + ["right_hand"]


# robosuite's `frontview` looks at the origin; TwoArmHandover's table sits in front of robot 0
# (y = -0.45) and the handover happens at y ~ 0, so aim between them and widen the view a little.
_MAIN_CAMERA = {"TwoArmHandover": {"pos": (1.2, -0.15, 1.65), "lookat": (-0.25, -0.15, 0.95), "fovy": 60.0}}


def _aim_camera(model, cam: int, pos, lookat, fovy: float) -> None:
    """Place a fixed world camera at `pos` looking at `lookat` (world z up in the image)."""
    import mujoco

    fwd = np.asarray(lookat, dtype=np.float64) - np.asarray(pos, dtype=np.float64)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([right, up, -fwd]).reshape(-1))  # camera looks along -z
    model.cam_pos[cam], model.cam_quat[cam], model.cam_fovy[cam] = pos, quat, fovy


def _drop_below_error(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR


def _quiet_robosuite() -> None:
    # robosuite logs warnings per missing optional dependency on import and per controller part
    # on every build; keep the CLI readable. A filter, not a level: robosuite's DefaultLogger
    # resets its logger to INFO when it is imported, which would undo a level set before.
    for name in ("robosuite", "robosuite_logs"):
        logger = logging.getLogger(name)
        if _drop_below_error not in logger.filters:
            logger.addFilter(_drop_below_error)


class RobosuiteEnv(BenchEnv):
    main_camera = "frontview"
    wrist_cameras = ("robot0_eye_in_hand", "robot1_eye_in_hand")
    rotate180 = ()
    table = (-0.3, 0.3, -0.4, 0.4, 0.8)

    def _build_sim(self) -> None:
        _quiet_robosuite()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import robosuite
            from robosuite.controllers import load_composite_controller_config

            # robosuite 1.5 draws everything random (object geometry such as TwoArmHandover's
            # 10-25 cm hammer handle, placements, robot init noise) from one Generator, env.rng,
            # shared by reference with its placement samplers. seed=0 fixes the geometry, drawn
            # once at build (hard_reset=False), so every worker process builds the same objects.
            self.env = robosuite.make(
                self.task.env_name, robots=["Panda", "Panda"], env_configuration="parallel",
                controller_configs=load_composite_controller_config(controller="BASIC"),
                has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False,
                control_freq=self.suite.fps, horizon=10_000, ignore_done=True,
                hard_reset=False,  # reuse one MjModel across resets (ours holds renderer + snapshot)
                seed=0,
            )
        self.env.reset()
        self.model, self.data = self.env.sim.model._model, self.env.sim.data._data
        m = self.model
        cam = m.camera(self.main_camera).id
        if self.task.env_name in _MAIN_CAMERA:
            _aim_camera(m, cam, **_MAIN_CAMERA[self.task.env_name])
        else:
            m.cam_pos[cam] += 0.2 * (np.array([0.0, 0.0, 0.9]) - m.cam_pos[cam])
        self._show_light_geoms()
        table_z = 0.8 if any(m.body(i).name == "table" for i in range(m.nbody)) else 0.0
        self.table = (-0.3, 0.3, -0.4, 0.4, table_z)
        self._has_gripper = [r.has_gripper["right"] if isinstance(r.has_gripper, dict) else r.has_gripper
                             for r in self.env.robots]
        self._has_gripper = [bool(g) and self.task.env_name != "TwoArmPegInHole" for g in self._has_gripper]
        from futureduet.sim.robosuite_experts import make_expert

        self.expert = make_expert(self.task.env_name, self)
        self._obs: dict = {}

    def _show_light_geoms(self) -> None:
        """What the cameras draw. robosuite's own viewer hides collision geoms (group 0); drawn
        by default they cover the arms in green and yellow. Its Panda visual meshes, though,
        have 336k triangles, which cost ~95 ms of a 110 ms 64x64 frame on llvmpipe (CPU GL).
        So the robots are drawn with their collision meshes (29k triangles), coloured like the
        visual meshes of the same body, and everything else with its visual geoms: a frame
        takes ~16 ms. Only rendering changes (geom groups and colours), never physics."""
        m = self.model
        hidden = 3  # mujoco draws geom groups 0-2 by default
        robot = np.zeros(m.ngeom, dtype=bool)
        robot[self._robot_geoms()] = True
        visual = m.geom_group == 1
        colour = {}
        for g in np.nonzero(robot & visual)[0]:
            rgba = m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g]
            colour.setdefault(int(m.geom_bodyid[g]), []).append(rgba.copy())
        for g in range(m.ngeom):
            if m.geom_group[g] == 0 and robot[g]:
                body = int(m.geom_bodyid[g])
                # A body without visual geoms keeps its collision colour.
                if body in colour:
                    m.geom_rgba[g] = np.mean(colour[body], axis=0)
                    m.geom_matid[g] = -1
            elif (m.geom_group[g] == 1 and robot[g]) or m.geom_group[g] == 0:
                m.geom_group[g] = hidden

    # ---- physics ------------------------------------------------------------------------------
    def _reset_sim(self, seed: int) -> None:
        # Re-seed robosuite's Generator in place (its samplers hold the same object), so the
        # placement depends on the episode seed only, not on earlier episodes in this process.
        self.env.rng.bit_generator.state = np.random.default_rng(int(seed)).bit_generator.state
        self.env.deterministic_reset = False
        self._obs = self.env.reset()
        self.expert.reset()

    def reset_expert(self) -> None:
        self.expert.reset()

    def _step_sim(self, action: np.ndarray) -> bool:
        act = action if self.env.action_dim == 14 else np.concatenate([action[0:6], action[7:13]])
        self._obs, _, _, _ = self.env.step(act)
        return bool(self.env._check_success())

    # ---- observations -------------------------------------------------------------------------
    def eef_pos(self, arm: int) -> np.ndarray:
        return np.asarray(self._obs[f"robot{arm}_eef_pos"], dtype=np.float64)

    def eef_mat(self, arm: int) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        return Rotation.from_quat(self._obs[f"robot{arm}_eef_quat"]).as_matrix()  # robosuite: xyzw

    def gripper_opening(self, arm: int) -> float:
        if not self._has_gripper[arm]:
            return 0.0
        q = self._obs[f"robot{arm}_gripper_qpos"]
        return float(q[0] - q[1])

    def state(self) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        parts = []
        for arm in (0, 1):
            rotvec = Rotation.from_matrix(self.eef_mat(arm)).as_rotvec()
            parts.append(np.concatenate([self.eef_pos(arm), rotvec, [self.gripper_opening(arm)]]))
        return np.concatenate(parts).astype(np.float32)

    def expert_action(self) -> np.ndarray:
        return np.clip(self.expert.act(), -1.0, 1.0).astype(np.float32)

    # ---- oracle / randomisation ---------------------------------------------------------------
    def skeleton_bodies(self) -> list[str]:
        names = {self.model.body(i).name for i in range(self.model.nbody)}
        out = []
        for arm in (0, 1):
            out += [f"robot{arm}_{b}" for b in _ARM]
            out += [f"gripper{arm}_right_{f}" for f in ("leftfinger", "rightfinger")
                    if f"gripper{arm}_right_{f}" in names]
        return out

    def skeleton_edges(self) -> list[tuple[int, int]]:
        names = self.skeleton_bodies()
        edges = []
        for arm in (0, 1):
            chain = [i for i, n in enumerate(names) if n.startswith(f"robot{arm}_")]
            edges += list(itertools.pairwise(chain))
            hand = chain[-1]
            edges += [(hand, i) for i, n in enumerate(names) if n.startswith(f"gripper{arm}_")]
        return edges

    def _robot_geoms(self) -> np.ndarray:
        m = self.model
        roots = [b for b in range(m.nbody)
                 if m.body(b).name.startswith(("robot0_", "robot1_", "gripper0", "gripper1", "mount0",
                                               "mount1", "fixed_mount"))]
        return subtree_geoms(m, roots)

    def _avoid_points(self) -> list[np.ndarray]:
        pts = [self.data.xpos[self.model.body(b).id].copy() for b in self.task.object_bodies]
        return pts + [self.eef_pos(0), self.eef_pos(1)]
