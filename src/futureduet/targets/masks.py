"""Interaction masks and skeleton maps of the main view, per frame, at `cfg.aux.map_size`.

Sources, in order of preference:
1. Simulator oracle (`DATASET/oracle/`, written by `futureduet sim demos`): exact segmentation
   masks (channel 0 manipulated object, 1 target region) and robot link world positions with the
   main camera's calibration. See `OracleEpisode` for the files read.
2. SAM 3 (`Sam3Masker`): transformers `Sam3Model` with text prompts naming the object and target
   region per task, from a vocabulary JSON file, loaded from a local directory.
Skeletons are rasterised from 2-D projections of the link positions (`rasterize_skeleton`):
bones drawn with a Gaussian profile of width `sigma` map-pixels, values in [0, 1].

Validity (what the loss may use): a mask channel is valid for an episode's frames when the oracle
channel is non-empty somewhere in the episode (a task without a target region leaves channel 1
empty everywhere, which is "no target", not "target occluded"); a SAM 3 channel is valid on the
frames where SAM 3 detected an instance above threshold; a skeleton is valid when at least one
bone projects in front of the camera.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from futureduet.data.errors import DataError
from futureduet.data.transforms import resize_masks
from futureduet.json_files import read_json_object


# ----------------------------------------------------------------------------- skeletons
def project_points(points: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray):
    """World points (..., 3) -> pixels (..., 2) and depth (...,), OpenCV camera convention
    (extrinsics world->camera 4x4, x right, y down, z forward), as in sim/render.py."""
    p = points @ extrinsics[:3, :3].T + extrinsics[:3, 3]
    z = p[..., 2]
    safe = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = p[..., :2] / safe[..., None] * np.array([intrinsics[0, 0], intrinsics[1, 1]]) + intrinsics[:2, 2]
    return uv, z


def rasterize_skeleton(
    uv: np.ndarray, depth: np.ndarray, edges, image_hw: tuple[int, int], map_hw: tuple[int, int], sigma: float = 1.0
) -> tuple[np.ndarray, bool]:
    """Pixels uv (L, 2) of the stored image -> float32 (Hm, Wm) map in [0, 1] and a valid flag."""
    hm, wm = map_hw
    scale = np.array([wm / image_hw[1], hm / image_hw[0]])
    pts = uv * scale
    ys, xs = np.mgrid[0:hm, 0:wm]
    grid = np.stack([xs + 0.5, ys + 0.5], -1).reshape(-1, 2)  # pixel centres
    best = np.full(grid.shape[0], np.inf)
    any_bone = False
    for a, b in edges:
        if depth[a] <= 0 or depth[b] <= 0:
            continue  # behind the camera: no meaningful projection
        any_bone = True
        p, q = pts[a], pts[b]
        d = q - p
        t = np.clip(((grid - p) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
        dist2 = ((grid - (p + t[:, None] * d)) ** 2).sum(1)
        best = np.minimum(best, dist2)
    heat = np.exp(-best / (2 * sigma**2)).reshape(hm, wm).astype(np.float32)
    return (heat if any_bone else np.zeros((hm, wm), np.float32)), any_bone


# ----------------------------------------------------------------------------- oracle
@dataclass
class OracleEpisode:
    """One episode's oracle data, format `futureduet-oracle` v1 (src/futureduet/sim/oracle.py):
    `DATASET/oracle/episode_{index:06d}.npz` with `masks` uint8 (T, C, H, W) {0,1}, `mask_valid`
    bool (C,), `link_positions` float32 (T, L, 3) world, `skeleton_edges` int (E, 2),
    `intrinsics` (3, 3) and `extrinsics` (4, 4) of the main camera, `image_size` (H, W)."""

    masks: np.ndarray | None
    mask_valid: np.ndarray | None
    links: np.ndarray | None
    edges: np.ndarray | None
    intrinsics: np.ndarray | None
    extrinsics: np.ndarray | None
    image_size: tuple[int, int] | None
    path: Path

    @classmethod
    def load(cls, dataset_root: Path, episode: int) -> OracleEpisode | None:
        path = Path(dataset_root) / "oracle" / f"episode_{episode:06d}.npz"
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                get = lambda k: z[k] if k in z.files else None
                size = get("image_size")
                return cls(get("masks"), get("mask_valid"), get("link_positions"), get("skeleton_edges"),
                           get("intrinsics"), get("extrinsics"), tuple(int(v) for v in size) if size is not None else None, path)
        except Exception as e:  # noqa: BLE001 - any reader failure becomes a DataError naming the file
            raise DataError(f"cannot read oracle file ({e})", episode=episode, file=path) from None


def has_oracle(dataset_root: Path) -> bool:
    return any((Path(dataset_root) / "oracle").glob("episode_*.npz"))


def oracle_masks(orc: OracleEpisode, length: int, channels: int, map_hw, episode: int):
    """-> masks uint8 (T, C, Hm, Wm), valid bool (T, C)."""
    if orc.masks is None:
        raise DataError("oracle file has no 'masks'", episode=episode, file=orc.path)
    m = orc.masks
    if m.ndim != 4 or m.shape[0] != length:
        raise DataError(f"oracle masks have shape {m.shape}, expected ({length}, C, H, W)", episode=episode, file=orc.path)
    if m.shape[1] < channels:
        raise DataError(f"oracle masks have {m.shape[1]} channels, config needs {channels}", episode=episode, file=orc.path)
    out = resize_masks(m[:, :channels], map_hw)
    if orc.mask_valid is not None:  # the simulator knows which channels the task defines
        per_channel = torch.as_tensor(np.asarray(orc.mask_valid, bool)[:channels])
    else:  # otherwise: a channel used anywhere in the episode is defined
        per_channel = out.flatten(2).any(-1).any(0)
    return out, per_channel.unsqueeze(0).expand(length, -1).clone()


def oracle_skeletons(orc: OracleEpisode, length: int, image_hw, map_hw, episode: int, sigma: float = 1.0):
    """image_hw: size of the image the intrinsics refer to (the oracle's image_size if recorded)."""
    image_hw = orc.image_size or image_hw
    """-> skeletons uint8 (T, 1, Hm, Wm) (value * 255), valid bool (T,)."""
    for name in ("links", "intrinsics", "extrinsics", "edges"):
        if getattr(orc, name) is None:
            raise DataError(f"oracle file has no {name!r} (needed for skeleton maps)", episode=episode, file=orc.path)
    if orc.links.shape[0] != length:
        raise DataError(f"oracle links have {orc.links.shape[0]} frames, episode has {length}", episode=episode, file=orc.path)
    maps, valid = np.zeros((length, 1, *map_hw), np.uint8), np.zeros(length, bool)
    for t in range(length):
        ext = orc.extrinsics[t] if orc.extrinsics.ndim == 3 else orc.extrinsics
        uv, z = project_points(orc.links[t].astype(np.float64), orc.intrinsics, ext)
        heat, ok = rasterize_skeleton(uv, z, orc.edges.tolist(), image_hw, map_hw, sigma)
        maps[t, 0] = np.round(heat * 255).astype(np.uint8)
        valid[t] = ok
    return torch.from_numpy(maps), torch.from_numpy(valid)


# ----------------------------------------------------------------------------- SAM 3
def load_vocabulary(path: str | Path) -> dict[str, list[str | None]]:
    """JSON `{"<task string>": ["<object phrase>", "<target phrase or null>"], ...}`."""
    data = read_json_object(path, lambda m: DataError(m, file=path), what="SAM 3 vocabulary")
    if not all(isinstance(v, list) for v in data.values()):
        raise DataError('vocabulary must map task strings to lists of phrases, e.g. {"open the drawer": ["drawer handle", null]}', file=path)
    return data


class Sam3Masker:
    """Text-prompted masks with transformers' Sam3Model from a local directory (model weights, a
    tokenizer, and optionally preprocessor_config.json for the image mean/std)."""

    def __init__(self, path: str | Path, vocabulary: dict, threshold: float = 0.3, device: str = "cpu"):
        from transformers import AutoTokenizer, Sam3Model

        path = Path(path)
        if not (path / "config.json").is_file():
            raise FileNotFoundError(f"no SAM 3 checkpoint at {path} (config.json missing)")
        self.model = Sam3Model.from_pretrained(str(path)).eval().to(device)
        self.tokenizer = AutoTokenizer.from_pretrained(str(path), local_files_only=True)
        pp = path / "preprocessor_config.json"
        stats = json.loads(pp.read_text()) if pp.is_file() else {}
        self.mean = torch.tensor(stats.get("image_mean", [0.5] * 3)).view(1, 3, 1, 1)
        self.std = torch.tensor(stats.get("image_std", [0.5] * 3)).view(1, 3, 1, 1)
        self.size = int(self.model.config.vision_config.backbone_config.image_size)
        self.vocabulary, self.threshold, self.device = vocabulary, threshold, device
        self.model_id = f"sam3:{path.name}"

    def prompts(self, task: str, channels: int) -> list[str | None]:
        if task not in self.vocabulary:
            raise DataError(f"task {task!r} is not in the SAM 3 vocabulary; add it with its object/target phrases")
        p = list(self.vocabulary[task]) + [None] * channels
        return p[:channels]

    @torch.no_grad()
    def __call__(self, frames: np.ndarray, task: str, channels: int, map_hw, batch: int = 8):
        """uint8 (T, H, W, 3) -> masks uint8 (T, C, Hm, Wm), valid bool (T, C)."""
        t_len = frames.shape[0]
        masks = torch.zeros(t_len, channels, *map_hw, dtype=torch.uint8)
        valid = torch.zeros(t_len, channels, dtype=torch.bool)
        x = torch.as_tensor(frames).permute(0, 3, 1, 2).float() / 255.0
        x = F.interpolate(x, size=(self.size, self.size), mode="bilinear", antialias=True, align_corners=False)
        x = (x - self.mean) / self.std
        for c, phrase in enumerate(self.prompts(task, channels)):
            if not phrase:
                continue
            tok = self.tokenizer([phrase], padding="max_length", truncation=True,
                                 max_length=self.model.config.text_config.max_position_embeddings, return_tensors="pt")
            for s in range(0, t_len, batch):
                xb = x[s : s + batch].to(self.device)
                n = xb.shape[0]
                out = self.model(pixel_values=xb, input_ids=tok["input_ids"].expand(n, -1).to(self.device),
                                 attention_mask=tok["attention_mask"].expand(n, -1).to(self.device))
                score = out.pred_logits.sigmoid()
                if out.presence_logits is not None:
                    score = score * out.presence_logits.sigmoid()
                keep = score > self.threshold  # (n, Q)
                m = F.interpolate(out.pred_masks.float(), size=tuple(map_hw), mode="bilinear", align_corners=False).sigmoid() > 0.5
                union = (m & keep[:, :, None, None]).any(1)
                masks[s : s + n, c] = union.to(torch.uint8).cpu()
                valid[s : s + n, c] = keep.any(1).cpu()
        return masks, valid
