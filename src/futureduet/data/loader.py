"""The training sampler and worker set-up (`futureduet.samples.build_dataloader` uses them).

Shuffling is a pure function of (seed, epoch): `EpochSampler` draws a permutation from a generator
seeded with both, then takes every `world`-th index from `rank`, so N processes see disjoint
samples and a resumed run at epoch e sees exactly the order an uninterrupted run saw. The sampler
yields (index, epoch) so augmentation draws are also a function of (seed, epoch, index), whatever
the number of workers.
"""

from __future__ import annotations

import torch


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


def worker_init(_: int) -> None:
    # One intra-op thread per worker: the workers already run in parallel, and an OpenMP pool
    # inherited through fork can deadlock at its first parallel region.
    torch.set_num_threads(1)
