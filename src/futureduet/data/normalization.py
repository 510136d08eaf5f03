"""Per-dimension normalisation of actions and state, read from / written to `norm_stats.json`.

File format (docs/interfaces.md; travels with every checkpoint):

    {"action": {"mode": ["zscore", ..., "minmax"], "mean": [...], "std": [...], "min": [...], "max": [...]},
     "state":  {"mode": [...], "mean": [...], "std": [...], "min": [...], "max": [...]}}

Modes, per dimension:
- `zscore`:   y = (x - mean) / std
- `minmax`:   y = 2 (x - min) / (max - min) - 1, i.e. [min, max] -> [-1, 1]
- `identity`: y = x (e.g. an absolute gripper command that is already in [-1, 1])

Degenerate dimensions (a constant joint, a gripper that never moved in the data): std or the
range below `EPS` would blow up noise at training time and at deployment, so they use a scale of 1
instead (zscore: y = x - mean; minmax: y = x - (min + max) / 2). The inverse uses the same rule, so
`unnormalize(normalize(x)) == x` always holds.

Works on numpy arrays and torch tensors of shape (..., dim); torch is not imported here, so the
inference client and the data side can use this without pulling the model stack.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from futureduet.json_files import read_json_object, write_json_atomic

MODES = ("zscore", "minmax", "identity")
EPS = 1e-6
FIELDS = ("mode", "mean", "std", "min", "max")
FILE_NAME = "norm_stats.json"
_F32_MAX = float(np.finfo(np.float32).max)


class NormStatsError(ValueError):
    """norm_stats.json is missing a key, has inconsistent lengths, a bad mode or non-finite numbers."""


@dataclass(frozen=True)
class FeatureStats:
    """Statistics of one feature (`action` or `state`), one entry per dimension."""

    mode: tuple[str, ...]
    mean: tuple[float, ...]
    std: tuple[float, ...]
    min: tuple[float, ...]
    max: tuple[float, ...]

    def __post_init__(self):
        n = len(self.mode)
        for name in FIELDS[1:]:
            if len(getattr(self, name)) != n:
                raise NormStatsError(f"'{name}' has {len(getattr(self, name))} entries but 'mode' has {n}")
        bad = sorted({m for m in self.mode if m not in MODES})
        if bad:
            raise NormStatsError(f"unknown normalisation mode(s) {bad}; valid: {list(MODES)}")
        for name in FIELDS[1:]:
            vals = getattr(self, name)
            if not all(math.isfinite(v) for v in vals):
                raise NormStatsError(f"'{name}' has non-finite values: {list(vals)}")
            # Deployment normalises in float32: a larger magnitude (a std of 1e308) turns every
            # un-normalised action into inf.
            if any(abs(v) > _F32_MAX for v in vals):
                raise NormStatsError(f"'{name}' has values beyond float32 range (|v| > {_F32_MAX:.3g}): {list(vals)}")
        if any(v < 0 for v in self.std):
            raise NormStatsError(f"'std' must be >= 0, got {list(self.std)}")

    @property
    def dim(self) -> int:
        return len(self.mode)

    # -------------------------------------------------------------- affine form y = (x - shift) / scale
    def affine(self) -> tuple[np.ndarray, np.ndarray]:
        """(shift, scale) float64 arrays so that normalise is (x - shift) / scale for every mode."""
        mean, std = np.asarray(self.mean), np.asarray(self.std)
        lo, hi = np.asarray(self.min), np.asarray(self.max)
        mode = np.asarray(self.mode)
        shift = np.zeros(self.dim)
        scale = np.ones(self.dim)
        z = mode == "zscore"
        shift[z] = mean[z]
        scale[z] = np.where(std[z] < EPS, 1.0, std[z])
        m = mode == "minmax"
        shift[m] = (lo[m] + hi[m]) / 2
        half = (hi[m] - lo[m]) / 2
        scale[m] = np.where(half < EPS / 2, 1.0, half)
        return shift, scale

    def to_dict(self) -> dict:
        return {k: list(getattr(self, k)) for k in FIELDS}

    @classmethod
    def from_dict(cls, data: dict, where: str = "stats") -> FeatureStats:
        if not isinstance(data, dict):
            raise NormStatsError(f"{where}: expected an object, got {type(data).__name__}")
        missing = [k for k in FIELDS if k not in data]
        if missing:
            raise NormStatsError(f"{where}: missing key(s) {missing}; a feature needs {list(FIELDS)}")
        try:
            return cls(
                mode=tuple(str(m) for m in data["mode"]),
                **{k: tuple(float(v) for v in data[k]) for k in FIELDS[1:]},
            )
        except NormStatsError as e:
            raise NormStatsError(f"{where}: {e}") from None
        except (TypeError, ValueError) as e:
            raise NormStatsError(f"{where}: {e}") from None

    @classmethod
    def from_array(cls, x: np.ndarray, mode: str | Sequence[str] = "zscore") -> FeatureStats:
        """Statistics of a (N, dim) array; `mode` is one mode for all dims or one per dim."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] == 0:
            raise NormStatsError(f"need a non-empty (N, dim) array, got shape {x.shape}")
        if not np.isfinite(x).all():
            rows = np.unique(np.nonzero(~np.isfinite(x))[0])[:5].tolist()
            raise NormStatsError(f"non-finite values in rows {rows} (first 5)")
        acc = StatsAccumulator(x.shape[1])
        acc.update(x)
        return acc.finish(mode)


