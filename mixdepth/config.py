"""Where the Hydra configs live, composition for tests and scripts, and checks Hydra cannot do itself."""

from __future__ import annotations

import os
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, open_dict

from mixdepth.core.distribution import parse_depth_range

__all__ = ["CONFIG_DIR", "DEFAULT_DEPTH_RANGE", "compose_config", "check_config", "resolve_depth_range"]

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
    if "depth_range" in data:
        resolve_depth_range(cfg)
    if "mode" in cfg and not cfg.mode.source_ids:
        raise ValueError("mode.source_ids must name at least one source frame")
