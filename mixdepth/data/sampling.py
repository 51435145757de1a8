"""Training data order and augmentation randomness that a resumed run reproduces exactly, on one or many ranks.

The order of epoch ``e`` is a permutation drawn from ``(seed, e)`` alone, and the augmentation of dataset item ``i``
in epoch ``e`` draws from a generator seeded with ``(seed, e, i)`` alone (:class:`SeededDataset`). Neither depends on
the global random state, on how many DataLoader workers there are, or on where a run was interrupted:
:class:`ResumableLoader` records how many batches of the current epoch it has served (Lightning stores that with
every checkpoint) and, after a restart, skips exactly those.

With ``world_size`` ranks every *global* batch of ``batch_size * world_size`` consecutive items of the permutation is
split in rank order, so ``W`` ranks with batch ``B`` see the same global batches as one process with batch ``W * B``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import torch
from torch.utils.data import DataLoader, Dataset, Sampler

__all__ = ["item_seed", "SeededDataset", "EpochBatchSampler", "ResumableLoader"]

_MASK = (1 << 63) - 1


def item_seed(seed: int, epoch: int, index: int) -> int:
    """The augmentation seed of dataset item ``index`` in ``epoch`` (a fixed mix of the three numbers)."""
    value = (int(seed) * 0x9E3779B97F4A7C15 + int(epoch) * 0xBF58476D1CE4E5B9 + int(index) * 0x94D049BB133111EB) & _MASK
    value ^= value >> 31
    return (value * 0xD6E8FEB86659FD93) & _MASK


class SeededDataset(Dataset):
    """Wraps a dataset so that ``self[(index, seed)]`` loads ``dataset[index]`` with torch's CPU random state seeded
    to ``seed`` (restored afterwards); ``self[index]`` is ``dataset[index]`` unchanged."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, key: int | tuple[int, int]) -> Any:
        if not isinstance(key, tuple):
            return self.dataset[key]
        index, seed = key
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return self.dataset[index]


class EpochBatchSampler(Sampler):
    """Batches of ``(index, augmentation seed)`` for one rank, the order a function of ``(seed, epoch)``.

    Args:
        num_items: dataset length.
        batch_size: per-rank batch size.
        seed: run seed.
        shuffle: permute the items each epoch (else dataset order).
        rank, world_size: this process's rank and the number of ranks.

    Incomplete global batches are dropped (as ``drop_last=True``). Lightning calls :meth:`set_epoch` before each
    epoch; :meth:`skip_next` makes the next epoch started at ``epoch`` skip its first batches (resume).
    """

    def __init__(
        self, num_items: int, batch_size: int, seed: int, shuffle: bool = True, rank: int = 0, world_size: int = 1
    ) -> None:
        if batch_size <= 0 or world_size <= 0 or not 0 <= rank < world_size:
            raise ValueError(f"bad sampler arguments: batch_size={batch_size}, rank={rank}, world_size={world_size}")
        self.num_items, self.batch_size, self.seed, self.shuffle = num_items, batch_size, int(seed), shuffle
        self.rank, self.world_size = rank, world_size
        self.epoch = 0
        self._skip: tuple[int, int] | None = None

    def set_epoch(self, epoch: int) -> None:
        """The epoch whose order the next iteration yields."""
        self.epoch = int(epoch)

    def skip_next(self, epoch: int, batches: int) -> None:
        """Skip the first ``batches`` batches when the next iteration is of ``epoch`` (a resumed epoch)."""
        self._skip = (int(epoch), int(batches))

    def __len__(self) -> int:
        return self.num_items // (self.batch_size * self.world_size)

    def order(self, epoch: int) -> list[int]:
        """The item order of ``epoch`` (the same on every rank)."""
        if not self.shuffle:
            return list(range(self.num_items))
        generator = torch.Generator().manual_seed(item_seed(self.seed, epoch, -1))
        return torch.randperm(self.num_items, generator=generator).tolist()

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        epoch, start = self.epoch, 0
        if self._skip is not None and self._skip[0] == epoch:
            start = self._skip[1]
        self._skip = None
        order = self.order(epoch)
        step = self.batch_size * self.world_size
        for batch in range(start, len(self)):
            first = batch * step + self.rank * self.batch_size
            yield [(i, item_seed(self.seed, epoch, i)) for i in order[first : first + self.batch_size]]


class ResumableLoader(DataLoader):
    """A training DataLoader over :class:`EpochBatchSampler` whose position Lightning saves in checkpoints.

    ``state_dict()`` is ``{"epoch", "batches"}``: the epoch being served and how many of its batches have been
    handed to the training loop; ``load_state_dict`` makes the next iteration of that epoch resume after them.
    """

    def __init__(self, dataset: Dataset, batch_sampler: EpochBatchSampler, **kwargs: Any) -> None:
        super().__init__(SeededDataset(dataset), batch_sampler=batch_sampler, **kwargs)
        self._served = 0
        self._epoch = 0

    def __iter__(self) -> Iterator[Any]:  # a generator: the epoch is read at the first batch, after set_epoch
        sampler: EpochBatchSampler = self.batch_sampler  # type: ignore[assignment]
        self._epoch = sampler.epoch
        self._served = sampler._skip[1] if sampler._skip and sampler._skip[0] == sampler.epoch else 0
        for batch in super().__iter__():
            self._served += 1
            yield batch

    def state_dict(self) -> dict[str, int]:
        """Where the current epoch stands."""
        return {"epoch": self._epoch, "batches": self._served}

    def load_state_dict(self, state: dict[str, int]) -> None:
        """Resume the saved epoch after its served batches."""
        self.batch_sampler.skip_next(state["epoch"], state["batches"])  # type: ignore[union-attr]
