"""Rebuild a trained :class:`~mixdepth.system.DepthSystem` from a mixdepth checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from hydra.utils import get_class, instantiate

__all__ = [
    "CheckpointError",
    "read_checkpoint",
    "load_system",
    "inference_options",
    "with_inference_options",
    "warm_start",
]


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


def load_system(path: str | Path, expected_method: str | None = None, inference: dict[str, Any] | None = None):
    """Rebuild the model a checkpoint was trained with and load its weights.

    Args:
        path: ``.ckpt`` written by ``mixdepth-train``.
        expected_method: if given (``"MixtureMethod"`` or ``"BaselineMethod"``), raise when the checkpoint holds
            the other kind of model.
        inference: inference options of the checkpoint's method to use instead of the trained ones (only those
            the method lists in ``inference_options``, e.g. a mixture's ``alpha_threshold`` or
            ``alpha_guide_radius``: the weights do not depend on them).

    Returns:
        ``(system, config)``: the :class:`~mixdepth.system.DepthSystem` in eval mode and the training config dict
        as trained (``system.run_config`` is the same with ``inference`` applied to its method, what the system
        predicts with).
    """
    checkpoint = read_checkpoint(path)
    info = checkpoint["mixdepth"]
    if expected_method is not None and info.get("method") != expected_method:
        raise CheckpointError(f"{path} holds a {info.get('method')} model, expected {expected_method}")
    trained = info["config"]
    config = with_inference_options(trained, inference, path) if inference else trained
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
    return system.eval(), trained


def inference_options(value: Any) -> dict[str, Any]:
    """A config's ``inference`` entry (``null``, a mapping or an OmegaConf node) as a plain dict of options."""
    if value is None:
        return {}
    if hasattr(value, "items"):
        return {str(key): (item.item() if hasattr(item, "item") else item) for key, item in dict(value).items()}
    raise CheckpointError(
        f"inference must be a mapping of method options (e.g. {{alpha_threshold: 0.6}}), got {value!r}"
    )


def with_inference_options(config: dict[str, Any], options: dict[str, Any], path: str | Path) -> dict[str, Any]:
    """A copy of a checkpoint's training ``config`` whose method takes ``options``; refuses an option that is not
    one of the method's ``inference_options`` (one that would change what the weights mean), naming it."""
    method = dict(config["system"]["method"])
    allowed = tuple(getattr(get_class(method["_target_"]), "inference_options", ()))
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise CheckpointError(
            f"{path}: {unknown} are not inference options of its {method['_target_'].rsplit('.', 1)[-1]} "
            f"(those are {list(allowed)})"
        )
    method.update(options)
    return {**config, "system": {**config["system"], "method": method}}


# Parameters of the decoders' per-scale output heads (MD2 and HR-Depth both name them so).
_HEAD_MARKER = ".output_convs."
_ALPHA_DECODER = "depth_net.last_channel_decoder."


def _alpha_decoder_source(key: str, state: dict[str, Any]) -> Any:
    """For a parameter of a separate alpha decoder that ``state`` lacks, the same parameter of ``state``'s one
    decoder (below the output heads, whose channels mean something else there), else ``None``."""
    if not key.startswith(_ALPHA_DECODER) or _HEAD_MARKER in key:
        return None
    return state.get("depth_net.decoder." + key.removeprefix(_ALPHA_DECODER))


def warm_start(system: Any, path: str | Path) -> dict[str, int]:
    """Start ``system`` from a trained checkpoint's weights (``init_from=<checkpoint>``).

    Every parameter whose name and shape match is copied: encoder, decoder, pose network. A mixture started from a
    baseline gets the baseline's one-channel disparity head copied into *both* mean channels, so the two
    components start as the trained baseline; its variance and alpha channels keep their initialisation. With a
    separate alpha decoder (``system.alpha_decoder=separate``) from a checkpoint without one, that decoder starts as
    a copy of the checkpoint's decoder up to its output heads, which keep their initialisation. Both checkpoints
    must use the same output parametrisation (depth range), or the copied head would mean other depths.

    Returns:
        counts of ``copied`` tensors, ``widened`` heads and ``kept`` (left at initialisation).

    Raises:
        CheckpointError: unreadable checkpoint, another encoder/decoder, another output range, or a mixture, here
            or in the checkpoint, whose components start apart (``model.init_spread`` above 1).
    """
    spread = getattr(system.method, "init_spread", 1.0)
    if spread != 1.0:
        raise CheckpointError(
            f"model.init_spread={spread} moves the components' starting depths, but init_from={path} copies trained "
            "depths into them: leave model.init_spread at 1 for a warm start"
        )
    checkpoint = read_checkpoint(path)
    source_method = checkpoint["mixdepth"]["config"].get("model", {})
    source_spread = source_method.get("init_spread", 1.0)
    if source_spread != 1.0:
        raise CheckpointError(
            f"{path} was trained with model.init_spread={source_spread}: its mean heads are offset per component, "
            "and a copy would start both components at other depths; warm-start from a baseline or a mixture with "
            "model.init_spread=1"
        )
    own_range = getattr(system.method, "output_range", None)
    if own_range is not None and source_method:
        from mixdepth.core.output_range import output_range

        # The methods' config keys -> output_range's arguments; keys the old config lacks keep output_range's
        # own defaults, as they did when that model was built.
        arguments = {
            "depth_range": "depth_range",
            "range_margin": "margin",
            "min_depth": "min_depth",
            "max_depth": "max_depth",
            "init_depth": "init_depth",
        }
        theirs = output_range(**{arg: source_method[key] for key, arg in arguments.items() if key in source_method})
        if theirs != own_range:
            raise CheckpointError(
                f"{path} was trained with output range {theirs}, this model uses {own_range}: set the same "
                "data.depth_range (or model.min_depth / max_depth / init_depth) as that run"
            )
    state = checkpoint["state_dict"]
    own = system.state_dict()
    counts = {"copied": 0, "widened": 0, "kept": 0}
    conflicts = []
    new_state = {}
    for key, value in own.items():
        theirs = state.get(key, _alpha_decoder_source(key, state))
        if theirs is None:
            counts["kept"] += 1
            continue
        if theirs.shape == value.shape:
            new_state[key] = theirs
            counts["copied"] += 1
        elif _HEAD_MARKER in key and theirs.shape[0] == 1 and theirs.shape[1:] == value.shape[1:] and len(value) >= 2:
            widened = value.clone()
            widened[0:2] = theirs.expand(2, *theirs.shape[1:])
            new_state[key] = widened
            counts["widened"] += 1
        else:
            conflicts.append(f"{key}: {tuple(theirs.shape)} vs {tuple(value.shape)}")
    if conflicts:
        raise CheckpointError(f"{path} does not fit this model (another encoder or decoder?): {conflicts[:5]}")
    if not counts["copied"]:
        raise CheckpointError(f"{path} shares no parameter with this model")
    system.load_state_dict(new_state, strict=False)
    return counts