def expand_modes(mode: str | Sequence[str], dim: int) -> tuple[str, ...]:
    """'zscore' -> dim copies; 'zscore,zscore,minmax' or a list -> checked per-dimension modes."""
    if isinstance(mode, str):
        mode = [m.strip() for m in mode.split(",")] if "," in mode else [mode] * dim
    mode = tuple(mode)
    if len(mode) != dim:
        raise NormStatsError(f"got {len(mode)} modes {list(mode)} for a {dim}-D feature")
    bad = sorted({m for m in mode if m not in MODES})
    if bad:
        raise NormStatsError(f"unknown normalisation mode(s) {bad}; valid: {list(MODES)}")
    return mode


class StatsAccumulator:
    """Streaming mean/std/min/max in float64 (Chan et al. parallel update), one pass over episodes."""

    def __init__(self, dim: int):
        self.dim = dim
        self.count = 0
        self.mean = np.zeros(dim)
        self.m2 = np.zeros(dim)
        self.min = np.full(dim, np.inf)
        self.max = np.full(dim, -np.inf)

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).reshape(-1, self.dim)
        n = x.shape[0]
        if n == 0:
            return
        mean_b = x.mean(0)
        m2_b = ((x - mean_b) ** 2).sum(0)
        tot = self.count + n
        delta = mean_b - self.mean
        self.mean = self.mean + delta * n / tot
        self.m2 = self.m2 + m2_b + delta**2 * self.count * n / tot
        self.count = tot
        self.min = np.minimum(self.min, x.min(0))
        self.max = np.maximum(self.max, x.max(0))

    def finish(self, mode: str | Sequence[str] = "zscore") -> FeatureStats:
        if self.count == 0:
            raise NormStatsError("no samples were accumulated")
        std = np.sqrt(self.m2 / self.count)
        return FeatureStats(
            mode=expand_modes(mode, self.dim),
            mean=tuple(self.mean.tolist()),
            std=tuple(std.tolist()),
            min=tuple(self.min.tolist()),
            max=tuple(self.max.tolist()),
        )


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


