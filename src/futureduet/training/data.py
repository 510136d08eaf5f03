"""Training batches with a resumable position: real windows (data/) or `cfg.fake_batch`.

Position = (epoch, batch index within the epoch). The shuffled order of an epoch is a pure function
of (seed, epoch) (`data.loader.EpochSampler`), so resuming only needs the position: the sampler
starts that epoch at the saved batch without loading the skipped samples. Each rank takes every
world-th sample of the permutation, so ranks see disjoint data; we shard here rather than letting
`accelerator.prepare` wrap the loader, because its wrapper would re-shard an already sharded
sampler and its skip logic iterates (decodes) the skipped batches.

Fake batches (no --data) are `cfg.fake_batch(B, seed)` with the seed a function of (seed, step,
micro-batch, rank): deterministic, different on every rank, no disk needed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from futureduet.data.loader import EpochSampler, worker_init


class _ResumableSampler(EpochSampler):
    """EpochSampler that starts its current epoch `skip` samples in."""

    skip = 0

    def __iter__(self):
        order = self.order()[self.skip:]
        return iter([(i, self.epoch) for i in order])

    def __len__(self) -> int:
        return max(len(self.order()) - self.skip, 0)


class BatchStream:
    """Iterator of training batches; `state()` / `load_state()` give and take the position."""

    def __init__(self, cfg, *, batch_size: int, seed: int, rank: int, world: int,
                 data: str | None = None, cache: str | None = None, norm_stats: str | None = None,
                 num_workers: int = 2, fake_pool: int = 0, augment_wrist: bool = False,
                 augment_main: bool = False):
        self.cfg, self.batch_size, self.seed, self.rank, self.world = cfg, batch_size, seed, rank, world
        self.epoch, self.batch = 0, 0
        self.fake_pool = fake_pool
        self.loader = None
        self.norm_stats: dict | None = None
        if data is None:
            return
        from futureduet.samples import WindowDataset

        ns = Path(norm_stats) if norm_stats else Path(data) / "meta" / "norm_stats.json"
        if not ns.is_file() and norm_stats:
            raise FileNotFoundError(f"normalisation stats {ns} not found (--norm-stats)")
        if not ns.is_file():  # a dataset written before its writer made them: compute once, say so
            from futureduet.data.stats import dataset_stats

            norm, _ = dataset_stats(data, action_key=cfg.action_key, state_key=cfg.state_key)
            norm.save(ns)  # atomic, so ranks that race here write the same file safely
            print(f"futureduet train: {ns} was missing: computed zscore statistics from {data} and wrote them "
                  "(`futureduet data stats` for other modes)", file=sys.stderr)
        if augment_wrist and not cfg.separate_wrist:
            raise ValueError(f"--augment-wrist: model '{cfg.name}' has no separate wrist pathway (wrist.pathway "
                             f"'{cfg.wrist.pathway}'), so there are no wrist encoder frames to augment")
        self.dataset = WindowDataset(cfg, data, cache, normalizer=ns, seed=seed, augment=augment_wrist,
                                     augment_main=augment_main)
        import json

        self.norm_stats = json.loads(ns.read_text())
        n = len(self.dataset)
        if n < batch_size * world:
            raise ValueError(f"{n} training windows cannot fill one batch of {batch_size} on {world} process(es); "
                             "record more demos or lower --batch-size")
        self.sampler = _ResumableSampler(n, seed=seed, shuffle=True, rank=rank, world=world, drop_last=True,
                                         batch_size=batch_size)
        self.batches_per_epoch = len(self.sampler.order()) // batch_size
        self.loader = torch.utils.data.DataLoader(
            self.dataset, batch_size=batch_size, sampler=self.sampler, num_workers=num_workers, drop_last=True,
            # Persistent: the workers (and their decoded-frame caches) live for the whole run. Each
            # epoch's `iter(loader)` still re-iterates the sampler in this process, so the epoch's
            # order and resume skip apply; per-sample randomness is keyed by (seed, epoch, index).
            persistent_workers=num_workers > 0,
            multiprocessing_context="fork" if num_workers > 0 else None,
            worker_init_fn=worker_init,
        )
        self._it = None

    @property
    def fake(self) -> bool:
        return self.loader is None

    def state(self) -> dict:
        return {"epoch": self.epoch, "batch": self.batch}

    def load_state(self, state: dict) -> None:
        self.epoch, self.batch = int(state["epoch"]), int(state["batch"])
        self._it = None

    def next(self, step: int, micro: int = 0) -> dict[str, torch.Tensor]:
        if self.fake:
            k = step % self.fake_pool if self.fake_pool else step
            s = ((self.seed * 1_000_003 + k) * 64 + micro) * 4096 + self.rank
            self.batch += 1
            return self.cfg.fake_batch(self.batch_size, seed=s % (2**62))
        while True:
            if self._it is None:
                if self.batch >= self.batches_per_epoch:
                    self.epoch, self.batch = self.epoch + 1, 0
                self.sampler.set_epoch(self.epoch)
                self.sampler.skip = self.batch * self.batch_size
                self._it = iter(self.loader)
            try:
                out = next(self._it)
            except StopIteration:
                self._it = None
                self.epoch, self.batch = self.epoch + 1, 0
                continue
            self.batch += 1
            return out


def batch_digest(batch: dict[str, torch.Tensor]) -> float:
    """A number that differs between different batches (logged per rank to show sharding works)."""
    a = batch["actions"].double().flatten()
    w = torch.arange(1, a.numel() + 1, dtype=torch.float64)
    return float((a * w).sum() / a.numel())
