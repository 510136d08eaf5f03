"""Reading a built target cache: `open_cache(cache, cfg, data)` -> `CacheReader`.

The cache format (shards.py) is written by build.py, verified by `build.verify_cache` and read
here, so one package owns it. `CacheReader.rows(name, episode, frames)` reads rows from
memory-mapped safetensors; episodes a `--skip-bad-episodes` build skipped are left out of
`where` and listed in `skipped`.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch

from futureduet.data.errors import DataError
from futureduet.targets.build import verify_cache
from futureduet.targets.shards import read_cache_meta, read_json, read_manifest, require_current


class CacheReader:
    """Row access to a built cache: `rows(name, episode, frames)` -> tensor (len(frames), ...)."""

    def __init__(self, cache: str | Path):
        self.root = Path(cache)
        top = self.root / "cache.json"
        if not top.is_file():
            raise DataError("not a target cache (cache.json missing); build it with `futureduet cache`", file=top)
        self.meta = read_cache_meta(self.root)
        self.where: dict[int, tuple[str, int]] = {}  # episode -> (shard file, first row)
        self.skipped: list[dict] = []
        for s in self.meta["shards"]:
            mpath = self.root / "shards" / f"shard-{int(s['index']):05d}.json"
            if not mpath.is_file():
                raise DataError("shard manifest missing: the cache is incomplete, rerun `futureduet cache`", file=mpath)
            m = read_manifest(mpath)
            bad = {int(b["episode"]) for b in m.get("skipped", [])}
            self.skipped += m.get("skipped", [])
            for e in m["episodes"]:
                if int(e) not in bad:  # row offsets need the lengths: set by fix_offsets
                    self.where[int(e)] = (str(self.root / "shards" / m["file"]), -1)
        self._files: OrderedDict[str, object] = OrderedDict()
        text = read_json(self.root / "text.json", "text.json")
        from safetensors.torch import load_file

        t = load_file(str(self.root / "text.safetensors"))
        self.text = {task: (t["embeds"][i].float(), t["mask"][i]) for i, task in enumerate(text["tasks"])}

    def fix_offsets(self, lengths: dict[int, int]) -> None:
        """Row offsets from episode lengths (episodes are stored back to back in plan order)."""
        by_file: dict[str, list[int]] = {}
        for e, (f, _) in sorted(self.where.items()):
            by_file.setdefault(f, []).append(e)
        for f, eps in by_file.items():
            row = 0
            for e in eps:
                self.where[e] = (f, row)
                row += lengths[e]

    def _open(self, path: str):
        from safetensors import safe_open

        if path not in self._files:
            self._files[path] = safe_open(path, framework="pt")
            while len(self._files) > 8:
                self._files.popitem(last=False)
        return self._files[path]

    def rows(self, name: str, episode: int, frames) -> torch.Tensor:
        f, first = self.where[episode]
        sl = self._open(f).get_slice(name)
        idx = np.asarray(frames, dtype=np.int64) + first
        lo, hi = int(idx.min()), int(idx.max()) + 1
        block = sl[lo:hi]
        return block[torch.as_tensor(idx - lo)]

    def __getstate__(self):  # safetensors handles do not pickle: reopen lazily in each worker
        d = dict(self.__dict__)
        d["_files"] = OrderedDict()
        return d


def open_cache(cache: str | Path, cfg=None, data=None, *, lengths: dict[int, int] | None = None,
               check: bool = True) -> CacheReader:
    """A reader of `cache`, refused (StaleCacheError naming every bad shard) unless it is complete and
    current for (cfg, data) when `check`; `lengths` (episode -> frames) sets the row offsets."""
    if check:
        require_current(verify_cache(cache, cfg, data, checksum=False), Path(cache))
    reader = CacheReader(cache)
    if lengths is not None:
        reader.fix_offsets({e: n for e, n in lengths.items() if e in reader.where})
    return reader
