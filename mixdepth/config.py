"""Where the Hydra configs live, composition for tests and scripts, and checks Hydra cannot do itself."""

from __future__ import annotations

import os
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf, open_dict

from mixdepth.core.output_range import parse_depth_range

__all__ = [
    "CONFIG_DIR",
    "DEFAULT_DEPTH_RANGE",
    "ConfigValueError",
    "compose_config",
    "check_config",
    "check_types",
    "refuse_unused_groups",
    "resolve_depth_range",
]


def _config_dir() -> Path:
    """``$MIXDEPTH_CONFIG_DIR``; else the ``conf/`` tree a wheel installs inside the package (``mixdepth/conf``);
    else the repository's top-level ``conf/`` (a source checkout or an editable install)."""
    if os.environ.get("MIXDEPTH_CONFIG_DIR"):
        return Path(os.environ["MIXDEPTH_CONFIG_DIR"])
    installed = Path(str(resources.files("mixdepth") / "conf"))
    if (installed / "train.yaml").is_file():
        return installed
    return Path(__file__).resolve().parent.parent / "conf"


CONFIG_DIR = _config_dir()
# The output stride of every encoder (its deepest feature is 1/32 of the input); the decoders' reflection padding
# needs that feature to be at least 2 x 2.
ENCODER_STRIDE = 32


class ConfigValueError(ValueError):
    """A configuration value of the wrong type or out of range (the message names the key)."""


def compose_config(
    config_name: str = "train", overrides: list[str] | None = None, output_dir: str | Path | None = None
) -> DictConfig:
    """Compose a config as the command line would (without a Hydra run), e.g. for tests and notebooks.

    ``output_dir`` replaces ``paths.output_dir`` (which otherwise refers to the Hydra run directory).
    """
    if not (CONFIG_DIR / f"{config_name}.yaml").is_file():
        raise FileNotFoundError(f"no config {config_name}.yaml in {CONFIG_DIR} (set MIXDEPTH_CONFIG_DIR?)")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=list(overrides or []))
    if output_dir is not None:
        with open_dict(cfg):
            cfg.paths.output_dir = str(output_dir)
    return cfg


# The documented default for data that declares no range (own videos without depth_range in calib.yaml): outdoor
# driving scenes, as KITTI.
DEFAULT_DEPTH_RANGE = (1.0, 80.0)


def resolve_depth_range(cfg: DictConfig) -> tuple[float, float]:
    """Fill ``data.depth_range`` when the data config leaves it ``null`` and return it.

    Order: ``data.depth_range`` given on the command line or in the data config, then the ``depth_range`` of
    ``<data.root>/calib.yaml`` (folder data), then :data:`DEFAULT_DEPTH_RANGE` with a note saying so. The models'
    output parametrisation interpolates ``${data.depth_range}``, so both follow the value set here.
    """
    data = cfg.data
    value = data.get("depth_range")
    if value is None:
        calib = Path(str(data.get("root", ""))) / "calib.yaml" if data.get("root") else None
        if calib is not None and calib.is_file():
            from mixdepth.data.calibration import read_folder_calibration

            value = read_folder_calibration(calib).depth_range
            if value is not None:
                print(f"depth range {list(value)} m from {calib}")
        if value is None:
            value = DEFAULT_DEPTH_RANGE
            print(
                f"data.depth_range is not set (nor depth_range in calib.yaml): using {list(value)} m; set "
                "data.depth_range=[min,max] or depth_range in calib.yaml for near or indoor scenes (docs/datasets.md)"
            )
        with open_dict(cfg):
            data.depth_range = [float(v) for v in value]
    return parse_depth_range(data.depth_range, "data.depth_range")


def check_config(cfg: DictConfig) -> None:
    """Reject values that would otherwise fail deep inside training, naming the key: types against the presets
    (:func:`check_types`), then ranges."""
    check_types(cfg)
    data = cfg.data
    for key in ("height", "width"):
        value = data.get(key)
        integer = isinstance(value, int) and not isinstance(value, bool)
        if not integer or value < 2 * ENCODER_STRIDE or value % ENCODER_STRIDE:
            raise ConfigValueError(
                f"data.{key} must be a multiple of {ENCODER_STRIDE} (the encoder stride) and at least "
                f"{2 * ENCODER_STRIDE}, got {value!r}"
            )
    for key in ("batch_size",):
        if not isinstance(data.get(key), int) or data.get(key) <= 0:
            raise ValueError(f"data.{key} must be a positive integer, got {data.get(key)!r}")
    if not isinstance(data.get("num_workers"), int) or data.num_workers < 0:
        raise ValueError(f"data.num_workers must be a non-negative integer, got {data.get('num_workers')!r}")
    if "depth_range" in data:
        resolve_depth_range(cfg)
    if "mode" in cfg and not cfg.mode.source_ids:
        raise ValueError("mode.source_ids must name at least one source frame")
    method = cfg.get("recipe_method")
    if method is not None and "model" in cfg and cfg.model.get("_target_") != method:
        # A recipe sets options that only its own method takes; another model would fail on an unknown argument.
        raise ConfigValueError(
            f"the recipe (conf/recipe/) is for {method}, but model is {cfg.model.get('_target_')}: drop the "
            "model= override (the recipe chooses the model) or the recipe"
        )


