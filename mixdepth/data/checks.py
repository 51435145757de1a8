"""Pre-flight: the first sample of every split loaded and checked before the first training step.

Training used to find a bad split only when it first used it (validation after a whole epoch). :func:`preflight`
loads sample 0 of train, val and test and checks what the training step and the validation need: images
``(3, H, W)`` at the network size with finite values in ``[0, 1]``, finite intrinsics with positive focal lengths,
ground truth ``(1, Hg, Wg)`` finite and non-negative, and present in the validation split when a checkpoint monitors
a validation metric. ``mixdepth-data check`` runs the same checks (:func:`check_sample`).
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["PreflightError", "check_sample", "load_first", "preflight"]

_TOLERANCE = 1e-4


class PreflightError(ValueError):
    """A split whose first sample cannot be loaded or is not what training needs (the message names it)."""


def _image_problems(name: str, image: Any, size: tuple[int, int] | None) -> list[str]:
    if not isinstance(image, torch.Tensor):
        return [f"{name} is a {type(image).__name__}, not a tensor"]
    problems = []
    if image.ndim != 3 or image.shape[0] != 3:
        problems.append(f"{name} has shape {tuple(image.shape)}, expected (3, H, W)")
    elif size is not None and tuple(image.shape[-2:]) != tuple(size):
        problems.append(f"{name} is {tuple(image.shape[-2:])}, the network input is {tuple(size)} (data.height/width)")
    if not torch.isfinite(image).all():
        problems.append(f"{name} holds non-finite values")
    elif image.numel() and (image.min() < -_TOLERANCE or image.max() > 1 + _TOLERANCE):
        problems.append(f"{name} has values in [{float(image.min()):.3g}, {float(image.max()):.3g}], expected [0, 1]")
    return problems


def check_sample(sample: Any, size: tuple[int, int] | None = None, needs_depth: bool = False) -> list[str]:
    """What is wrong with one sample (empty: nothing); ``size`` is the expected ``(H, W)`` of the images."""
    if not isinstance(sample, dict):
        return [f"a sample must be a dict, got {type(sample).__name__}"]
    problems = []
    for key in ("frames", "inputs"):
        images = sample.get(key)
        if not isinstance(images, dict) or "0" not in images:
            problems.append(f"sample has no {key}['0'] (keys: {sorted(sample)})")
            continue
        for frame, image in images.items():
            problems += _image_problems(f"{key}[{frame!r}]", image, size)
    K = sample.get("K")
    if not isinstance(K, torch.Tensor) or tuple(K.shape) != (3, 3):
        problems.append(f"K must be a (3, 3) tensor, got {getattr(K, 'shape', type(K).__name__)}")
    elif not torch.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        problems.append(f"K must be finite with positive focal lengths, got {K.tolist()}")
    depth = sample.get("depth_gt")
    if depth is None:
        if needs_depth:
            problems.append("no ground truth (depth_gt), which the monitored validation metric needs")
    elif not isinstance(depth, torch.Tensor) or depth.ndim != 3 or depth.shape[0] != 1 or min(depth.shape[1:]) < 2:
        problems.append(f"depth_gt must be (1, H, W), got {tuple(getattr(depth, 'shape', ()))}")
    elif not torch.isfinite(depth).all() or depth.min() < 0:
        problems.append("depth_gt holds non-finite or negative values (0 marks invalid pixels)")
    elif needs_depth and not (depth > 0).any():
        problems.append("depth_gt has no valid pixel")
    return problems


def _describe(dataset: Any) -> str:
    files = []
    if hasattr(dataset, "sample_files"):
        try:
            files = [str(p) for p in dataset.sample_files(0)]
        except Exception:  # the listing is only for the message
            files = []
    return f"{type(dataset).__name__}" + (f" (files of sample 0: {', '.join(files[:6])})" if files else "")


def load_first(dataset: Any, split: str) -> dict:
    """Sample 0 of ``dataset``; an empty dataset or a failing load raises :class:`PreflightError` naming ``split``."""
    if len(dataset) == 0:
        raise PreflightError(f"[{split}] the split is empty: {_describe(dataset)}")
    try:
        return dataset[0]
    except Exception as error:  # any loading error, reported with the split and its files
        raise PreflightError(f"[{split}] cannot load sample 0 of {_describe(dataset)}: {error}") from error


def preflight(
    datamodule: Any, size: tuple[int, int], needs_val_depth: bool = True, needs_test_depth: bool = True
) -> None:
    """Load and check sample 0 of every split of ``datamodule`` (``train_set``, ``val_set``, ``test_set``).

    Args:
        size: the network input ``(H, W)``.
        needs_val_depth: the validation split must carry ground truth (a checkpoint monitors a validation metric).
        needs_test_depth: the test split must carry ground truth (it is evaluated after fitting).

    Raises:
        PreflightError: every problem found, each prefixed by its split.
    """
    problems = []
    for split in ("train", "val", "test"):
        dataset = getattr(datamodule, f"{split}_set", None)
        if dataset is None:
            continue
        try:
            sample = load_first(dataset, split)
        except PreflightError as error:
            problems.append(str(error))
            continue
        needs_depth = (split == "test" and needs_test_depth) or (split == "val" and needs_val_depth)
        problems += [f"[{split}] {p} ({_describe(dataset)})" for p in check_sample(sample, size, needs_depth)]
    if problems:
        raise PreflightError("pre-flight check of the data failed:\n  " + "\n  ".join(problems))
