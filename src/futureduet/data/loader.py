"""The training DataLoader: `build_dataloader(cfg, data_dir, cache_dir, ...)`.

Shuffling is a pure function of (seed, epoch): `EpochSampler` draws a permutation from a generator
seeded with both, then takes every `world`-th index from `rank`, so N processes see disjoint
samples and a resumed run at epoch e sees exactly the order an uninterrupted run saw. The sampler
yields (index, epoch) so augmentation draws are also a function of (seed, epoch, index), whatever
the number of workers.
"""

from __future__ import annotations

from pathlib import Path

import torch

from futureduet.data.dataset import WindowDataset


class EpochSampler(torch.utils.data.Sampler):
    def __init__(self, n: int, *, seed: int = 0, shuffle: bool = True, rank: int = 0, world: int = 1,
                 drop_last: bool = False, batch_size: int = 1):
        if not 0 <= rank < world:
            raise ValueError(f"rank {rank} outside 0..{world - 1}")
        self.n, self.seed, self.shuffle, self.rank, self.world = n, seed, shuffle, rank, world
        self.drop_last, self.batch_size = drop_last, batch_size
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def order(self) -> list[int]:
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
            idx = torch.randperm(self.n, generator=g).tolist()
        else:
            idx = list(range(self.n))
        per_rank = len(idx) // self.world if self.drop_last else -(-len(idx) // self.world)
        if not self.drop_last and per_rank * self.world > len(idx):  # pad by wrapping, as DistributedSampler
            idx += idx[: per_rank * self.world - len(idx)]
        mine = idx[self.rank : per_rank * self.world : self.world]
        if self.drop_last:
            mine = mine[: len(mine) // self.batch_size * self.batch_size]
        return mine

    def __iter__(self):
        return iter([(i, self.epoch) for i in self.order()])

    def __len__(self) -> int:
        return len(self.order())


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


def worker_init(_: int) -> None:
    # One intra-op thread per worker: the workers already run in parallel, and an OpenMP pool
    # inherited through fork can deadlock at its first parallel region.
    torch.set_num_threads(1)