# Keys whose presets show only one kind of the values they take (system.oracle_pose: false, true or a part name).
_DECLARED_KINDS: dict[str, frozenset[str]] = {"system.oracle_pose": frozenset({"bool", "str"})}

# key -> (test, what it must be); checked when the key is present.
_RANGES: dict[str, tuple[Any, str]] = {
    "seed": (lambda v: isinstance(v, int) and v >= 0, "a non-negative integer"),
    "optimizer.lr": (lambda v: _number(v) and v > 0, "a positive number"),
    "optimizer.weight_decay": (lambda v: _number(v) and v >= 0, "a non-negative number"),
    "scheduler.step_size": (lambda v: isinstance(v, int) and v > 0, "a positive integer"),
    "scheduler.gamma": (lambda v: _number(v) and v > 0, "a positive number"),
    "model.alpha_weight": (lambda v: _number(v) and v >= 0, "a non-negative number"),
    "model.smoothness_weight": (lambda v: _number(v) and v >= 0, "a non-negative number"),
    "trainer.max_epochs": (lambda v: v is None or (isinstance(v, int) and v >= -1), "an integer >= -1 or null"),
    "trainer.max_steps": (lambda v: isinstance(v, int) and v >= -1, "an integer >= -1 (-1: no limit)"),
    "trainer.accumulate_grad_batches": (lambda v: isinstance(v, int) and v >= 1, "a positive integer"),
    "callbacks.step_checkpoint.every_n_train_steps": (
        lambda v: v is None or (isinstance(v, int) and v >= 0),
        "a non-negative integer or null",
    ),
}


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if _number(value):
        return "number"
    if isinstance(value, (list, tuple)):
        return "list"
    return "str" if isinstance(value, str) else "other"


def _leaves(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for key, value in node.items():
            if key != "defaults":
                out.update(_leaves(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}


@lru_cache(maxsize=4)
def _preset_kinds(config_dir: str) -> dict[str, frozenset[str]]:
    """Per dotted key, the kinds of value (number, bool, str, list) the shipped presets give it (None: no
    information; interpolations are skipped)."""
    kinds: dict[str, set[str]] = {}
    root = Path(config_dir)
    for path in sorted(root.rglob("*.yaml")):
        group = path.parent.relative_to(root).as_posix()
        if group.startswith("hydra"):
            continue
        text = path.read_text()
        prefix = "" if group == "." or "@package _global_" in text else group.replace("/", ".") + "."
        node = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
        for key, value in _leaves(node).items():
            if value is None or (isinstance(value, str) and "${" in value):
                continue
            kinds.setdefault(prefix + key, set()).add(_kind(value))
    return {key: frozenset(value) for key, value in kinds.items()} | _DECLARED_KINDS


def check_types(cfg: DictConfig) -> None:
    """Refuse values whose type no preset uses for that key (``optimizer.lr=abc``: a word where every preset has
    a number) and values out of range (:data:`_RANGES`), naming the key and the value.

    Raises:
        ConfigValueError: the first offending keys.
    """
    container = OmegaConf.to_container(cfg, resolve=False)
    container.pop("hydra", None)
    kinds = _preset_kinds(str(CONFIG_DIR))
    problems = []
    for key, raw in _leaves(container).items():
        value = OmegaConf.select(cfg, key, throw_on_missing=False) if isinstance(raw, str) and "${" in raw else raw
        expected = kinds.get(key)
        if value is None or not expected or isinstance(value, (dict, DictConfig)):
            continue
        kind = _kind(value)
        if kind not in expected and "str" not in expected and not (kind == "number" and "bool" in expected):
            problems.append(f"{key}={value!r} must be a {' or '.join(sorted(expected))}")
    for key, (test, what) in _RANGES.items():
        value = OmegaConf.select(cfg, key, default="<absent>", throw_on_missing=False)
        reported = any(line.startswith(f"{key}=") for line in problems)
        if value != "<absent>" and not reported and not test(value):
            problems.append(f"{key}={value!r} must be {what}")
    if problems:
        raise ConfigValueError("invalid configuration: " + "; ".join(problems))


def refuse_unused_groups(app: str, used: tuple[str, ...]) -> None:
    """In a Hydra app, refuse command-line overrides that select a config group the app ignores (``+encoder=x``
    for ``mixdepth-eval``, which rebuilds the model from its checkpoint) or add top-level keys it never reads.

    Raises:
        ConfigValueError: naming the override.
    """
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return
    groups = {p.name for p in CONFIG_DIR.iterdir() if p.is_dir()} - {"hydra", "paths", *used}
    for override in HydraConfig.get().overrides.task:
        key = override.split("=", 1)[0].lstrip("+~")
        top = key.split("@")[0].split("/")[0].split(".")[0]
        if top in groups:
            raise ConfigValueError(
                f"{app} does not use the config group or key {top!r} ({override}): the model comes from the "
                "checkpoint; remove the override"
            )
        if override.startswith("+") and "." not in key and "/" not in key:
            raise ConfigValueError(f"{app} has no setting {key!r} ({override}); it would be ignored")
