"""Lightning data module wrapping ready-made train / val / test datasets."""

from __future__ import annotations

import lightning.pytorch as pl
import torch
from torch.utils.data import DataLoader, Dataset

from mixdepth.data.sampling import EpochBatchSampler, ResumableLoader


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
        seed: seed of the training order and augmentations (:mod:`mixdepth.data.sampling`); None: torch's
            initial seed (``seed_everything``'s).
        shuffle: shuffle the training items each epoch.

    The training order and augmentations are functions of ``(seed, epoch, item)``, so a run resumed from a
    mid-epoch checkpoint continues exactly. Under data-parallel training (the attached trainer's ``world_size`` > 1)
    every rank takes its share of each global batch, and validation / test items are split between the ranks
    without duplicates (metrics are reduced over the ranks, see ``DepthSystem``); set the trainer's
    ``use_distributed_sampler=false`` (``conf/trainer/ddp.yaml`` does).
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
        seed: int | None = None,
        shuffle: bool = True,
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
        self.seed = torch.initial_seed() if seed is None else int(seed)
        self.shuffle = bool(shuffle)

    def _ranks(self) -> tuple[int, int]:
        """``(rank, world_size)`` of the attached trainer, ``(0, 1)`` without one."""
        trainer = self.trainer
        if trainer is None:
            return 0, 1
        if trainer.world_size > 1 and getattr(trainer._accelerator_connector, "use_distributed_sampler", False):
            raise ValueError(
                "DepthDataModule splits the data between ranks itself: set trainer.use_distributed_sampler=false"
            )
        return trainer.global_rank, trainer.world_size

    def _generator(self) -> torch.Generator:
        # A private generator: creating loader iterators must not draw from the global random state, which the
        # training step uses (so a resumed run and an uninterrupted one consume it alike).
        return torch.Generator().manual_seed(self.seed)

    def _loader(self, dataset: Dataset | None, name: str, batch_size: int, train: bool) -> DataLoader:
        if dataset is None:
            raise ValueError(f"DepthDataModule has no {name} dataset (got {name}=None), cannot build its loader")
        if train and len(dataset) < batch_size:
            raise ValueError(
                f"train dataset has {len(dataset)} samples, fewer than batch_size={batch_size}: "
                "with drop_last=True there would be no batch"
            )
        rank, world = self._ranks()
        options = {
            "num_workers": self.num_workers,
            "pin_memory": self.pin_memory,
            "persistent_workers": self.persistent_workers,
            "generator": self._generator(),
        }
        if train:
            sampler = EpochBatchSampler(len(dataset), batch_size, self.seed, self.shuffle, rank, world)
            if len(sampler) == 0:
                raise ValueError(
                    f"train dataset has {len(dataset)} samples, fewer than batch_size={batch_size} x {world} rank(s)"
                )
            return ResumableLoader(dataset, sampler, **options)
        if world > 1:  # each rank its own items, none twice (metrics are summed over the ranks)
            return DataLoader(dataset, batch_size=batch_size, sampler=range(rank, len(dataset), world), **options)
        return self.eval_loader(dataset, batch_size)

    def eval_loader(self, dataset: Dataset, batch_size: int | None = None) -> DataLoader:
        """All of ``dataset`` in order on this process (e.g. the test after fit, run on rank 0 only)."""
        if dataset is None:
            raise ValueError("DepthDataModule has no dataset to evaluate (got None): set data.datamodule.test")
        return DataLoader(
            dataset,
            batch_size=batch_size or self.eval_batch_size,
            shuffle=False,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers,
            generator=self._generator(),
        )

    def train_dataloader(self) -> DataLoader:
        """Shuffled training batches, incomplete last batch dropped."""
        return self._loader(self.train_set, "train", self.batch_size, train=True)

    def val_dataloader(self) -> DataLoader | list:
        """Validation batches in dataset order (none, ``[]``, for data without ground truth: ``val=None``)."""
        if self.val_set is None:
            return []
        return self._loader(self.val_set, "val", self.eval_batch_size, train=False)

    def test_dataloader(self) -> DataLoader:
        """Test batches in dataset order."""
        return self._loader(self.test_set, "test", self.eval_batch_size, train=False)
