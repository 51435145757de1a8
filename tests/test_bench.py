"""The benchmark entry points run and refuse bad options (the timings themselves are never asserted)."""

from __future__ import annotations

import math

import pytest
import torch

from mixdepth.cli.bench import bench_loss
from mixdepth.cli.bench_step import WARMUP_CALLS, bench_step, timed_alternating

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


def test_alternating_timer_interleaves_the_sides_of_a_ratio():
    calls = []
    times = timed_alternating(
        {"baseline": lambda: calls.append("b"), "mixture": lambda: calls.append("m")}, 3, torch.device("cpu")
    )
    warmups = ["b"] * WARMUP_CALLS + ["m"] * WARMUP_CALLS
    assert calls == warmups + ["b", "m"] * 3  # the warm-ups, then three rounds in turn
    assert {name: len(values) for name, values in times.items()} == {"baseline": 3, "mixture": 3}


def test_loss_benchmark_reports_the_paired_ratio_round_by_round():
    result = bench_loss(1, 16, 24, 1, 2, 3, torch.device("cpu"))
    rounds = result["mixture_ratio_per_round"]
    assert len(rounds) == 3 and all(ratio > 0 for ratio in rounds)
    assert result["ratio"] == pytest.approx(result["mixture_s"] / result["baseline_s"])
    for name in ("mixture_recompute", "mixture_center", "baseline_scale", "mixture_scale"):
        assert result[f"{name}_s"] > 0
