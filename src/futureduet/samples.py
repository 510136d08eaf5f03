"""Training samples: dataset windows (data/) joined with cached targets (targets/), in the model's
batch format; the one module that reads both, so data/ never imports targets/.

`WindowDataset[i]` returns one sample of `config.fake_batch` (same keys, shapes without the batch
dimension, dtypes): normalised actions/state, text embeddings, cached video latents, wrist history
images, cached teacher latents or future wrist RGB, and future masks/skeletons, each with its
validity mask (see data/windows.py for which frames and how padding is masked).

Samples are numbered by `windows.sample_index` over the episodes the cache holds (episodes a
`--skip-bad-episodes` build skipped are left out and listed in `skipped`). Cached tensors are read
row by row from memory-mapped safetensors (targets/cache_reader.py); decoded wrist videos are kept
per worker in an LRU cache of whole episodes (all of them when they fit `FRAME_CACHE_BYTES`, else
16). `build_dataloader` wraps it in a DataLoader whose order is a function of (seed, epoch)
(data/loader.py).
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch

from futureduet.data.errors import DataError
from futureduet.data.lerobot_dataset import LeRobotDataset
from futureduet.data.loader import EpochSampler, worker_init
from futureduet.data.normalization import Normalizer
from futureduet.data.transforms import MainViewShift, WristAugment, to_model_images
from futureduet.data.windows import WindowSpec, sample_index
from futureduet.targets.build import needed_targets
from futureduet.targets.cache_reader import open_cache


class WindowDataset(torch.utils.data.Dataset):
    def __init__(self, cfg, data_dir, cache_dir, *, normalizer: Normalizer | str | Path | None = None,
                 augment: bool = False, augment_main: bool = False, seed: int = 0, check_cache: bool = True,
                 frame_cache: int | None = None):
        self.cfg = cfg.validate()
        self.ds = LeRobotDataset(data_dir, frame_cache=16 if frame_cache is None else frame_cache)
        self.ds.require([cfg.state_key, cfg.action_key, cfg.main_camera_key] + self._wrist_keys())
        lengths = {e.index: e.length for e in self.ds.episodes}
        if frame_cache is None:
            self.ds._frames.capacity = _frame_cache_size(self.ds, self._wrist_keys(), lengths)
        self.cache = open_cache(cache_dir, cfg, data_dir, lengths=lengths, check=check_cache)
        self.samples = sample_index({e: n for e, n in lengths.items() if e in self.cache.where})
        self.skipped = self.cache.skipped
        self.targets = needed_targets(cfg)
        self.spec = WindowSpec.from_config(cfg)
        if normalizer is None:
            normalizer = Path(data_dir) / "meta" / "norm_stats.json"
        self.norm = normalizer if isinstance(normalizer, Normalizer) else Normalizer.load(normalizer)
        for key, dim in (("action", cfg.action_dim), ("state", cfg.state_dim)):
            if key not in self.norm or self.norm.dim(key) != dim:
                raise DataError(f"normalisation stats lack a {dim}-D '{key}' entry (have {self.norm!r})")
        self.augment = WristAugment() if augment else None
        self.main_shift = MainViewShift(self.cfg) if augment_main else None
        self.seed = seed
        self._tables: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()

    def _wrist_keys(self) -> list[str]:
        c = self.cfg
        return list(c.wrist_camera_keys[: c.wrist.num_views]) if c.separate_wrist else []

    def __len__(self) -> int:
        return len(self.samples)

    def _episode_table(self, ep: int):
        if ep not in self._tables:
            c = self.cfg
            a = self.ds.vector(ep, c.action_key)
            s = self.ds.vector(ep, c.state_key)
            if a.shape[1] != c.action_dim or s.shape[1] != c.state_dim:
                raise DataError(f"action/state are {a.shape[1]}-D/{s.shape[1]}-D, config wants "
                                f"{c.action_dim}/{c.state_dim}", episode=ep, file=self.ds.episode(ep).data_file)
            self._tables[ep] = (self.norm.normalize("action", a).astype(np.float32),
                                self.norm.normalize("state", s).astype(np.float32))
            while len(self._tables) > 256:
                self._tables.popitem(last=False)
        return self._tables[ep]

    def __getitem__(self, item) -> dict[str, torch.Tensor]:
        if torch.utils.data.get_worker_info() is not None:
            return self._sample(item)
        # In the main process (num_workers=0) the per-sample tensor ops are tiny; run them on one
        # intra-op thread: on a busy CPU, thread contention made them ~15x slower (bench data).
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._sample(item)
        finally:
            torch.set_num_threads(threads)

    def _sample(self, item) -> dict[str, torch.Tensor]:
        index, epoch = item if isinstance(item, tuple) else (item, 0)
        ep, t = (int(v) for v in self.samples[index])
        c, spec = self.cfg, self.spec
        L = self.ds.episode(ep).length
        acts, states = self._episode_table(ep)
        ai, av = spec.actions(t, L)
        out = {
            "actions": torch.from_numpy(acts[ai]),
            "action_mask": torch.from_numpy(av),
            "state": torch.from_numpy(states[t]),
        }
        emb, mask = self.cache.text[self.ds.task(ep)]
        out["text_embeds"], out["text_mask"] = emb, mask
        out["video_latents"] = self.cache.rows("video_latents", ep, [t])[0].float()
        shifts = None
        if self.main_shift is not None:
            # Its own stream (the trailing 1), so switching the wrist augmentation on or off
            # does not change the main view's draws.
            shifts = self.main_shift.draw(torch.Generator().manual_seed(hash((self.seed, epoch, index, 1)) & 0x7FFFFFFF))
            out["video_latents"] = self.main_shift.latents(out["video_latents"], shifts)
        out["video_frame_mask"] = torch.from_numpy(spec.latent_valid(t, L))
        if c.separate_wrist:
            hist = spec.wrist_history_indices(t)
            imgs = torch.stack([to_model_images(self.ds.frames(ep, k, hist), c.wrist.image_size) for k in self._wrist_keys()])
            if self.augment is not None:
                g = torch.Generator().manual_seed(hash((self.seed, epoch, index)) & 0x7FFFFFFF)
                imgs = self.augment(imgs, g)
            out["wrist_images"] = imgs  # (V, T, 3, h, w)
        if "wrist_latents" in self.targets:
            out["wrist_latents"] = self.cache.rows("wrist_latents", ep, [t])[0].float()
            tok_valid = torch.from_numpy(spec.teacher_clip(t, L)[1])
            out["wrist_latent_mask"] = tok_valid.unsqueeze(0).expand(c.wrist.num_views, -1).clone()
        if c.has_wrist_predictor and c.wrist.target == "rgb":
            ri, rv = spec.wrist_rgb(t, L)
            out["wrist_rgb"] = torch.stack([to_model_images(self.ds.frames(ep, k, ri), c.wrist.rgb_target_size)
                                            for k in self._wrist_keys()])
            out["wrist_rgb_mask"] = torch.from_numpy(rv).unsqueeze(0).expand(c.wrist.num_views, -1).clone()
        if "masks" in self.targets or "skeletons" in self.targets:
            # delta_k drawn per (seed, epoch, sample) when sampled, so a resumed run redraws the same.
            rng = np.random.default_rng(hash((self.seed, epoch, index)) & 0x7FFFFFFFFFFFFFFF) if c.samples_offsets else None
            off = spec.draw_future_offsets(rng)
            fi, fv = spec.future(t, L, off)
            fv = torch.from_numpy(fv)
            if c.samples_offsets:
                out["aux_offsets"] = torch.from_numpy(off)
            if "masks" in self.targets:
                out["aux_masks"] = self.cache.rows("masks", ep, fi).float()
                if shifts is not None:
                    out["aux_masks"] = self.main_shift.maps(out["aux_masks"], shifts[0])
                out["aux_mask_valid"] = self.cache.rows("mask_valid", ep, fi) & fv[:, None]
            if "skeletons" in self.targets:
                out["aux_skeletons"] = self.cache.rows("skeletons", ep, fi).float() / 255.0
                if shifts is not None:
                    out["aux_skeletons"] = self.main_shift.maps(out["aux_skeletons"], shifts[0])
                out["aux_skeleton_valid"] = self.cache.rows("skeleton_valid", ep, fi) & fv
        return out


# Decoded wrist videos a worker may keep (uint8). The mw-quick demo's 40 episodes at 64x64 are 31 MB:
# kept whole, each episode is decoded once per worker instead of on most samples (a shuffled epoch
# over 40 episodes missed a 16-episode cache on ~55% of samples, and decoding was 80% of a sample).
FRAME_CACHE_BYTES = 512 * 2**20


def _frame_cache_size(ds: LeRobotDataset, keys: list[str], lengths: dict[int, int]) -> int:
    """Episodes x cameras to cache: all of them when their decoded frames fit FRAME_CACHE_BYTES,
    else 16 (the earlier fixed size)."""
    if not keys:
        return 16
    try:
        per_frame = sum(int(np.prod(ds.info["features"][k]["shape"])) for k in keys)
    except (KeyError, TypeError, ValueError):
        return 16
    total = per_frame * sum(lengths.values())
    return len(lengths) * len(keys) if total <= FRAME_CACHE_BYTES else 16


def build_dataloader(
    cfg,
    data_dir: str | Path,
    cache_dir: str | Path,
    *,
    batch_size: int,
    num_workers: int = 2,
    seed: int = 0,
    epoch: int = 0,
    shuffle: bool = True,
    drop_last: bool = True,
    rank: int = 0,
    world: int = 1,
    norm_stats: str | Path | None = None,
    augment: bool = False,
    check_cache: bool = True,
) -> torch.utils.data.DataLoader:
    """DataLoader of training batches in `cfg.fake_batch` format. Call `loader.sampler.set_epoch(e)`
    before each epoch. Raises StaleCacheError before anything is loaded if the cache does not match
    (cfg, dataset). `norm_stats` defaults to DATASET/meta/norm_stats.json (`futureduet data stats`)."""
    ds = WindowDataset(cfg, data_dir, cache_dir, normalizer=norm_stats, augment=augment, seed=seed, check_cache=check_cache)
    if len(ds) == 0:
        raise ValueError(f"no training windows: the cache at {cache_dir} holds no usable episodes")
    sampler = EpochSampler(len(ds), seed=seed, shuffle=shuffle, rank=rank, world=world, drop_last=drop_last,
                           batch_size=batch_size)
    sampler.set_epoch(epoch)
    return torch.utils.data.DataLoader(
        ds,
        batch_size=batch_size,
        sampler=sampler,
        num_workers=num_workers,
        drop_last=drop_last,
        persistent_workers=num_workers > 0,
        # "spawn" would re-import torch in every worker (~2 s each); fork is safe here because the
        # dataset opens its files lazily in each worker.
        multiprocessing_context="fork" if num_workers > 0 else None,
        worker_init_fn=worker_init,
        pin_memory=False,
    )
