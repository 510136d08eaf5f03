"""Reader for LeRobot datasets on local disk, layouts v2.1 and v3.0 (no `lerobot` import: it cannot
share a venv with our torch build, see docs/data.md).

Layouts (from huggingface/lerobot `datasets/utils.py`, `lerobot_dataset.py`):
- v2.1: `meta/info.json`, `meta/episodes.jsonl` ({episode_index, tasks, length}), `meta/tasks.jsonl`
  ({task_index, task}); one parquet per episode at `info["data_path"]` formatted with
  `episode_chunk = episode_index // chunks_size`, one mp4 per episode and camera at
  `info["video_path"]` (`video_key`, `episode_chunk`, `episode_index`).
- v3.0: `meta/info.json`, `meta/tasks.parquet` (task strings + task_index),
  `meta/episodes/chunk-XXX/file-XXX.parquet` with per-episode rows (`episode_index`, `tasks`,
  `length`, `data/chunk_index`, `data/file_index`, `videos/<key>/chunk_index|file_index|
  from_timestamp|to_timestamp`); data and videos are concatenated across episodes in
  `data/chunk-XXX/file-XXX.parquet` and `videos/<key>/chunk-XXX/file-XXX.mp4`.
Both: feature dtypes `video` (mp4), `image` (encoded bytes inside the parquet) or numeric.
"""

from __future__ import annotations

import hashlib
import io
import json
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from futureduet.data.errors import DataError
from futureduet.data.video import FrameCache, decode_frames
from futureduet.json_files import read_json_object

SUPPORTED_VERSIONS = ("v2.1", "v3.0")


@dataclass(frozen=True)
class VideoSpan:
    path: Path
    from_s: float
    to_s: float | None


@dataclass(frozen=True)
class EpisodeInfo:
    index: int
    length: int
    tasks: tuple[str, ...]
    data_file: Path
    videos: dict[str, VideoSpan] = field(default_factory=dict)

    @property
    def task(self) -> str:
        return self.tasks[0] if self.tasks else ""


def _read_jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        raise DataError("missing metadata file", file=path)
    rows = []
    for n, line in enumerate(path.read_text().splitlines()):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise DataError(f"line {n + 1} is not JSON ({e})", file=path) from None
    return rows


