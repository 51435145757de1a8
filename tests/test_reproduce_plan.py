"""The synthetic reproduction's plan and checks (mixdepth.cli.reproduce_plan), without training: which runs it
plans, how warm rows are named and started, the stability and learning checks, the refusal to reuse a run trained
otherwise, and the constant-prediction level."""

from __future__ import annotations

import os

import pytest
import torch
from omegaconf import OmegaConf

from mixdepth.cli.reproduce_plan import (
    PlannedRun,
    check_reusable,
    comparisons,
    plan_runs,
    stability,
    target_checks,
    training_checks,
)
from mixdepth.evaluation import constant_prediction_summary


def test_constant_prediction_level_hand_worked():
    # image 0: valid 2, 4, 8 (100 is beyond max_depth, 0 is invalid) -> median 4 -> |4-2|/2, 0, |4-8|/8
    # image 1: valid 5, 5, 10 -> median 5 -> 0, 0, 0.5
    gt = torch.tensor([[[[2.0, 4.0, 8.0, 100.0]]], [[[5.0, 0.0, 5.0, 10.0]]]])
    image, K = torch.rand(2, 3, 1, 4), torch.eye(3).repeat(2, 1, 1)
    batch = {"inputs": {"0": image}, "K": K, "depth_gt": gt, "index": torch.tensor([0, 1])}
    # a stand-in for an unreadable image: counted once
    repeated = {"inputs": {"0": image[:1]}, "K": K[:1], "depth_gt": gt[:1], "index": torch.tensor([0])}
    summary = constant_prediction_summary([batch, repeated], min_depth=1e-3, max_depth=80.0)
    assert summary["num_images"] == 2
    assert summary["AbsRel"] == pytest.approx(100.0 * ((1.0 + 0.0 + 0.5) / 3 + 0.5 / 3) / 2)
    assert summary["Delta1"] == pytest.approx((1 / 3 + 2 / 3) / 2)  # only the median pixels are within 1.25


def test_constant_prediction_level_needs_ground_truth():
    with pytest.raises(KeyError, match="depth_gt"):
        constant_prediction_summary([{"index": torch.tensor([0])}])
    with pytest.raises(ValueError, match="empty"):
        constant_prediction_summary([])


def test_stability_is_worst_after_best_over_best():
    assert stability([50.0, 30.0, 33.0, 31.0]) == pytest.approx(1.1)
    assert stability([50.0, 40.0, 30.0]) == 1.0  # still improving
    assert stability([20.0, 71.0, 30.0]) == pytest.approx(71.0 / 20.0)  # the divergence after an early best
    with pytest.raises(ValueError, match="no validation"):
        stability([])


def test_plan_searches_the_yaw_in_mode_m_and_warm_starts_from_the_trained_baseline():
    plan = plan_runs(["M", "S"], "S", warm_modes=["M"])
    by_name = {run.name: run for run in plan}
    assert list(by_name)[:4] == ["baseline_M", "mixture_M", "baseline_S", "mixture_S"]
    assert "system.yaw_search=true" in by_name["baseline_M"].overrides
    assert "system.yaw_search=true" in by_name["mixture_M"].overrides
    assert not any("yaw_search" in o for o in by_name["mixture_S"].overrides + by_name["mixture_S_const1"].overrides)
    warm = [run for run in plan if run.warm_from]
    assert [run.name for run in warm] == ["baseline_M_warm", "mixture_M_warm"]
    # warm rows come after the baseline they start from, in a folder of their own (their own tables)
    assert all(run.warm_from == "baseline_M" and run.folder == "runs_warm" for run in warm)
    assert plan.index(warm[0]) > plan.index(by_name["baseline_M"])
    assert "system.yaw_search=true" in warm[1].overrides and "model=mixture" in warm[1].overrides
    with pytest.raises(ValueError, match="warm-modes"):
        plan_runs(["S"], None, warm_modes=["M"])


def test_comparisons_pair_each_baseline_with_its_mixture():
    pairs = comparisons(plan_runs(["M", "S"], "S", warm_modes=["M"]))
    assert [(p.label, p.baseline, p.mixture) for p in pairs] == [
        ("M", "baseline_M", "mixture_M"),
        ("S", "baseline_S", "mixture_S"),
        ("M warm", "baseline_M_warm", "mixture_M_warm"),
    ]
    metrics = {
        "baseline_M_warm": {"EdgeEntropy": 0.5, "FlyingPoints": 40.0, "AbsRel": 20.0},
        "mixture_M_warm": {"EdgeEntropy": 0.3, "FlyingPoints": 30.0, "AbsRel": 20.0},
    }
    checks = {c["metric"]: c for c in target_checks(metrics, pairs)}
    assert {c["mode"] for c in checks.values()} == {"M warm"}  # pairs without metrics are left out
    assert checks["EdgeEntropy"]["ratio"] == pytest.approx(0.6) and checks["EdgeEntropy"]["met"]
    assert checks["FlyingPoints"]["ratio"] == pytest.approx(0.75) and not checks["FlyingPoints"]["met"]


