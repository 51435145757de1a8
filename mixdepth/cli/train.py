"""Training task: ``mixdepth-train`` / ``python -m mixdepth.cli.train`` (Hydra app over ``conf/train.yaml``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from mixdepth.checkpoint import warm_start
from mixdepth.cli.provenance import collect_provenance, record_provenance
from mixdepth.cli.run_dir import prepare_run_dir, rank
from mixdepth.config import CONFIG_DIR, check_config
from mixdepth.data.checks import preflight
from mixdepth.evaluation import evaluate_with_data_config, write_results

__all__ = ["train", "main"]


def _instantiate_dict(nodes: DictConfig | None) -> list[Any]:
    return [instantiate(node) for node in (nodes or {}).values() if node is not None]


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit a :class:`~mixdepth.system.DepthSystem` and (optionally) evaluate it on the test split.

    Everything is written under ``cfg.paths.output_dir``: ``checkpoints/{best,last}.ckpt``, ``tensorboard/``,
    ``metrics.json``, ``config.yaml`` and ``provenance.json`` (code version, packages, machine:
    ``mixdepth.cli.provenance``; a resume appends to it). Returns the test metrics (empty when not evaluated)
    and the artifact paths. A directory that holds another run's checkpoints is refused (``mixdepth.cli.run_dir``);
    the first sample of every split is checked before the first step (``mixdepth.data.checks.preflight``).
    """
    check_config(cfg)
    if cfg.data.get("ground_truth", True) is False:
        _without_ground_truth(cfg)
    ckpt_path = prepare_run_dir(cfg)
    L.seed_everything(cfg.seed, workers=True)
    output_dir = Path(cfg.paths.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    provenance = collect_provenance()
    if rank() == 0:
        OmegaConf.save(cfg, output_dir / "config.yaml", resolve=True)
        record_provenance(output_dir, provenance)

    datamodule = instantiate(cfg.data.datamodule)
    monitor = (cfg.get("callbacks") or {}).get("model_checkpoint", {}) or {}
    preflight(
        datamodule,
        (cfg.data.height, cfg.data.width),
        needs_val_depth=bool(monitor.get("monitor")),
        needs_test_depth=bool(cfg.get("test_after_fit")),
    )
    system = instantiate(cfg.system)
    system.run_config = OmegaConf.to_container(cfg, resolve=True)
    system.run_provenance = provenance
    if cfg.get("init_from"):
        if ckpt_path:
            raise ValueError("init_from starts a new run from trained weights and ckpt_path resumes one: set only one")
        counts = warm_start(system, cfg.init_from)
        print(f"warm start from {cfg.init_from}: {counts}")
    callbacks = _instantiate_dict(cfg.get("callbacks"))
    loggers = _instantiate_dict(cfg.get("logger"))
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    trainer.fit(system, datamodule=datamodule, ckpt_path=ckpt_path)
    if not trainer.is_global_zero:
        return {"output_dir": str(output_dir), "metrics": {}}  # rank 0 alone tests and writes metrics.json

    result: dict[str, Any] = {"output_dir": str(output_dir), "metrics": {}}
    checkpoint_dir = output_dir / "checkpoints"
    if (checkpoint_dir / "last.ckpt").exists():
        result["last_ckpt"] = str(checkpoint_dir / "last.ckpt")
    best = getattr(trainer.checkpoint_callback, "best_model_path", "") if trainer.checkpoint_callback else ""
    if best:
        result["best_ckpt"] = best
    if cfg.get("test_after_fit") and not cfg.trainer.get("fast_dev_run"):
        if best:
            state = torch.load(best, map_location="cpu", weights_only=False)["state_dict"]
            system.load_state_dict(state)
        datamodule.setup("test")
        loader = datamodule.eval_loader(datamodule.test_set)
        summary, rows = evaluate_with_data_config(system, loader, cfg.data, cfg.mode.median_scaling)
        paths = write_results(output_dir, summary, rows)
        result["metrics"] = summary
        result["metrics_path"] = str(paths["metrics"])
    _print_summary(result)
    return result


def _without_ground_truth(cfg: DictConfig) -> None:
    """Data without ground truth (``data.ground_truth=false``, e.g. ``data=folder_nogt``): nothing to validate,
    monitor or test, so no best checkpoint and no test after fitting."""
    with open_dict(cfg):
        if cfg.get("callbacks") and cfg.callbacks.get("model_checkpoint") is not None:
            cfg.callbacks.model_checkpoint = None
        cfg.test_after_fit = False
    print("data without ground truth: no validation, no best.ckpt (last.ckpt only), no test after fitting")


def _print_summary(result: dict[str, Any]) -> None:
    out = result["output_dir"]
    print(f"\nrun directory: {out}")
    print(f"  TensorBoard:  tensorboard --logdir {Path(out) / 'tensorboard'}")
    for key in ("last_ckpt", "best_ckpt", "metrics_path"):
        if key in result:
            print(f"  {key:12s}  {result[key]}")
    for key, value in result["metrics"].items():
        print(f"  {key:12s}  {value:.4f}" if isinstance(value, float) else f"  {key:12s}  {value}")


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> None:
    """Console entry point."""
    torch.set_float32_matmul_precision("high")
    train(cfg)


if __name__ == "__main__":
    main()
