"""`futureduet bench data --out FILE.json`: cache build frames/s and dataloader samples/s.

    futureduet bench data --out bench_data.json [--data DATASET] [--config tiny] [--teacher DIR]
                          [--workers 0 2] [--batch-size 8] [--batches 30]

With `--data` it measures a real dataset (e.g. `futureduet sim demos` output); without, it writes a
small synthetic LeRobot v3.0 dataset with oracle targets under a temporary directory first. The
cache is built into a fresh temporary directory (so the number is a cold build), text-encoder
loading is timed separately from the per-frame work, and the dataloader is timed after one warm-up
batch per worker count. Numbers depend on the machine's load: the JSON records cpu count and load.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path


def _synthetic(root: Path, episodes: int, length: int) -> Path:
    """A v3.0 dataset written with the project's own LeRobot writer, plus oracle files."""
    import numpy as np

    from futureduet.data.lerobot_writer import LeRobotV3Writer

    rng = np.random.default_rng(0)
    feats = {k: {"dtype": "video", "shape": [64, 64, 3], "names": ["height", "width", "channels"]}
             for k in ("observation.images.main", "observation.images.wrist")}
    feats["observation.state"] = {"dtype": "float32", "shape": [4], "names": None}
    feats["action"] = {"dtype": "float32", "shape": [4], "names": None}
    w = LeRobotV3Writer(root, fps=20, features=feats)
    _yy, xx = np.mgrid[0:64, 0:64]
    (root / "oracle").mkdir(parents=True, exist_ok=True)
    for e in range(episodes):
        t = np.arange(length)
        img = ((xx[None] + 2 * t[:, None, None] + 7 * e) % 255).astype(np.uint8)[..., None].repeat(3, -1)
        w.add_episode({"observation.images.main": img, "observation.images.wrist": img[:, ::-1].copy(),
                       "observation.state": rng.normal(size=(length, 4)).astype(np.float32),
                       "action": rng.normal(size=(length, 4)).astype(np.float32)}, task=f"task {e % 3}")
        masks = np.zeros((length, 2, 64, 64), np.uint8)
        masks[:, 0, 20:40, 20:40] = 1
        links = np.tile(np.array([[0.0, 0, 1], [0.2, 0.1, 1], [0.3, 0.3, 1.2]], np.float32), (length, 1, 1))
        np.savez_compressed(root / "oracle" / f"episode_{e:06d}.npz", masks=masks, mask_valid=np.array([True, False]),
                            link_positions=links, skeleton_edges=np.array([[0, 1], [1, 2]]),
                            intrinsics=np.array([[50.0, 0, 32], [0, 50, 32], [0, 0, 1]]), extrinsics=np.eye(4),
                            image_size=np.array([64, 64]))
    w.finalize()
    return root


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="futureduet bench data")
    p.add_argument("--out", required=True)
    p.add_argument("--data", default=None)
    p.add_argument("--config", default="tiny")
    p.add_argument("--teacher", default=None)
    p.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--batches", type=int, default=30)
    p.add_argument("--episodes", type=int, default=6, help="synthetic dataset only")
    p.add_argument("--length", type=int, default=60, help="synthetic dataset only")
    p.add_argument("--threads", type=int, default=None, help="torch intra-op threads of this process")
    a = p.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    if a.threads:
        torch.set_num_threads(a.threads)
    from futureduet.configs.overrides import load_config, with_teacher
    from futureduet.data.lerobot_dataset import LeRobotDataset
    from futureduet.data.stats import dataset_stats
    from futureduet.samples import build_dataloader
    from futureduet.targets.build import build_cache
    from futureduet.targets.text import TextEncoder

    cfg = with_teacher(load_config(a.config), a.teacher)
    tmp = Path(tempfile.mkdtemp(prefix="fd_bench_data_"))
    data = Path(a.data) if a.data else _synthetic(tmp / "ds", a.episodes, a.length)
    stats_file = tmp / "norm_stats.json"
    dataset_stats(data, action_key=cfg.action_key, state_key=cfg.state_key)[0].save(stats_file)
    ds = LeRobotDataset(data)
    t0 = time.perf_counter()
    TextEncoder.from_config(cfg)
    text_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    build_cache(cfg, data, tmp / "cache", episodes_per_shard=4, rank=0, world=1)
    build_s = time.perf_counter() - t0
    loaders = {}
    for nw in a.workers:
        dl = build_dataloader(cfg, data, tmp / "cache", batch_size=a.batch_size, num_workers=nw, norm_stats=stats_file)
        it = iter(dl)
        next(it)  # warm-up: worker start, file opening, first episode decodes
        t0, n = time.perf_counter(), 0
        for _ in range(a.batches):
            try:
                b = next(it)
            except StopIteration:
                dl.sampler.set_epoch(dl.sampler.epoch + 1)
                it = iter(dl)
                b = next(it)
            n += b["actions"].shape[0]
        dt = time.perf_counter() - t0
        loaders[str(nw)] = {"samples_per_s": round(n / dt, 1), "samples": n, "seconds": round(dt, 2)}
        del it, dl
    result = {
        "config": cfg.name,
        "dataset": str(data),
        "episodes": len(ds),
        "frames": ds.num_frames,
        "cache_build": {"seconds": round(build_s, 2), "frames_per_s": round(ds.num_frames / build_s, 1),
                        "text_encoder_load_s_excluded": round(text_load, 2),
                        "teacher": cfg.wrist.teacher.pretrained_path or "random-init"},
        "dataloader": {"batch_size": a.batch_size, "by_num_workers": loaders},
        "machine": {"cpus": os.cpu_count(), "load_avg_1m": round(os.getloadavg()[0], 2),
                    "torch_threads": torch.get_num_threads(), "python": platform.python_version()},
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=1))
    print(json.dumps(result), file=sys.stdout)
    return 0
