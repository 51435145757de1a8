"""The runs a table is computed from: every evaluated run under a directory, classified by model, decoder, training
mode, variance variant, encoder and evaluation dataset (see :mod:`mixdepth.report.tables`)."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from mixdepth.report.tables.spec import MODES

__all__ = ["RunRecord", "dataset_name", "classify_config", "find_runs"]


@dataclass(frozen=True)
class RunRecord:
    """One evaluated run and what it is: ``model`` ``"mixture"``/``"baseline"``, ``decoder`` ``"md2"``/
    ``"hrdepth"``, ``mode`` ``"M"``/``"S"``/``"MS"``, ``variance`` (mixture only), evaluation ``dataset``."""

    path: Path
    model: str
    decoder: str
    mode: str
    variance: str | None
    encoder: str
    dataset: str
    metrics: dict[str, float]
    config: dict[str, Any]


def _suffix_of_target(node: Any, what: str) -> str:
    target = node.get("_target_") if isinstance(node, dict) else None
    if not isinstance(target, str):
        raise ValueError(f"config has no {what}._target_")
    return target.rsplit(".", 1)[-1]


def dataset_name(data: dict[str, Any]) -> str:
    """Short name of the data config ``data``: its ``name`` key, else the class of its test (or val/train) dataset
    without the ``Dataset`` suffix, lower-cased (``SyntheticDataset`` -> ``synthetic``, ``VKITTI2Dataset`` ->
    ``vkitti2``)."""
    if not isinstance(data, dict):
        raise TypeError(f"data must be a dict, got {type(data).__name__}")
    if isinstance(data.get("name"), str) and data["name"]:
        return data["name"].lower()
    datamodule = data.get("datamodule") or {}
    for split in ("test", "val", "train"):
        node = datamodule.get(split)
        if isinstance(node, dict) and isinstance(node.get("_target_"), str):
            name = node["_target_"].rsplit(".", 1)[-1]
            name = name[: -len("Dataset")] if name.endswith("Dataset") and len(name) > 7 else name
            return name.lower()
    return "unknown"


def classify_config(train_config: dict[str, Any]) -> dict[str, str | None]:
    """``model``, ``decoder``, ``mode``, ``variance`` and ``encoder`` of a resolved training config."""
    model_cls = _suffix_of_target(train_config.get("model"), "model")
    models = {"MixtureMethod": "mixture", "BaselineMethod": "baseline"}
    if model_cls not in models:
        raise ValueError(f"model._target_ {model_cls!r} is neither MixtureMethod nor BaselineMethod")
    decoder_cls = _suffix_of_target(train_config.get("decoder"), "decoder")
    decoders = {"MD2Decoder": "md2", "HRDepthDecoder": "hrdepth"}
    if decoder_cls not in decoders:
        raise ValueError(f"decoder._target_ {decoder_cls!r} is neither MD2Decoder nor HRDepthDecoder")
    mode = (train_config.get("mode") or {}).get("name")
    if mode not in MODES:
        raise ValueError(f"mode.name must be one of {MODES}, got {mode!r}")
    variance = None
    if models[model_cls] == "mixture":
        node = train_config["model"].get("variance") or train_config.get("variance") or {}
        variance = node.get("variant", "per_pixel")
    encoder = (train_config.get("encoder") or {}).get("name", "unknown")
    return {"model": models[model_cls], "decoder": decoders[decoder_cls], "mode": mode, "variance": variance,
            "encoder": encoder}  # fmt: skip


def _read_run(directory: Path) -> RunRecord:
    metrics = json.loads((directory / "metrics.json").read_text())
    if (directory / "config.yaml").is_file():
        train_config = OmegaConf.to_container(OmegaConf.load(directory / "config.yaml"), resolve=True)
        eval_data = train_config.get("data") or {}
    else:
        both = json.loads((directory / "eval_config.json").read_text())
        train_config, eval_data = both["train"], both["eval"].get("data") or {}
    kinds = classify_config(train_config)
    values = {k: float(v) for k, v in metrics.items() if isinstance(v, (int, float)) and k != "num_images"}
    return RunRecord(path=directory, dataset=dataset_name(eval_data), metrics=values, config=train_config, **kinds)


def find_runs(root: str | Path, warn: bool = True) -> list[RunRecord]:
    """Every run under ``root`` (itself a run, a folder of runs or a multirun folder), searched recursively.

    Directories whose config cannot be classified are skipped with a warning on stderr naming them.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"runs directory not found: {root}")
    runs = []
    for metrics_path in sorted(root.rglob("metrics.json")):
        directory = metrics_path.parent
        if not ((directory / "config.yaml").is_file() or (directory / "eval_config.json").is_file()):
            continue
        try:
            runs.append(_read_run(directory))
        except (ValueError, KeyError, TypeError, json.JSONDecodeError) as error:
            if warn:
                print(f"warning: skipping {directory}: {error}", file=sys.stderr)
    return runs