def test_a_run_trained_with_other_settings_is_not_reused(tmp_path):
    saved = {"model": {"_target_": "mixdepth.methods.BaselineMethod"}, "mode": {"name": "M"}, "seed": 42,
             "system": {"yaw_search": False}, "init_from": None}  # fmt: skip
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml(saved))
    run = PlannedRun("baseline_M", ["model=baseline", "mode=M", "system.yaw_search=true"], "M")
    same = OmegaConf.create(saved)
    check_reusable(run, tmp_path, same, retrained=set())  # the same settings: reusable
    planned = OmegaConf.create({**saved, "system": {"yaw_search": True}})
    with pytest.raises(ValueError, match="system.yaw_search=False"):
        check_reusable(run, tmp_path, planned, retrained=set())
    warm = PlannedRun("mixture_M_warm", [], "M", "runs_warm", warm_from="baseline_M")
    with pytest.raises(ValueError, match="trained again"):
        check_reusable(warm, tmp_path, same, retrained={"baseline_M"})
    # a warm start recorded as a relative path is the same checkpoint as its absolute form
    checkpoint = tmp_path / "runs" / "baseline_M" / "best.ckpt"
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml({**saved, "init_from": os.path.relpath(checkpoint)}))
    check_reusable(warm, tmp_path, OmegaConf.create({**saved, "init_from": str(checkpoint)}), retrained=set())
    with pytest.raises(ValueError, match="init_from"):
        check_reusable(warm, tmp_path, OmegaConf.create({**saved, "init_from": str(tmp_path / "other.ckpt")}), set())


def test_training_checks_judge_learning_against_the_constant_level_and_skip_untested_runs(tmp_path):
    plan = plan_runs(["M"], None)
    metrics = {"baseline_M": {"AbsRel": 29.0}, "mixture_M": {}}  # the mixture was not tested after fitting
    rows = training_checks(metrics, {"baseline_M": tmp_path, "mixture_M": tmp_path}, plan, {"M": 50.0})
    assert [row["run"] for row in rows] == ["baseline_M"]
    assert rows[0]["learned"] == pytest.approx(0.58) and rows[0]["learned_met"]
    assert "stability" not in rows[0]  # no TensorBoard events under tmp_path: no curve, no crash
    worse = training_checks({"baseline_M": {"AbsRel": 31.0}}, {"baseline_M": tmp_path}, plan, {"M": 50.0})
    assert not worse[0]["learned_met"]


def _gpu_reproduce(tmp_path, out, quick: str):
    """Run experiments/gpu_reproduce.sh with a stand-in Python that records its arguments instead of training."""
    import subprocess
    from pathlib import Path

    record = tmp_path / "argv.txt"
    fake = tmp_path / "fake_python"
    fake.write_text(f'#!/usr/bin/env bash\nprintf "%s\\n" "$@" > "{record}"\n')
    fake.chmod(0o755)
    script = Path(__file__).resolve().parents[1] / "experiments" / "gpu_reproduce.sh"
    env = {**os.environ, "PY": str(fake), "QUICK": quick}
    done = subprocess.run(["bash", str(script), str(out)], env=env, capture_output=True, text=True)
    return done, record


@pytest.mark.parametrize("quick", ["0", "1"])
def test_gpu_reproduce_script_gives_the_driver_the_mode_s_pair_at_ten_times_the_steps(tmp_path, monkeypatch, quick):
    import mixdepth.cli.reproduce as driver
    from mixdepth.config import compose_config

    done, record = _gpu_reproduce(tmp_path, tmp_path / "out", quick)
    assert done.returncode == 0, done.stderr
    argv = record.read_text().splitlines()
    assert argv[:2] == ["-m", "mixdepth.cli.reproduce"]
    calls = []
    monkeypatch.setattr(driver, "reproduce", lambda *args, **kwargs: calls.append((args, kwargs)))
    driver.main(argv[2:])  # the driver's own parser reads what the script passes
    (output, modes, ablation, overrides), kwargs = calls[0]
    assert output == str(tmp_path / "out" / "reproduce_S_x10")
    assert (modes, ablation, kwargs["warm_modes"]) == (["S"], None, [])
    cfg = compose_config("train", ["experiment=synthetic_repro", "mode=S", *overrides], tmp_path / "run")
    steps = cfg.data.train_samples // cfg.data.batch_size * cfg.trainer.max_epochs
    if quick == "1":
        assert cfg.trainer.accelerator == "cpu" and steps < 100
    else:
        preset = compose_config("train", ["experiment=synthetic_repro", "mode=S"], tmp_path / "preset")
        preset_steps = preset.data.train_samples // preset.data.batch_size * preset.trainer.max_epochs
        assert cfg.trainer.accelerator == "gpu" and steps == 10 * preset_steps
        # everything but the sample count, the device and the loader workers is the CPU preset's
        for key in ("height", "width", "batch_size", "val_samples", "test_samples"):
            assert cfg.data[key] == preset.data[key], key
        assert cfg.seed == preset.seed and cfg.optimizer.lr == preset.optimizer.lr


def test_gpu_reproduce_script_refuses_an_existing_run_before_starting(tmp_path):
    (tmp_path / "out" / "reproduce_S_x10").mkdir(parents=True)
    done, record = _gpu_reproduce(tmp_path, tmp_path / "out", "0")
    assert done.returncode == 1 and "reproduce_S_x10 already exists" in done.stderr
    assert not record.exists()  # the driver never started
