"""Fast offscreen rendering of MuJoCo cameras, segmentation, and calibrated camera matrices.

Every simulator in the embedded benchmark renders through `CameraRig`, so images, masks and
projected skeletons share one convention:

* Images are upright uint8 (H, W, 3). Cameras listed in `rotate180` (Meta-World's scene
  cameras, robosuite's cameras) come out of MuJoCo rotated by 180 degrees and are turned back
  here (a rotation, not a mirror, so left stays left).
* Pixel coordinates are continuous, pixel (row i, col j) covers [j, j+1) x [i, i+1); the centre
  of the image is (W/2, H/2).
* `extrinsics` is the world-to-camera 4x4 in the OpenCV convention (x right, y down, z forward)
  of the STORED (already rotated) image, so `K @ (E @ p_world)[:3]` gives (u*z, v*z, z) directly.
"""

from __future__ import annotations

import os

# EGL renders headless without a display server; must be set before mujoco is imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import atexit
import threading
import weakref
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

_LIVE_RIGS: weakref.WeakSet = weakref.WeakSet()
_EXIT_HOOK = False
# Creating and freeing GL contexts one thread at a time: mujoco's EGL backend initialises its
# display on the first context without a lock, so threads that start together (`eval sim
# --batch N`) could each initialise it and register its terminate hook, one of them after
# `_close_live_rigs`, which then ran on a terminated display (an EGLError traceback per renderer
# at exit in 3 of 21 runs of 8 threads creating rigs at once before this lock, 0 of 40 after).
_GL_LOCK = threading.Lock()


def _close_live_rigs() -> None:
    # Renderers left open are otherwise freed by the garbage collector after mujoco's EGL
    # backend has terminated the display (its own atexit hook), printing an EGLError traceback
    # per renderer at interpreter exit. Registered after the first GL context exists, so after
    # that hook, this runs before it (atexit is last-in, first-out).
    for rig in list(_LIVE_RIGS):
        rig.close()


# Callback that appends extra visual-only geoms (distractors) to a freshly updated scene.
SceneHook = Callable[[mujoco.MjvScene], None]


def tune_model_for_cpu(model: mujoco.MjModel, shadowsize: int = 512) -> None:
    """Cheap offscreen rendering: small shadow maps and no multisampling (see machine.md)."""
    model.vis.quality.shadowsize = shadowsize
    model.vis.quality.offsamples = 0


def camera_id(model: mujoco.MjModel, name: str) -> int:
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cid < 0:
        names = [model.camera(i).name for i in range(model.ncam)]
        raise ValueError(f"camera '{name}' not in model; cameras: {names}")
    return cid


def intrinsics(model: mujoco.MjModel, cam: int, height: int, width: int) -> np.ndarray:
    """3x3 pinhole matrix; MuJoCo's fovy is the vertical field of view, pixels are square."""
    fovy = np.deg2rad(model.cam_fovy[cam])
    f = 0.5 * height / np.tan(0.5 * fovy)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]], dtype=np.float64)


def extrinsics(data: mujoco.MjData, cam: int, rotated180: bool) -> np.ndarray:
    """World-to-camera 4x4 (OpenCV axes) for the stored image; call after mj_forward."""
    cam_to_world = data.cam_xmat[cam].reshape(3, 3)  # columns: camera x, y, z axes (MuJoCo: -z looks)
    # MuJoCo camera frame -> OpenCV: flip y and z. A 180-degree image rotation flips x and y again.
    flip = np.diag([-1.0, 1.0, -1.0]) if rotated180 else np.diag([1.0, -1.0, -1.0])
    rot = flip @ cam_to_world.T
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = -rot @ data.cam_xpos[cam]
    return out


def project(points: np.ndarray, k: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (..., 3) -> pixel coords (..., 2) and depth (...,); depth <= 0 is behind."""
    p = points @ e[:3, :3].T + e[:3, 3]
    z = p[..., 2]
    safe = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = (p[..., :2] / safe[..., None]) * np.array([k[0, 0], k[1, 1]]) + k[:2, 2]
    return uv, z


class CameraRig:
    """One offscreen context per image size; renders RGB and geom-level segmentation.

    MuJoCo allows one GL context per thread to be current, so one rig per environment process.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        height: int,
        width: int,
        rotate180: Sequence[str] = (),
        scene_hook: SceneHook | None = None,
    ) -> None:
        max_w, max_h = model.vis.global_.offwidth, model.vis.global_.offheight
        if width > max_w or height > max_h:
            # The offscreen framebuffer is sized from the model; grow it instead of failing.
            model.vis.global_.offwidth = max(width, max_w)
            model.vis.global_.offheight = max(height, max_h)
        self.model = model
        self.height, self.width = height, width
        self.rotate180 = set(rotate180)
        self.scene_hook = scene_hook
        with _GL_LOCK:
            self._renderer = mujoco.Renderer(model, height, width, max_geom=2000)
            _LIVE_RIGS.add(self)
            global _EXIT_HOOK
            if not _EXIT_HOOK:
                atexit.register(_close_live_rigs)
                _EXIT_HOOK = True
        flags = self._renderer.scene.flags
        # Shadows, reflections and the skybox each cost an extra pass on llvmpipe (CPU GL);
        # without them a 64x64 frame renders ~3x faster (measured: 38 ms -> 13 ms on 2 cores).
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        self._seg_on = False

    def _update(self, data: mujoco.MjData, camera: str) -> None:
        self._renderer.update_scene(data, camera=camera)
        if self.scene_hook is not None:
            self.scene_hook(self._renderer.scene)

    def _fix(self, img: np.ndarray, camera: str) -> np.ndarray:
        return np.ascontiguousarray(img[::-1, ::-1]) if camera in self.rotate180 else img.copy()

    def rgb(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """uint8 (H, W, 3), upright; a fresh copy (the renderer reuses its buffer)."""
        if self._seg_on:
            self._renderer.disable_segmentation_rendering()
            self._seg_on = False
        self._update(data, camera)
        return self._fix(self._renderer.render(), camera)

    def segmentation(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """int32 (H, W, 2): (object id, mjtObj type) per pixel; (-1, -1) is background."""
        if not self._seg_on:
            self._renderer.enable_segmentation_rendering()
            self._seg_on = True
        self._update(data, camera)
        return self._fix(self._renderer.render(), camera)

    def camera_matrices(self, data: mujoco.MjData, camera: str) -> tuple[np.ndarray, np.ndarray]:
        cid = camera_id(self.model, camera)
        return (
            intrinsics(self.model, cid, self.height, self.width),
            extrinsics(data, cid, camera in self.rotate180),
        )

    def close(self) -> None:
        with _GL_LOCK:
            self._renderer.close()


def add_box_geom(scene: mujoco.MjvScene, pos: np.ndarray, size: np.ndarray, rgba: np.ndarray,
                 geom_type: int = mujoco.mjtGeom.mjGEOM_BOX) -> None:
    """Append a visual-only geom to a scene (used for distractors); silently skips when full."""
    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, geom_type, np.asarray(size, np.float64), np.asarray(pos, np.float64),
                        np.eye(3).flatten(), np.asarray(rgba, np.float32))
    # objtype UNKNOWN/objid -1: distractors never enter the oracle masks.
    g.objtype = int(mujoco.mjtObj.mjOBJ_UNKNOWN)
    g.objid = -1
    g.segid = -1
    scene.ngeom += 1
