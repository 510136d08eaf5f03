"""LIBERO's original robomimic-style HDF5 demonstrations -> LeRobot v3.0 (data/lerobot_writer.py).

Source layout (Lifelong-Robot-Learning/LIBERO `scripts/create_dataset.py`, which writes the
released `<TASK>_demo.hdf5` files):

    /data                      attrs: problem_info (JSON with "language_instruction"), env_args,
                                      bddl_file_name, macros_image_convention, num_demos, total
    /data/demo_{i}/actions     (T, 7)   delta EEF pose (6) + gripper command (1), in [-1, 1]
    /data/demo_{i}/obs/agentview_rgb    (T, 128, 128, 3) uint8   scene camera
    /data/demo_{i}/obs/eye_in_hand_rgb  (T, 128, 128, 3) uint8   wrist camera
    /data/demo_{i}/obs/ee_pos (T, 3), ee_ori (T, 3) axis-angle, ee_states (T, 6),
                   gripper_states (T, 2), joint_states (T, 7)
    /data/demo_{i}/{states, robot_states, rewards, dones}          (unused here)

Images were rendered with robosuite's OpenGL convention (upside down); like openpi's LIBERO
client and converted datasets we rotate them by 180 degrees ([::-1, ::-1]). State is openpi's 8-D
LIBERO state: ee_pos (3) + ee_ori axis-angle (3) + gripper_states (2). Keys follow the
paper-libero preset: observation.images.image, observation.images.wrist_image.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from futureduet.data.errors import DataError

CAMERAS = {"agentview_rgb": "observation.images.image", "eye_in_hand_rgb": "observation.images.wrist_image"}
DEFAULT_FPS = 20  # LIBERO's control_freq in create_dataset.py


def _resize(frames: np.ndarray, size) -> np.ndarray:
    if size is None or frames.shape[1:3] == tuple(size):
        return frames
    import cv2

    return np.stack([cv2.resize(f, (size[1], size[0]), interpolation=cv2.INTER_AREA) for f in frames])


def read_demo(f, name: str, episode: int, path: Path, size=None) -> dict:
    g = f["data"][name]
    if "obs" not in g or "actions" not in g:
        raise DataError(f"{name} lacks obs/ or actions", episode=episode, file=path)
    obs = g["obs"]
    missing = [k for k in (*CAMERAS, "ee_pos", "ee_ori", "gripper_states") if k not in obs]
    if missing:
        raise DataError(f"{name}/obs lacks {missing}", episode=episode, file=path)
    out = {v: _resize(np.ascontiguousarray(np.asarray(obs[k])[:, ::-1, ::-1]), size) for k, v in CAMERAS.items()}
    state = np.concatenate([np.asarray(obs[k], np.float32).reshape(len(obs[k]), -1)
                            for k in ("ee_pos", "ee_ori", "gripper_states")], 1)
    actions = np.asarray(g["actions"], np.float32)
    n = {k: len(v) for k, v in out.items()} | {"state": len(state), "actions": len(actions)}
    if len(set(n.values())) != 1:
        raise DataError(f"{name}: mismatched lengths {n}", episode=episode, file=path)
    for key, arr in (("state", state), ("actions", actions)):
        if not np.isfinite(arr).all():
            raise DataError(f"{name}: non-finite {key} at step {int(np.nonzero(~np.isfinite(arr).all(1))[0][0])}",
                            episode=episode, file=path)
    out["observation.state"] = state
    out["action"] = actions
    return out


def task_of(f, path: Path) -> str:
    try:
        return str(json.loads(f["data"].attrs["problem_info"])["language_instruction"]).strip()
    except (KeyError, json.JSONDecodeError, TypeError) as e:
        raise DataError(f"/data attrs lack problem_info.language_instruction ({e})", file=path) from None


def convert_libero(files, out, *, size=None, fps: int = DEFAULT_FPS, overwrite: bool = False) -> dict:
    import h5py

    from futureduet.data.lerobot_writer import LeRobotV3Writer

    writer, episode = None, 0
    for path in sorted(Path(p) for p in files):
        try:
            f = h5py.File(path, "r")
        except OSError as e:
            raise DataError(f"cannot open HDF5 ({e})", file=path) from None
        with f:
            if "data" not in f:
                raise DataError("no /data group (not a LIBERO/robomimic demo file)", file=path)
            task = task_of(f, path)
            demos = sorted(f["data"].keys(), key=lambda s: int(re.sub(r"\D", "", s) or 0))
            for name in demos:
                ep = read_demo(f, name, episode, path, size)
                if writer is None:
                    feats = {k: {"dtype": "video", "shape": list(ep[k].shape[1:]), "names": ["height", "width", "channels"]}
                             for k in CAMERAS.values()}
                    feats["observation.state"] = {"dtype": "float32", "shape": [8], "names": None}
                    feats["action"] = {"dtype": "float32", "shape": [7], "names": None}
                    writer = LeRobotV3Writer(out, fps=fps, features=feats, robot_type="panda", overwrite=overwrite)
                writer.add_episode(ep, task=task)
                episode += 1
    if writer is None:
        raise DataError("no demonstrations found in the given files")
    info = writer.finalize()
    from futureduet.data.stats import write_dataset_stats

    write_dataset_stats(out)  # so a converted dataset trains at once (`data stats` recomputes)
    return info
