"""Training order and augmentation randomness that resume and data-parallel training reproduce exactly."""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

from mixdepth.data.sampling import EpochBatchSampler, ResumableLoader


class RandomItem(Dataset):
    """Items that draw from torch's global generator, as the augmentations do."""

    def __len__(self):
        return 20

    def __getitem__(self, index):
        return {"index": index, "noise": torch.rand(())}


def _batches(loader):
    return [(batch["index"].tolist(), batch["noise"].tolist()) for batch in loader]


def test_augmentation_draws_depend_on_seed_epoch_and_item_only():
    first = _batches(ResumableLoader(RandomItem(), EpochBatchSampler(20, 4, seed=3)))
    torch.manual_seed(123)  # another global state, and workers: the same draws
    again = _batches(ResumableLoader(RandomItem(), EpochBatchSampler(20, 4, seed=3), num_workers=2))
    assert first == again
    sampler = EpochBatchSampler(20, 4, seed=3)
    sampler.set_epoch(1)
    assert _batches(ResumableLoader(RandomItem(), sampler)) != first


def test_a_restored_loader_resumes_after_the_served_batches():
    loader = ResumableLoader(RandomItem(), EpochBatchSampler(20, 4, seed=0))
    loader.batch_sampler.set_epoch(2)
    full = _batches(loader)
    iterator = iter(loader)
    next(iterator), next(iterator)
    state = loader.state_dict()
    assert state == {"epoch": 2, "batches": 2}
    restored = ResumableLoader(RandomItem(), EpochBatchSampler(20, 4, seed=0))
    restored.load_state_dict(state)
    restored.batch_sampler.set_epoch(2)
    assert _batches(restored) == full[2:]
    assert restored.state_dict() == {"epoch": 2, "batches": 5}
    assert _batches(restored) == full  # the skip applies to the resumed epoch only


def test_ranks_split_every_global_batch_like_one_large_batch():
    single = list(EpochBatchSampler(21, 4, seed=5))
    ranks = [list(EpochBatchSampler(21, 2, seed=5, rank=r, world_size=2)) for r in range(2)]
    assert len(single) == len(ranks[0]) == len(ranks[1]) == 5
    for step, batch in enumerate(single):
        assert ranks[0][step] + ranks[1][step] == batch
    unshuffled = list(EpochBatchSampler(6, 2, seed=5, shuffle=False))
    assert [[i for i, _ in batch] for batch in unshuffled] == [[0, 1], [2, 3], [4, 5]]
