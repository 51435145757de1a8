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
