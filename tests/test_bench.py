"""The benchmark entry points run and refuse bad options (the timings themselves are never asserted)."""

from __future__ import annotations

import math

import pytest
import torch

from mixdepth.cli.bench_step import bench_step

pytestmark = pytest.mark.usefixtures("single_thread")


@pytest.mark.parametrize(("mode", "precision"), [("MS", "bf16-mixed"), ("S", "32")])
def test_training_step_benchmark_runs_every_mode_and_precision(mode, precision):
    result = bench_step("convnext_atto", "md2", 1, 64, 64, 1, torch.device("cpu"), mode, precision)
    for name in ("baseline", "mixture"):
        assert result[f"{name}_s"] > 0 and math.isfinite(result[f"{name}_s"])
        # images per second and the projected paper run follow from the step time
        assert result[f"{name}_images_per_s"] == pytest.approx(1 / result[f"{name}_s"])
        assert result[f"{name}_paper_run_hours"] == pytest.approx(30 * 39_810 * result[f"{name}_s"] / 3600)
    assert result["ratio"] == pytest.approx(result["mixture_s"] / result["baseline_s"])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"mode": "X"}, "mode"), ({"precision": "fp8"}, "precision"), ({"compile_mode": "yes"}, "compile")],
)
def test_training_step_benchmark_rejects_bad_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        bench_step("convnext_atto", "md2", 1, 64, 64, 1, torch.device("cpu"), **kwargs)
