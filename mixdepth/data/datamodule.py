"""Lightning data module wrapping ready-made train / val / test datasets."""

from __future__ import annotations

import lightning.pytorch as pl
from torch.utils.data import DataLoader, Dataset


class DepthDataModule(pl.LightningDataModule):
    """Serves given datasets through DataLoaders with the default collate (nested dicts of tensors batch fine).

    Args:
        train: training dataset (shuffled, last incomplete batch dropped), or None.
        val: validation dataset (in order), or None.
        test: test dataset (in order), or None.
        batch_size: training batch size.
        num_workers: DataLoader worker processes (0 loads in the main process).
        pin_memory: pin batches in page-locked memory (useful with a GPU).
        persistent_workers: keep workers (and their dataset caches) alive across epochs; defaults to
            ``num_workers > 0``.
        eval_batch_size: batch size of the val/test loaders; defaults to ``batch_size``.
    """

    def __init__(
        self,
        train: Dataset | None,
        val: Dataset | None,
        test: Dataset | None = None,
        batch_size: int = 8,
        num_workers: int = 0,
        pin_memory: bool = False,
        persistent_workers: bool | None = None,
        eval_batch_size: int | None = None,
    ):
        super().__init__()
        if not isinstance(batch_size, int) or batch_size <= 0:
            raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
        if eval_batch_size is not None and (not isinstance(eval_batch_size, int) or eval_batch_size <= 0):
            raise ValueError(f"eval_batch_size must be a positive int or None, got {eval_batch_size!r}")
        if not isinstance(num_workers, int) or num_workers < 0:
            raise ValueError(f"num_workers must be a non-negative int, got {num_workers!r}")
        if persistent_workers and num_workers == 0:
            raise ValueError("persistent_workers=True needs num_workers > 0, got num_workers=0")
        self.train_set = train
        self.val_set = val
        self.test_set = test
        self.batch_size = batch_size
        self.eval_batch_size = batch_size if eval_batch_size is None else eval_batch_size
        self.num_workers = num_workers
        self.pin_memory = pin_memory
        self.persistent_workers = num_workers > 0 if persistent_workers is None else persistent_workers

    def _loader(self, dataset: Dataset | None, name: str, batch_size: int, train: bool) -> DataLoader:
        if dataset is None:
            raise ValueError(f"DepthDataModule has no {name} dataset (got {name}=None), cannot build its loader")
        if train and len(dataset) < batch_size:
            raise ValueError(
                f"train dataset has {len(dataset)} samples, fewer than batch_size={batch_size}: "
                "with drop_last=True there would be no batch"
            )
        return DataLoader(
            dataset,
            batch_size=batch_size,
            shuffle=train,
            drop_last=train,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers,
        )

    def train_dataloader(self) -> DataLoader:
        """Shuffled training batches, incomplete last batch dropped."""
        return self._loader(self.train_set, "train", self.batch_size, train=True)

    def val_dataloader(self) -> DataLoader:
        """Validation batches in dataset order."""
        return self._loader(self.val_set, "val", self.eval_batch_size, train=False)

    def test_dataloader(self) -> DataLoader:
        """Test batches in dataset order."""
        return self._loader(self.test_set, "test", self.eval_batch_size, train=False)
