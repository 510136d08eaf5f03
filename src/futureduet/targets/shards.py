"""Cache shards: safetensors files of K episodes' targets, each with a JSON manifest.

Layout of a cache directory:

    CACHE/cache.json                  what was asked for: config fingerprint, dataset, shard plan
    CACHE/text.safetensors (+.json)   one embedding per task string
    CACHE/shards/shard-00012.safetensors
    CACHE/shards/shard-00012.json     manifest: episodes, source + config fingerprints, producers,
                                      tensor shapes, sha256 and size of the .safetensors file

Atomicity: the tensor file is written to a temp name and `os.replace`d, then the manifest the same
way; a shard counts as finished only when its manifest exists and matches its file. A kill at any
point leaves either a finished shard or one that a rerun rebuilds. Nothing time- or host-dependent
is written into a shard, so a resumed build is byte-identical to an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from futureduet.data.errors import DataError, StaleCacheError
from futureduet.json_files import is_json_int, read_json_object, write_json_atomic

FORMAT = "futureduet-cache"
VERSION = 1


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write_json(path: Path, obj: dict) -> None:
    write_json_atomic(path, obj, indent=1, sort_keys=True)  # sorted: manifests diff cleanly


def atomic_save_tensors(path: Path, tensors: dict[str, torch.Tensor]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    save_file({k: v.contiguous() for k, v in sorted(tensors.items())}, str(tmp), metadata={"format": FORMAT})
    os.replace(tmp, path)


@dataclass(frozen=True)
class ShardPlan:
    index: int
    episodes: tuple[int, ...]

    @property
    def name(self) -> str:
        return f"shard-{self.index:05d}"


def plan_shards(episodes: list[int], episodes_per_shard: int) -> list[ShardPlan]:
    if episodes_per_shard < 1:
        raise ValueError("episodes_per_shard must be >= 1")
    eps = sorted(episodes)
    return [ShardPlan(i, tuple(eps[s : s + episodes_per_shard])) for i, s in enumerate(range(0, len(eps), episodes_per_shard))]


def shard_paths(cache: Path, plan: ShardPlan) -> tuple[Path, Path]:
    d = Path(cache) / "shards"
    return d / f"{plan.name}.safetensors", d / f"{plan.name}.json"


def write_shard(cache: Path, plan: ShardPlan, tensors: dict[str, torch.Tensor], manifest: dict) -> dict:
    """Write tensors then manifest (with checksum and tensor specs) atomically; returns the manifest."""
    tpath, mpath = shard_paths(cache, plan)
    atomic_save_tensors(tpath, tensors)
    full = dict(manifest)
    full.update(
        format=FORMAT,
        version=VERSION,
        shard=plan.index,
        episodes=list(plan.episodes),
        file=tpath.name,
        bytes=tpath.stat().st_size,
        sha256=sha256_file(tpath),
        tensors={k: {"dtype": str(v.dtype).removeprefix("torch."), "shape": list(v.shape)} for k, v in sorted(tensors.items())},
    )
    atomic_write_json(mpath, full)
    return full


def read_json(path: Path, what: str) -> dict:
    """The JSON object in `path`; `DataError` naming the file (one line, no traceback for the CLI)
    when it is missing, unreadable, not JSON or not an object: a hand-edited or half-copied cache."""
    return read_json_object(path, lambda m: DataError(m, file=path), what=what)


def read_cache_meta(cache: Path) -> dict:
    """CACHE/cache.json with the fields every reader relies on checked, so a damaged file is one
    `DataError` naming it rather than a KeyError or TypeError deep inside verify or training."""
    top = Path(cache) / "cache.json"
    meta = read_json(top, "cache.json")
    shards = meta.get("shards")
    ok = isinstance(meta.get("config_fingerprint"), str) and isinstance(shards, list) and all(
        isinstance(s, dict) and is_json_int(s.get("index")) and isinstance(s.get("episodes"), list)
        and all(is_json_int(e) for e in s["episodes"]) for s in shards)
    if not ok:
        raise DataError("cache.json lacks a config_fingerprint or a valid shard plan (damaged or not "
                        "written by `futureduet cache`): rebuild the cache", file=top)
    return meta


def read_manifest(path: Path) -> dict:
    m = read_json(path, "shard manifest")
    if m.get("format") != FORMAT or m.get("version") != VERSION:
        raise DataError(f"not a {FORMAT} v{VERSION} manifest (format={m.get('format')}, version={m.get('version')})", file=path)
    return m


def check_shard(
    cache: Path,
    plan: ShardPlan,
    *,
    config_fingerprint: str | None = None,
    source_fingerprint: str | None = None,
    checksum: bool = True,
) -> str | None:
    """None if the shard is finished and current, else the reason (naming the file)."""
    tpath, mpath = shard_paths(cache, plan)
    if not mpath.is_file():
        return f"{mpath.name}: missing (shard not built)"
    try:
        m = read_manifest(mpath)
    except DataError as e:
        return str(e)
    if not tpath.is_file():
        return f"{tpath.name}: tensor file missing"
    if list(m.get("episodes", [])) != list(plan.episodes):
        return f"{mpath.name}: holds episodes {m.get('episodes')}, the plan wants {list(plan.episodes)}"
    size = tpath.stat().st_size
    if size != m.get("bytes"):
        return f"{tpath.name}: truncated or replaced ({size} bytes, manifest says {m.get('bytes')})"
    if config_fingerprint is not None and m.get("config_fingerprint") != config_fingerprint:
        return (
            f"{mpath.name}: stale: built with config fingerprint {str(m.get('config_fingerprint'))[:12]}, the current "
            f"config has {config_fingerprint[:12]} (fields: {sorted(m.get('config_fields', {}))})"
        )
    if source_fingerprint is not None and m.get("source_fingerprint") != source_fingerprint:
        return f"{mpath.name}: stale: episodes {list(plan.episodes)} changed in the dataset since the cache was built"
    if checksum and sha256_file(tpath) != m.get("sha256"):
        return f"{tpath.name}: checksum mismatch (file corrupted after it was written)"
    return None


def load_shard(cache: Path, plan: ShardPlan) -> dict[str, torch.Tensor]:
    tpath, _ = shard_paths(cache, plan)
    try:
        return load_file(str(tpath))
    except Exception as e:  # noqa: BLE001 - any reader failure becomes a DataError naming the file
        raise DataError(f"cannot read shard ({e})", file=tpath) from None


def require_current(reasons: list[str], cache: Path) -> None:
    """Training refuses a stale or broken cache before the first step, naming every bad shard."""
    if reasons:
        head = "\n  - ".join(reasons[:20])
        more = f"\n  ... and {len(reasons) - 20} more" if len(reasons) > 20 else ""
        raise StaleCacheError(
            f"the target cache cannot be used:\n  - {head}{more}\nRebuild it with "
            f"`futureduet cache --config ... --data ... --out {cache}` (finished shards are kept)",
            file=cache,
        )
