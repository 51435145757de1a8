"""Run directories of ``mixdepth-train``: never overwritten, resumed on request (``ckpt_path=last``), and a resume
that would change the model or its optimisation refused.

- A run directory holding checkpoints is refused, naming it, unless the command resumes a checkpoint of that very
  directory or sets ``overwrite=true`` (which removes its checkpoints, TensorBoard logs and metrics first).
- ``ckpt_path=last`` is the newest ``last.ckpt`` of the run directory given (``hydra.run.dir=...``), else of the
  newest run under ``<paths.log_dir>/<task_name>/`` (single runs and sweeps); training then continues in that run's
  directory. A SLURM job that was requeued (``SLURM_RESTART_COUNT`` > 0) resumes its own ``last.ckpt`` by itself.
- The configuration saved in the checkpoint is compared with the new one: changed keys outside
  :data:`MAY_CHANGE_ON_RESUME` are refused, with their old and new values.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

from mixdepth.checkpoint import read_checkpoint

__all__ = [
    "RunDirError",
    "MAY_CHANGE_ON_RESUME",
    "find_last_checkpoint",
    "prepare_run_dir",
    "changed_keys",
    "new_setting_lines",
    "rank",
]

# Keys (or key prefixes, ending in ".") a resumed run may change: where things are written, how long to train,
# logging and hardware; not the model, the data or the optimisation.
MAY_CHANGE_ON_RESUME = (
    "paths.",
    "ckpt_path",
    "overwrite",
    "resume_accept_new_keys",
    "init_from",
    "test_after_fit",
    "task_name",
    "trainer.",
    "callbacks.",
    "logger.",
    "data.num_workers",
    "data.datamodule.num_workers",
    "data.root",
    "data.data_dir",
)
_RUN_OUTPUTS = ("checkpoints", "tensorboard", "metrics.json", "per_image.csv", "config.yaml", "provenance.json")


class RunDirError(RuntimeError):
    """A run directory that would be overwritten, or a resume that cannot be done as asked."""


def rank() -> int:
    """This process's global rank from the launcher's environment (0 outside data-parallel runs)."""
    for key in ("RANK", "LOCAL_RANK", "SLURM_PROCID"):
        if os.environ.get(key, "").isdigit():
            return int(os.environ[key])
    return 0


def find_last_checkpoint(output_dir: Path, runs_root: Path) -> Path | None:
    """``output_dir/checkpoints/last.ckpt`` if it exists, else the newest ``last.ckpt`` under ``runs_root``."""
    own = output_dir / "checkpoints" / "last.ckpt"
    if own.is_file():
        return own
    if not runs_root.is_dir():
        return None
    found = [p for p in runs_root.glob("**/checkpoints/last.ckpt") if p.is_file()]
    return max(found, key=lambda p: p.stat().st_mtime) if found else None


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for key, value in node.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out or {prefix[:-1]: {}}
    return {prefix[:-1]: node}


def _may_change(key: str) -> bool:
    return any(key.startswith(p) if p.endswith(".") else key == p for p in MAY_CHANGE_ON_RESUME)


ABSENT = "<absent>"


def changed_keys(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """``key: old -> new`` for every leaf that differs between two resolved configs and may not change."""
    before, after = _flatten(old), _flatten(new)
    lines = []
    for key in sorted(set(before) | set(after)):
        if _may_change(key):
            continue
        a, b = before.get(key, ABSENT), after.get(key, ABSENT)
        if a != b and not (isinstance(a, (int, float)) and isinstance(b, (int, float)) and float(a) == float(b)):
            lines.append(f"{key}: {a!r} -> {b!r}")
    return lines


def new_setting_lines(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The lines of :func:`changed_keys` for settings that ``old`` does not have at all (added after it)."""
    before, after = _flatten(old), _flatten(new)
    return [f"{key}: {ABSENT!r} -> {after[key]!r}" for key in sorted(set(after) - set(before)) if not _may_change(key)]


def _set_output_dir(cfg: DictConfig, run_dir: Path) -> None:
    with open_dict(cfg):
        cfg.paths.output_dir = str(run_dir)