class Normalizer:
    """Normalises / un-normalises named features with the statistics of `norm_stats.json`."""

    def __init__(self, stats: dict[str, FeatureStats]):
        self.stats = dict(stats)
        self._affine = {k: v.affine() for k, v in self.stats.items()}

    # ------------------------------------------------------------------ io
    @classmethod
    def from_dict(cls, data: dict) -> Normalizer:
        if not isinstance(data, dict) or not data:
            raise NormStatsError("norm stats must be a non-empty object of features, e.g. {'action': {...}}")
        return cls({k: FeatureStats.from_dict(v, where=k) for k, v in data.items()})

    def to_dict(self) -> dict:
        return {k: v.to_dict() for k, v in self.stats.items()}

    @classmethod
    def load(cls, path: str | os.PathLike) -> Normalizer:
        """Read a norm_stats.json file, or the one inside a checkpoint / dataset directory."""
        path = Path(path)
        if path.is_dir():
            cands = [path / FILE_NAME, path / "meta" / FILE_NAME]
            path = next((c for c in cands if c.is_file()), cands[0])
        if not path.is_file():
            raise FileNotFoundError(f"no normalisation statistics at {path} (run `futureduet data stats DATASET`)")
        data = read_json_object(path, NormStatsError)
        try:
            return cls.from_dict(data)
        except NormStatsError as e:
            raise NormStatsError(f"{path}: {e}") from None

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically (temp file + rename) so a reader never sees half a file."""
        path = Path(path)
        if path.is_dir():
            path = path / FILE_NAME
        write_json_atomic(path, self.to_dict())
        return path

    # ------------------------------------------------------------------ transforms
    def _params(self, key: str, x: Any):
        if key not in self.stats:
            raise KeyError(f"no normalisation statistics for '{key}'; have {sorted(self.stats)}")
        shift, scale = self._affine[key]
        if x.shape[-1] != len(shift):
            raise NormStatsError(
                f"'{key}' statistics are {len(shift)}-D but the input's last dimension is {x.shape[-1]}"
            )
        if _is_torch(x):
            import torch

            dtype = x.dtype if x.is_floating_point() else torch.float32
            return torch.as_tensor(shift, dtype=dtype, device=x.device), torch.as_tensor(
                scale, dtype=dtype, device=x.device
            )
        dtype = x.dtype if np.issubdtype(np.asarray(x).dtype, np.floating) else np.float32
        return shift.astype(dtype), scale.astype(dtype)

    def normalize(self, key: str, x):
        """Raw units -> model units; x is (..., dim), numpy or torch, dtype kept (ints -> float32)."""
        x = x if _is_torch(x) else np.asarray(x)
        shift, scale = self._params(key, x)
        return (x - shift) / scale

    def unnormalize(self, key: str, y):
        """Model units -> raw units (the exact inverse of `normalize`)."""
        y = y if _is_torch(y) else np.asarray(y)
        shift, scale = self._params(key, y)
        return y * scale + shift

    def dim(self, key: str) -> int:
        return self.stats[key].dim

    def __contains__(self, key: str) -> bool:
        return key in self.stats

    def __repr__(self) -> str:
        feats = ", ".join(f"{k}: {v.dim}-D {sorted(set(v.mode))}" for k, v in self.stats.items())
        return f"Normalizer({feats})"


def compute_stats(
    features: dict[str, Iterable[np.ndarray]], modes: dict[str, str | Sequence[str]] | None = None
) -> Normalizer:
    """Stream chunks (e.g. one (T, dim) array per episode) of each feature into a Normalizer."""
    modes = modes or {}
    out = {}
    for key, chunks in features.items():
        acc = None
        for i, chunk in enumerate(chunks):
            chunk = np.asarray(chunk, dtype=np.float64)
            if chunk.ndim != 2:
                raise NormStatsError(f"'{key}' chunk {i}: expected (T, dim), got shape {chunk.shape}")
            if not np.isfinite(chunk).all():
                rows = np.unique(np.nonzero(~np.isfinite(chunk))[0])[:5].tolist()
                raise NormStatsError(f"'{key}' chunk {i}: non-finite values at rows {rows}")
            acc = acc or StatsAccumulator(chunk.shape[1])
            if chunk.shape[1] != acc.dim:
                raise NormStatsError(f"'{key}' chunk {i} is {chunk.shape[1]}-D, earlier chunks {acc.dim}-D")
            acc.update(chunk)
        if acc is None:
            raise NormStatsError(f"'{key}': no data")
        out[key] = acc.finish(modes.get(key, "zscore"))
    return Normalizer(out)
