"""Skeleton maps for datasets without recorded link positions: forward kinematics from a URDF.

Optional dependency: pytorch-kinematics (`pip install pytorch-kinematics`, tested with 0.10). A
robot description JSON (passed as `futureduet cache --robot FILE`) says how to get the links:

    {"urdf": "panda.urdf",                      # relative to the JSON file, or absolute
     "joint_names": ["panda_joint1", ...],      # URDF joints, in the order of state_indices
     "state_indices": [0, 1, 2, 3, 4, 5, 6],    # which observation.state dims hold those joints
     "links": ["panda_link0", ..., "panda_hand"],
     "edges": [[0, 1], [1, 2], ...],            # bones, index pairs into links
     "base_to_world": 4x4 (optional, identity by default),
     "intrinsics": 3x3, "extrinsics": 4x4,      # main camera (world -> camera, OpenCV axes)
     "image_size": [H, W]}                      # the image the intrinsics refer to

Bimanual robots: list both arms' joints and links; joints not listed are held at 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from futureduet.data.errors import DataError
from futureduet.json_files import read_json_object
from futureduet.targets.masks import project_points, rasterize_skeleton


@dataclass
class RobotDescription:
    urdf: Path
    joint_names: list[str]
    state_indices: list[int]
    links: list[str]
    edges: list[tuple[int, int]]
    base_to_world: np.ndarray
    intrinsics: np.ndarray
    extrinsics: np.ndarray
    image_size: tuple[int, int]

    @classmethod
    def load(cls, path: str | Path) -> RobotDescription:
        path = Path(path)
        d = read_json_object(path, lambda m: DataError(m, file=path), what="robot description")
        need = ["urdf", "joint_names", "state_indices", "links", "edges", "intrinsics", "extrinsics", "image_size"]
        missing = [k for k in need if k not in d]
        if missing:
            raise DataError(f"robot description lacks {missing}", file=path)
        if len(d["joint_names"]) != len(d["state_indices"]):
            raise DataError("joint_names and state_indices must have the same length", file=path)
        urdf = Path(d["urdf"]) if Path(d["urdf"]).is_absolute() else path.parent / d["urdf"]
        return cls(urdf, list(d["joint_names"]), [int(i) for i in d["state_indices"]], list(d["links"]),
                   [tuple(e) for e in d["edges"]], np.asarray(d.get("base_to_world", np.eye(4)), np.float64),
                   np.asarray(d["intrinsics"], np.float64), np.asarray(d["extrinsics"], np.float64),
                   tuple(int(v) for v in d["image_size"]))


class UrdfSkeleton:
    """Batched FK of the listed links; `maps(state (T, S), map_hw)` -> uint8 (T, 1, H, W), valid (T,)."""

    def __init__(self, robot: RobotDescription):
        try:
            import pytorch_kinematics as pk
        except ImportError:
            raise ImportError("URDF skeletons need pytorch-kinematics: pip install pytorch-kinematics") from None
        if not robot.urdf.is_file():
            raise DataError("URDF file is missing", file=robot.urdf)
        self.robot = robot
        self.chain = pk.build_chain_from_urdf(robot.urdf.read_bytes()).to(dtype=torch.float64)
        self.params = self.chain.get_joint_parameter_names()
        unknown = [j for j in robot.joint_names if j not in self.params]
        if unknown:
            raise DataError(f"joints {unknown} are not movable joints of the URDF; it has {self.params}", file=robot.urdf)
        frames = set(self.chain.get_frame_names(exclude_fixed=False))  # include the root and fixed links
        bad = [name for name in robot.links if name not in frames]
        if bad:
            raise DataError(f"links {bad} are not in the URDF", file=robot.urdf)

    def link_positions(self, state: np.ndarray) -> np.ndarray:
        """(T, S) states -> (T, L, 3) world positions of the listed links."""
        th = torch.zeros(state.shape[0], len(self.params), dtype=torch.float64)
        for name, si in zip(self.robot.joint_names, self.robot.state_indices, strict=True):
            th[:, self.params.index(name)] = torch.as_tensor(state[:, si], dtype=torch.float64)
        fk = self.chain.forward_kinematics(th)
        pos = torch.stack([fk[name].get_matrix()[:, :3, 3] for name in self.robot.links], 1).numpy()  # base frame
        b = self.robot.base_to_world
        return pos @ b[:3, :3].T + b[:3, 3]

    def maps(self, state: np.ndarray, map_hw, sigma: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
        pts = self.link_positions(np.asarray(state, np.float64))
        out = np.zeros((len(pts), 1, *map_hw), np.uint8)
        valid = np.zeros(len(pts), bool)
        for t, p in enumerate(pts):
            uv, z = project_points(p, self.robot.intrinsics, self.robot.extrinsics)
            heat, ok = rasterize_skeleton(uv, z, self.robot.edges, self.robot.image_size, map_hw, sigma)
            out[t, 0] = np.round(heat * 255).astype(np.uint8)
            valid[t] = ok
        return torch.from_numpy(out), torch.from_numpy(valid)
