"""Tests of DepthDataModule: collation of real samples, shuffling and drop_last only for training."""

import pytest
import torch
from torch.utils.data import Dataset

from mixdepth.data import DepthDataModule, SyntheticDataset


class IndexDataset(Dataset):
    def __init__(self, size):
        self.size = size

    def __len__(self):
        return self.size

    def __getitem__(self, index):
        return {"index": index}


def loader_order(loader):
    return [i for batch in loader for i in batch["index"].tolist()]


def test_synthetic_batches_collate_with_the_right_shapes():
    train = SyntheticDataset("train", 4, 64, 192, ["-1", "1", "s"], augment=True)
    val = SyntheticDataset("val", 3, 64, 192, ["-1", "1", "s"])
    module = DepthDataModule(train, val, None, batch_size=2, num_workers=0)
    batch = next(iter(module.train_dataloader()))
    for key in ["frames", "inputs"]:
        assert set(batch[key]) == {"0", "-1", "1", "s"}
        for image in batch[key].values():
            assert image.shape == (2, 3, 64, 192) and image.dtype == torch.float32
    assert batch["K"].shape == (2, 3, 3)
    assert batch["T_stereo"].shape == (2, 4, 4)
    assert batch["depth_gt"].shape == (2, 1, 64, 192)
    assert set(batch["poses_gt"]) == {"-1", "1"} and batch["poses_gt"]["1"].shape == (2, 4, 4)
    assert batch["index"].shape == (2,)
    val_batches = list(module.val_dataloader())
    assert [b["frames"]["0"].shape[0] for b in val_batches] == [2, 1]  # the last val batch is kept
    assert val_batches[0]["index"].tolist() == [0, 1]


def test_only_the_train_loader_shuffles_and_drops_the_last_batch():
    module = DepthDataModule(IndexDataset(50), IndexDataset(50), IndexDataset(7), batch_size=4, seed=0)
    train_order = loader_order(module.train_dataloader())
    assert len(train_order) == 48  # 50 // 4 full batches
    assert len(set(train_order)) == 48 and train_order != sorted(train_order)
    assert loader_order(module.val_dataloader()) == list(range(50))
    assert loader_order(module.test_dataloader()) == list(range(7))
    # The order is a function of the module's seed and the epoch, not of the global random state.
    torch.manual_seed(1)
    assert loader_order(module.train_dataloader()) == train_order
    other = DepthDataModule(IndexDataset(50), None, batch_size=4, seed=1)
    assert loader_order(other.train_dataloader()) != train_order
    loader = module.train_dataloader()
    loader.batch_sampler.set_epoch(1)
    assert loader_order(loader) != train_order


def test_eval_batch_size_and_worker_defaults():
    module = DepthDataModule(IndexDataset(8), IndexDataset(5), batch_size=4, eval_batch_size=5)
    assert len(module.val_dataloader()) == 1
    assert module.persistent_workers is False
    assert DepthDataModule(None, None, batch_size=1, num_workers=2).persistent_workers is True


def test_missing_datasets_and_bad_arguments_raise():
    module = DepthDataModule(IndexDataset(8), None, None, batch_size=2)
    assert module.val_dataloader() == []  # data without ground truth: no validation
    with pytest.raises(ValueError, match="test"):
        module.test_dataloader()
    with pytest.raises(ValueError, match="train"):
        DepthDataModule(None, IndexDataset(2), batch_size=2).train_dataloader()
    with pytest.raises(ValueError, match="batch_size"):
        DepthDataModule(IndexDataset(3), None, batch_size=4).train_dataloader()
    with pytest.raises(ValueError, match="batch_size"):
        DepthDataModule(IndexDataset(3), None, batch_size=0)
    with pytest.raises(ValueError, match="num_workers"):
        DepthDataModule(IndexDataset(3), None, batch_size=1, num_workers=-1)
    with pytest.raises(ValueError, match="persistent_workers"):
        DepthDataModule(IndexDataset(3), None, batch_size=1, num_workers=0, persistent_workers=True)
