"""Slow end-to-end checks: a SIGKILLed run resumed from its step checkpoint ends with the weights of an
uninterrupted one; 2-process DDP (gloo, CPU) equals one process with the global batch."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

REPO = Path(__file__).resolve().parent.parent
SMALL = ["encoder=convnext_atto", "data.height=64", "data.width=96", "data.num_workers=0", "test_after_fit=false",
         "data.train_samples=16", "data.val_samples=4", "trainer.log_every_n_steps=1"]  # fmt: skip


def _command(run_dir: Path, *overrides: str) -> list[str]:
    return [sys.executable, "-m", "mixdepth.cli.train", *SMALL, *overrides, f"hydra.run.dir={run_dir}"]


def _env() -> dict[str, str]:
    path = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _run(command: list[str], cwd: Path) -> None:
    done = subprocess.run(command, capture_output=True, text=True, timeout=900, cwd=cwd, env=_env())
    assert done.returncode == 0, done.stderr[-3000:]


def _weights(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)["state_dict"]


def _assert_same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], atol: float) -> None:
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], atol=atol, rtol=0, msg=lambda m, k=key: f"{k}: {m}")


@pytest.mark.slow
def test_a_killed_and_resumed_run_ends_with_the_uninterrupted_weights(tmp_path):
    # Mode M: augmentations, shuffled order and the automasking noise all draw random numbers.
    overrides = ["mode=M", "data.batch_size=2", "trainer.max_epochs=2", "trainer.limit_train_batches=5",
                 "trainer.limit_val_batches=1", "callbacks.step_checkpoint.every_n_train_steps=2"]  # fmt: skip
    _run(_command(tmp_path / "whole", *overrides), tmp_path)
    killed = tmp_path / "killed"
    process = subprocess.Popen(_command(killed, *overrides), cwd=tmp_path, env=_env(),
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    last = killed / "checkpoints" / "last.ckpt"
    deadline = time.time() + 600
    while not last.is_file() and process.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    size = -1
    while last.is_file() and last.stat().st_size != size:  # let the first step checkpoint be written completely
        size = last.stat().st_size
        time.sleep(0.2)
    assert process.poll() is None, "the run ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    step = torch.load(last, map_location="cpu", weights_only=False)["global_step"]
    assert 0 < step < 10
    _run(_command(killed, *overrides, "ckpt_path=last"), tmp_path)
    assert torch.load(last, map_location="cpu", weights_only=False)["global_step"] == 10
    _assert_same_weights(_weights(tmp_path / "whole"), _weights(killed), atol=1e-6)


def _scalars(run_dir: Path, tag: str) -> list[float]:
    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    return [event.value for event in events.Scalars(tag)]


def _best_score(run_dir: Path) -> float:
    checkpoint = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    scores = [s["best_model_score"] for k, s in checkpoint["callbacks"].items() if "val/AbsRel" in k]
    return float(scores[0])


@pytest.mark.slow
def test_two_process_ddp_equals_one_process_with_the_global_batch(tmp_path):
    # SGD: Adam divides by the root of the squared gradients, which turns float-rounding differences in gradients
    # near zero into differences of a whole learning rate; SGD keeps them at rounding size.
    common = ["mode=S", "trainer.max_epochs=1", "trainer.limit_train_batches=3", "+data.datamodule.shuffle=false",
              "optimizer._target_=torch.optim.SGD", "optimizer.lr=0.05"]  # fmt: skip
    _run(_command(tmp_path / "single", *common, "data.batch_size=2"), tmp_path)
    ddp = ["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2", "trainer.sync_batchnorm=false",
           "trainer.deterministic=false", "data.batch_size=1"]  # fmt: skip
    _run(_command(tmp_path / "ddp", *common, *ddp), tmp_path)
    single, parallel = _scalars(tmp_path / "single", "train/loss"), _scalars(tmp_path / "ddp", "train/loss")
    assert len(single) == len(parallel) == 3
    assert parallel == pytest.approx(single, abs=1e-5)
    _assert_same_weights(_weights(tmp_path / "single"), _weights(tmp_path / "ddp"), atol=1e-5)
    # best.ckpt is chosen on the whole validation set: rank 0 alone would see half of it. The tolerance is float32
    # summation in another order (1e-6 relative was seen), far below what half the set would change.
    assert _best_score(tmp_path / "ddp") == pytest.approx(_best_score(tmp_path / "single"), rel=1e-5)
    single_val, parallel_val = _scalars(tmp_path / "single", "val/AbsRel"), _scalars(tmp_path / "ddp", "val/AbsRel")
    assert len(parallel_val) == 1 and parallel_val == pytest.approx(single_val, rel=1e-5)