def column_to_numpy(col) -> np.ndarray:
    """A pyarrow column (scalars, list or fixed-size-list of numbers) -> numpy (N,) or (N, D)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    if pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type) or pa.types.is_large_list(col.type):
        n = len(col)
        flat = pc.list_flatten(col).to_numpy(zero_copy_only=False)
        return flat.reshape(n, -1) if n else flat.reshape(0, 0)
    return col.to_numpy(zero_copy_only=False)


class LeRobotDataset:
    """Episodes, tables, tasks and frames of a local LeRobot dataset (read-only)."""

    def __init__(self, root: str | Path, *, frame_cache: int = 4):
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not info_path.is_file():
            raise DataError("not a LeRobot dataset: meta/info.json is missing", file=info_path)
        self.info = read_json_object(info_path, lambda m: DataError(m, file=info_path), what="meta/info.json")
        self.version = str(self.info.get("codebase_version", ""))
        if self.version not in SUPPORTED_VERSIONS:
            raise DataError(
                f"codebase_version {self.version!r} is not supported; supported: {list(SUPPORTED_VERSIONS)} "
                "(convert older datasets with LeRobot's convert_dataset_v*_to_v* scripts)",
                file=info_path,
            )
        self.fps = float(self.info["fps"])
        self.features: dict = self.info["features"]
        self.video_keys = [k for k, v in self.features.items() if v.get("dtype") == "video"]
        self.image_keys = [k for k, v in self.features.items() if v.get("dtype") == "image"]
        if self.version == "v2.1":
            self.tasks, self.episodes = self._load_v21()
        else:
            self.tasks, self.episodes = self._load_v30()
        self._by_index = {e.index: e for e in self.episodes}
        self._tables: OrderedDict[Path, object] = OrderedDict()
        self._frames = FrameCache(frame_cache)
        self._fingerprint: str | None = None
        self._ids: dict[Path, str] = {}

    # ------------------------------------------------------------------ metadata
    def _load_v21(self):
        tasks = {int(r["task_index"]): str(r["task"]) for r in _read_jsonl(self.root / "meta" / "tasks.jsonl")}
        chunks = int(self.info.get("chunks_size", 1000))
        eps = []
        for r in _read_jsonl(self.root / "meta" / "episodes.jsonl"):
            i = int(r["episode_index"])
            fmt = {"episode_chunk": i // chunks, "episode_index": i}
            data = self.root / self.info["data_path"].format(**fmt)
            vids = {
                k: VideoSpan(self.root / self.info["video_path"].format(video_key=k, **fmt), 0.0, None)
                for k in self.video_keys
            }
            eps.append(EpisodeInfo(i, int(r["length"]), tuple(r.get("tasks", ())), data, vids))
        return tasks, sorted(eps, key=lambda e: e.index)

    def _load_v30(self):
        import pyarrow.parquet as pq

        tpath = self.root / "meta" / "tasks.parquet"
        if not tpath.is_file():
            raise DataError("missing metadata file", file=tpath)
        t = pq.read_table(tpath)
        names = [c for c in t.column_names if c != "task_index"]
        text_col = "task" if "task" in names else (names[0] if names else None)
        if text_col is None:
            raise DataError("tasks table has no task-string column", file=tpath)
        tasks = dict(zip(t.column("task_index").to_pylist(), t.column(text_col).to_pylist()))
        ep_files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not ep_files:
            raise DataError("no episode metadata (meta/episodes/chunk-*/file-*.parquet)", file=self.root / "meta")
        eps = []
        for f in ep_files:
            for r in pq.read_table(f).to_pylist():
                i = int(r["episode_index"])
                data = self.root / self.info["data_path"].format(
                    chunk_index=int(r["data/chunk_index"]), file_index=int(r["data/file_index"])
                )
                vids = {}
                for k in self.video_keys:
                    if f"videos/{k}/chunk_index" not in r:
                        raise DataError(f"episode metadata has no video entry for camera {k!r}", episode=i, file=f)
                    vpath = self.root / self.info["video_path"].format(
                        video_key=k, chunk_index=int(r[f"videos/{k}/chunk_index"]), file_index=int(r[f"videos/{k}/file_index"])
                    )
                    vids[k] = VideoSpan(vpath, float(r[f"videos/{k}/from_timestamp"]), float(r[f"videos/{k}/to_timestamp"]))
                eps.append(EpisodeInfo(i, int(r["length"]), tuple(r.get("tasks") or ()), data, vids))
        return tasks, sorted(eps, key=lambda e: e.index)

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self.episodes)

    @property
    def num_frames(self) -> int:
        return sum(e.length for e in self.episodes)

    def episode(self, index: int) -> EpisodeInfo:
        if index not in self._by_index:
            raise DataError(f"no episode {index}; the dataset has {len(self.episodes)} episodes", file=self.root)
        return self._by_index[index]

    def feature_dim(self, key: str) -> int:
        if key not in self.features:
            raise DataError(f"feature {key!r} is not in the dataset; features: {sorted(self.features)}", file=self.root)
        return int(np.prod(self.features[key]["shape"]))

    def require(self, keys: Sequence[str]) -> None:
        """Raise one error naming every missing feature (e.g. a camera the config maps)."""
        missing = [k for k in keys if k not in self.features]
        if missing:
            cams = self.video_keys + self.image_keys
            raise DataError(
                f"dataset lacks feature(s) {missing} that the config maps; it has cameras {cams} and "
                f"features {sorted(k for k in self.features if k not in cams)}. Set main_camera_key / "
                "wrist_camera_keys / state_key / action_key to this dataset's names",
                file=self.root / "meta" / "info.json",
            )

    def _file_table(self, path: Path):
        import pyarrow.parquet as pq

        if path in self._tables:
            self._tables.move_to_end(path)
            return self._tables[path]
        if not path.is_file():
            raise DataError("data file is missing", file=path)
        try:
            t = pq.read_table(path)
        except Exception as e:  # noqa: BLE001 - any reader failure becomes a DataError naming the file
            raise DataError(f"cannot read parquet ({e})", file=path) from None
        self._tables[path] = t
        while len(self._tables) > 4:
            self._tables.popitem(last=False)
        return t

    def table(self, index: int, columns: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Numeric columns of one episode, rows in frame order; checked for length and NaN."""
        import pyarrow.compute as pc

        ep = self.episode(index)
        t = self._file_table(ep.data_file)
        if self.version == "v3.0" or "episode_index" in t.column_names:
            t = t.filter(pc.equal(t.column("episode_index"), index))
        if t.num_rows != ep.length:
            raise DataError(
                f"table has {t.num_rows} rows but the episode metadata says length {ep.length}",
                episode=index,
                file=ep.data_file,
            )
        want = columns or [c for c in t.column_names if self.features.get(c, {}).get("dtype") not in ("video", "image")]
        out = {}
        for c in want:
            if c not in t.column_names:
                raise DataError(f"column {c!r} is missing; columns: {t.column_names}", episode=index, file=ep.data_file)
            arr = column_to_numpy(t.column(c))
            if arr.dtype.kind == "f":
                bad = ~np.isfinite(arr)
                if bad.any():
                    row = int(np.nonzero(bad.reshape(len(arr), -1).any(1))[0][0])
                    raise DataError(f"non-finite value in {c!r} at frame {row}", episode=index, file=ep.data_file)
            out[c] = arr
        if "frame_index" in t.column_names:
            fi = column_to_numpy(t.column("frame_index"))
            if len(fi) and not np.array_equal(np.sort(fi), np.arange(len(fi))):
                raise DataError("frame_index is not 0..length-1", episode=index, file=ep.data_file)
            if len(fi) and not np.array_equal(fi, np.arange(len(fi))):
                order = np.argsort(fi, kind="stable")
                out = {k: v[order] for k, v in out.items()}
        return out

    def vector(self, index: int, key: str) -> np.ndarray:
        """A numeric feature as float32 (T, D)."""
        a = self.table(index, [key])[key]
        return np.asarray(a, dtype=np.float32).reshape(len(a), -1)

    def task(self, index: int) -> str:
        ep = self.episode(index)
        if ep.tasks:
            return ep.tasks[0]
        ti = self.table(index, ["task_index"])["task_index"]
        return self.tasks[int(ti[0])]

    def frames(self, index: int, key: str, indices: Sequence[int] | None = None) -> np.ndarray:
        """uint8 (N, H, W, 3) frames of camera `key`; `indices` default to the whole episode."""
        ep = self.episode(index)
        idx = list(range(ep.length)) if indices is None else [int(i) for i in indices]
        bad = [i for i in idx if not 0 <= i < ep.length]
        if bad:
            raise DataError(f"frame {bad[0]} outside 0..{ep.length - 1}", episode=index)
        if key in self.image_keys:
            return self._image_frames(ep, key, idx)
        if key not in ep.videos:
            self.require([key])
        span = ep.videos[key]
        if span.to_s is not None and (span.to_s - span.from_s) * self.fps + 0.5 < ep.length:
            raise DataError(
                f"camera {key!r} spans {(span.to_s - span.from_s) * self.fps:.1f} frames but the episode has "
                f"{ep.length}",
                episode=index,
                file=span.path,
            )
        whole = self._frames.get(
            (span.path, span.from_s, key, index),
            lambda: decode_frames(span.path, range(ep.length), fps=self.fps, start_s=span.from_s, episode=index),
        )
        return whole[idx]

    def _image_frames(self, ep: EpisodeInfo, key: str, idx: list[int]) -> np.ndarray:
        import pyarrow.compute as pc
        from PIL import Image

        tab = self._file_table(ep.data_file)
        if "episode_index" in tab.column_names:
            tab = tab.filter(pc.equal(tab.column("episode_index"), ep.index))
        cells = tab.column(key).to_pylist()
        out = []
        for i in idx:
            cell = cells[i]
            raw = cell.get("bytes") if isinstance(cell, dict) else cell
            if raw is None and isinstance(cell, dict) and cell.get("path"):
                raw = (self.root / cell["path"]).read_bytes()
            try:
                out.append(np.asarray(Image.open(io.BytesIO(raw)).convert("RGB")))
            except Exception as e:  # noqa: BLE001 - any reader failure becomes a DataError naming the file
                raise DataError(f"cannot decode image {key!r} at frame {i} ({e})", episode=ep.index, file=ep.data_file) from None
        return np.stack(out)

    # ------------------------------------------------------------------ fingerprints
    def episode_fingerprint(self, index: int) -> str:
        """Content hash of one episode: its table rows, task, and the identity of its video spans
        (file size + hash of the file's first and last MiB + span): cheap, and any re-encode,
        truncation or edit of the episode changes it."""
        h = hashlib.sha256()
        ep = self.episode(index)
        tab = self.table(index)
        for k in sorted(tab):
            h.update(k.encode())
            h.update(np.ascontiguousarray(tab[k]).tobytes())
        h.update(self.task(index).encode())
        for k in sorted(ep.videos):
            s = ep.videos[k]
            if s.path not in self._ids:  # v3.0: one file per camera for many episodes, hash it once
                self._ids[s.path] = _file_identity(s.path)
            h.update(f"{k}|{s.from_s:.6f}|{s.to_s}|{self._ids[s.path]}".encode())
        return h.hexdigest()

    def fingerprint(self) -> str:
        """Hash of the metadata files and every episode's fingerprint."""
        if self._fingerprint is None:
            h = hashlib.sha256()
            for p in sorted((self.root / "meta").rglob("*")):
                if p.is_file() and p.suffix in (".json", ".jsonl", ".parquet") and "stats" not in p.name:
                    h.update(p.relative_to(self.root).as_posix().encode())
                    h.update(p.read_bytes())
            for e in self.episodes:
                h.update(self.episode_fingerprint(e.index).encode())
            self._fingerprint = h.hexdigest()
        return self._fingerprint


def _file_identity(path: Path, chunk: int = 1 << 20) -> str:
    if not path.is_file():
        return "missing"
    size = path.stat().st_size
    h = hashlib.sha256()
    with open(path, "rb") as f:
        h.update(f.read(chunk))
        if size > chunk:
            f.seek(max(size - chunk, chunk))
            h.update(f.read(chunk))
    return f"{size}:{h.hexdigest()[:16]}"