def prepare_run_dir(cfg: DictConfig) -> str | None:
    """Check (and, with ``overwrite=true``, clear) the run directory; return the checkpoint to resume, or None.

    May move ``cfg.paths.output_dir`` to the directory of the run that ``ckpt_path=last`` resumes.

    Raises:
        RunDirError: the directory holds another run's checkpoints, ``ckpt_path=last`` finds nothing, or the
            resumed checkpoint was trained with other settings.
    """
    output_dir = Path(cfg.paths.output_dir)
    ckpt = cfg.get("ckpt_path")
    if ckpt is not None:
        ckpt = str(ckpt)
    runs_root = Path(str(cfg.paths.log_dir)) / str(cfg.get("task_name", "train"))
    requeued = os.environ.get("SLURM_RESTART_COUNT", "0") not in ("", "0")
    if ckpt == "last" or (ckpt is None and requeued and (output_dir / "checkpoints" / "last.ckpt").is_file()):
        found = find_last_checkpoint(output_dir, runs_root)
        if found is None:
            raise RunDirError(
                f"ckpt_path=last: no checkpoints/last.ckpt in {output_dir} nor in any run under {runs_root}"
            )
        run_dir = found.parent.parent
        if run_dir.resolve() != output_dir.resolve():
            print(f"ckpt_path=last: continuing run {run_dir} (the new directory {output_dir} stays empty)")
            _set_output_dir(cfg, run_dir)
            output_dir = run_dir
        if requeued and ckpt is None:  # Lightning's own pre-emption checkpoint, where newer
            hpc = sorted(run_dir.glob("hpc_ckpt_*.ckpt"), key=lambda p: p.stat().st_mtime)
            if hpc and hpc[-1].stat().st_mtime > found.stat().st_mtime:
                found = hpc[-1]
        print(f"resuming from {found}")
        ckpt = str(found)
    checkpoints = output_dir / "checkpoints"
    existing = sorted(p.name for p in checkpoints.glob("*.ckpt")) if checkpoints.is_dir() else []
    resumes_here = ckpt is not None and Path(ckpt).resolve().parent == checkpoints.resolve()
    if existing and not resumes_here and rank() == 0:
        if not cfg.get("overwrite", False):
            raise RunDirError(
                f"run directory {output_dir} already holds checkpoints ({', '.join(existing)}): resume it with "
                f"ckpt_path=last hydra.run.dir={output_dir}, choose another hydra.run.dir, or set overwrite=true "
                "to replace that run"
            )
        print(f"overwrite=true: removing the earlier run's outputs in {output_dir}")
        for name in _RUN_OUTPUTS:
            target = output_dir / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
    if ckpt is not None:
        check_resume_config(ckpt, cfg)
    return ckpt


def check_resume_config(ckpt: str, cfg: DictConfig) -> None:
    """Refuse a resume whose model, data or optimisation settings differ from the checkpoint's, naming the keys."""
    if ckpt == "hpc" or not Path(ckpt).is_file():
        return  # Lightning's own names and errors
    saved = read_checkpoint(ckpt)["mixdepth"]["config"]
    current = OmegaConf.to_container(cfg, resolve=True)
    accept_new = bool(cfg.get("resume_accept_new_keys", False))
    added = new_setting_lines(saved, current)
    changes = changed_keys(saved, current)
    if accept_new:
        changes = [line for line in changes if line not in added]
    if changes:
        hint = ""
        if added and not accept_new:
            hint = (
                f" {len(added)} of these settings did not exist when the checkpoint was written ({ABSENT}): "
                "its training ran with the behaviour of that version, which may differ from today's value. To go "
                "on with today's values for them, add resume_accept_new_keys=true."
            )
        raise RunDirError(
            f"resuming {ckpt} with other settings than it was trained with, which the checkpoint's optimiser "
            f"and schedule state would silently override or contradict: {'; '.join(changes[:10])}"
            + (f" (and {len(changes) - 10} more)" if len(changes) > 10 else "")
            + ". Resume with the original values, or start a new run from these weights with init_from=."
            + hint
        )
    if accept_new and added:
        print(f"resume_accept_new_keys=true: settings the checkpoint predates go on with today's values: "
              f"{'; '.join(added)}")  # fmt: skip
