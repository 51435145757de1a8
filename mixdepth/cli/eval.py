"""Evaluation task: ``mixdepth-eval ckpt_path=... [data=...]`` (Hydra app over ``conf/eval.yaml``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from mixdepth.checkpoint import inference_options, load_system
from mixdepth.config import CONFIG_DIR, refuse_unused_groups
from mixdepth.evaluation import evaluate_with_data_config, write_results

__all__ = ["run_eval", "main"]


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def run_eval(cfg: DictConfig) -> dict[str, Any]:
    """Rebuild the model from ``cfg.ckpt_path``, evaluate ``cfg.split`` of ``cfg.data`` and write
    ``metrics.json``, ``per_image.csv`` and ``eval_config.json`` under ``cfg.paths.output_dir``."""
    system, train_cfg = load_system(cfg.ckpt_path, inference=inference_options(cfg.get("inference")))
    trained = train_cfg["data"]
    with open_dict(cfg):
        cfg.data.height = cfg.input_height or trained["height"]
        cfg.data.width = cfg.input_width or trained["width"]
        # The data config refers to the training mode (its train split's frames); take the checkpoint's.
        cfg.mode = train_cfg["mode"]
    split = cfg.split
    if split not in ("val", "test"):
        raise ValueError(f"split must be 'val' or 'test', got {split!r}")
    node = cfg.data.datamodule.get(split)
    if node is None:
        raise ValueError(f"data config {cfg.data.get('name', '')!r} has no {split!r} split")
    dataset = instantiate(node)
    loader = torch.utils.data.DataLoader(dataset, batch_size=cfg.data.batch_size, num_workers=cfg.data.num_workers)
    median_scaling = cfg.median_scaling
    if median_scaling is None:
        median_scaling = bool(train_cfg["mode"]["median_scaling"])
    summary, rows = evaluate_with_data_config(system, loader, cfg.data, median_scaling, device=_device(cfg.device))
    output_dir = Path(cfg.paths.output_dir)
    if cfg.get("save_figures", 0) > 0:
        from mixdepth.report.figures import save_eval_figures

        save_eval_figures(
            system,
            loader,
            output_dir / "figures",
            cfg.save_figures,
            cfg.figures_row,
            cfg.save_ply,
            device=_device(cfg.device),
        )
    config = {"eval": OmegaConf.to_container(cfg, resolve=True), "train": train_cfg}
    paths = write_results(output_dir, summary, rows, config)
    print(f"\nmetrics: {paths['metrics']}")
    for key, value in summary.items():
        print(f"  {key:12s}  {value:.4f}" if isinstance(value, float) else f"  {key:12s}  {value}")
    return {"metrics": summary, "metrics_path": str(paths["metrics"]), "output_dir": str(output_dir)}


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="eval")
def main(cfg: DictConfig) -> None:
    """Console entry point."""
    refuse_unused_groups("mixdepth-eval", ("data",))
    run_eval(cfg)


if __name__ == "__main__":
    main()
