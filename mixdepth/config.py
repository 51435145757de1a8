"""Where the Hydra configs live, composition for tests and scripts, and checks Hydra cannot do itself."""

from __future__ import annotations

import os
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, open_dict

__all__ = ["CONFIG_DIR", "compose_config", "check_config"]

CONFIG_DIR = Path(os.environ.get("MIXDEPTH_CONFIG_DIR", Path(__file__).resolve().parent.parent / "conf"))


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


def check_config(cfg: DictConfig) -> None:
    """Reject values that would otherwise fail deep inside training, naming the key."""
    data = cfg.data
    for key in ("height", "width"):
        value = data.get(key)
        if not isinstance(value, int) or value <= 0 or value % 32:
            raise ValueError(f"data.{key} must be a positive multiple of 32 (encoder stride), got {value!r}")
    for key in ("batch_size",):
        if not isinstance(data.get(key), int) or data.get(key) <= 0:
            raise ValueError(f"data.{key} must be a positive integer, got {data.get(key)!r}")
    if not isinstance(data.get("num_workers"), int) or data.num_workers < 0:
        raise ValueError(f"data.num_workers must be a non-negative integer, got {data.get('num_workers')!r}")
    if "mode" in cfg and not cfg.mode.source_ids:
        raise ValueError("mode.source_ids must name at least one source frame")
