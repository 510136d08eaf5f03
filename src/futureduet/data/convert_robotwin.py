"""RoboTwin 2.0 raw HDF5 episodes -> LeRobot v3.0 (through data/lerobot_writer.py).

Source layout (RoboTwin-Platform/RoboTwin: `envs/utils/pkl2hdf5.py` writes it, `policy/*/process_data.py`
read it), one task setting per directory `data/<task>/<setting>/`:

    data/episode{i}.hdf5
        /joint_action/left_arm (T, 6)  left_gripper (T,)  right_arm (T, 6)  right_gripper (T,)
        /joint_action/vector (T, 14)   = [left_arm, left_gripper, right_arm, right_gripper]
        /observation/{head_camera,left_camera,right_camera,front_camera}/rgb (T,) |S  JPEG bytes
        /observation/<camera>/{intrinsic_cv, extrinsic_cv, cam2world_gl}  (calibration, unused here)
        /endpose/...                                                        (unused)
    instructions/episode{i}.json   {"seen": [str, ...], "unseen": [str, ...]}

The JPEGs are `cv2.imencode` of RGB arrays, so `cv2.imdecode` returns RGB directly (decoding them
with a standards-following decoder would swap red and blue).

Conversion follows RoboTwin's own policy converters (policy/ACT/process_data.py): frame j of T-1
output frames has state = vector[j], action = vector[j + 1] (the next joint target) and the images
of step j. Cameras map to the paper preset's keys: head -> observation.images.cam_high, left ->
cam_left_wrist, right -> cam_right_wrist. The task string is the first instruction of the chosen
pool ("seen" by default), so conversion is deterministic.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from futureduet.data.errors import DataError

CAMERAS = {
    "head_camera": "observation.images.cam_high",
    "left_camera": "observation.images.cam_left_wrist",
    "right_camera": "observation.images.cam_right_wrist",
}
DEFAULT_FPS = 25  # RoboTwin records no frame rate; 25 Hz is the value its LeRobot exports use


def decode_jpegs(blobs, episode: int, path: Path, key: str, size=None) -> np.ndarray:
    import cv2

    out = []
    for t, b in enumerate(blobs):
        img = cv2.imdecode(np.frombuffer(bytes(b), np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise DataError(f"{key}: frame {t} is not a decodable JPEG", episode=episode, file=path)
        if size is not None and img.shape[:2] != tuple(size):
            img = cv2.resize(img, (size[1], size[0]), interpolation=cv2.INTER_AREA)
        out.append(img)
    return np.stack(out)


def read_episode(path: Path, episode: int, size=None) -> dict:
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DataError(f"cannot open HDF5 ({e})", episode=episode, file=path) from None
    with f:
        ja = f.get("joint_action")
        if ja is None:
            raise DataError("no /joint_action group", episode=episode, file=path)
        if "vector" in ja:
            vec = np.asarray(ja["vector"], dtype=np.float32)
        else:
            parts = [np.asarray(ja[k], np.float32).reshape(len(ja[k]), -1) for k in
                     ("left_arm", "left_gripper", "right_arm", "right_gripper")]
            vec = np.concatenate(parts, 1)
        obs = f.get("observation")
        missing = [c for c in CAMERAS if obs is None or c not in obs or "rgb" not in obs[c]]
        if missing:
            raise DataError(f"missing camera(s) {missing} under /observation", episode=episode, file=path)
        frames = {CAMERAS[c]: decode_jpegs(obs[c]["rgb"][()], episode, path, c, size) for c in CAMERAS}
    n = {k: len(v) for k, v in frames.items()} | {"joint_action/vector": len(vec)}
    if len(set(n.values())) != 1:
        raise DataError(f"mismatched lengths {n}", episode=episode, file=path)
    if len(vec) < 2:
        raise DataError("episode has fewer than 2 steps", episode=episode, file=path)
    if not np.isfinite(vec).all():
        raise DataError(f"non-finite joint values at step {int(np.nonzero(~np.isfinite(vec).all(1))[0][0])}", episode=episode, file=path)
    out = {k: v[:-1] for k, v in frames.items()}
    out["observation.state"] = vec[:-1]
    out["action"] = vec[1:]
    return out


def instruction(task_dir: Path, episode: int, pool: str = "seen") -> str:
    p = task_dir / "instructions" / f"episode{episode}.json"
    if not p.is_file():
        raise DataError("instruction file missing", episode=episode, file=p)
    data = json.loads(p.read_text())
    texts = data.get(pool) or data.get("seen") or []
    if not texts:
        raise DataError(f"no '{pool}' instructions", episode=episode, file=p)
    return str(texts[0])


def convert_robotwin(task_dir, out, *, episodes: int | None = None, size=None, pool: str = "seen",
                     fps: int = DEFAULT_FPS, overwrite: bool = False) -> dict:
    from futureduet.data.lerobot_writer import LeRobotV3Writer

    task_dir = Path(task_dir)
    files = sorted((task_dir / "data").glob("episode*.hdf5"), key=lambda p: int(re.sub(r"\D", "", p.stem) or 0))
    if not files:
        raise DataError("no data/episode*.hdf5 files (expected a RoboTwin data/<task>/<setting>/ dir)", file=task_dir)
    files = files[:episodes] if episodes else files
    writer = None
    for path in files:
        i = int(re.sub(r"\D", "", path.stem))
        ep = read_episode(path, i, size)
        if writer is None:
            feats = {k: {"dtype": "video", "shape": list(ep[k].shape[1:]), "names": ["height", "width", "channels"]}
                     for k in CAMERAS.values()}
            feats["observation.state"] = {"dtype": "float32", "shape": [14], "names": None}
            feats["action"] = {"dtype": "float32", "shape": [14], "names": None}
            writer = LeRobotV3Writer(out, fps=fps, features=feats, robot_type="aloha-agilex", overwrite=overwrite)
        writer.add_episode(ep, task=instruction(task_dir, i, pool))
    info = writer.finalize()
    from futureduet.data.stats import write_dataset_stats

    write_dataset_stats(out)  # so a converted dataset trains at once (`data stats` recomputes)
    return info
