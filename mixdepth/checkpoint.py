"""Rebuild a trained :class:`~mixdepth.system.DepthSystem` from a mixdepth checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate

__all__ = ["CheckpointError", "read_checkpoint", "load_system"]


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, unreadable, not mixdepth's, or for a different model."""


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint file on the CPU and check it was written by mixdepth's training task."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises several unrelated types for corrupt files
        raise CheckpointError(f"cannot read checkpoint {path}: {error}") from error
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise CheckpointError(f"{path} is not a Lightning checkpoint (no 'state_dict')")
    info = checkpoint.get("mixdepth")
    if not info or not info.get("config"):
        raise CheckpointError(
            f"{path} was not written by mixdepth-train (no 'mixdepth' model description); cannot rebuild its model"
        )
    return checkpoint


def load_system(path: str | Path, expected_method: str | None = None):
    """Rebuild the model a checkpoint was trained with and load its weights.

    Args:
        path: ``.ckpt`` written by ``mixdepth-train``.
        expected_method: if given (``"MixtureMethod"`` or ``"BaselineMethod"``), raise when the checkpoint holds
            the other kind of model.

    Returns:
        ``(system, config)``: the :class:`~mixdepth.system.DepthSystem` in eval mode and the training config dict.
    """
    checkpoint = read_checkpoint(path)
    info = checkpoint["mixdepth"]
    if expected_method is not None and info.get("method") != expected_method:
        raise CheckpointError(f"{path} holds a {info.get('method')} model, expected {expected_method}")
    config = info["config"]
    system = instantiate(config["system"])
    state = checkpoint["state_dict"]
    own = system.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    mismatched = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or mismatched:
        raise CheckpointError(
            f"{path} does not match the model its config describes: missing {missing[:5]}, unexpected "
            f"{unexpected[:5]}, shape mismatch {mismatched[:5]}"
        )
    system.load_state_dict(state)
    system.run_config = config
    return system.eval(), config
