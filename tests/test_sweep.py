"""Slow end-to-end runs: the Hydra multirun sweep and the shortened synthetic reproduction."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mixdepth.cli.reproduce import QUICK, reproduce

pytestmark = pytest.mark.slow


def test_multirun_over_decoder_mode_model_runs_every_job(tmp_path):
    command = [
        sys.executable,
        "-m",
        "mixdepth.cli.train",
        "-m",
        "debug=fdr",
        "encoder=convnext_atto",
        "data.height=64",
        "data.width=96",
        "data.batch_size=2",
        "decoder=md2,hrdepth",
        "mode=M,S,MS",
        "model=mixture,baseline",
        f"hydra.sweep.dir={tmp_path}",
    ]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=1800)
    assert completed.returncode == 0, completed.stderr[-3000:]
    jobs = sorted(p for p in tmp_path.iterdir() if p.is_dir() and p.name.isdigit())
    assert len(jobs) == 12
    for job in jobs:
        assert (job / "config.yaml").is_file(), f"job {job.name} did not run"


def test_shortened_reproduction_writes_every_table_and_figure(tmp_path):
    result = reproduce(tmp_path, ["M", "S"], "S", QUICK, num_images=2, warm_modes=["M"])
    for table in ("table1", "table2", "table3", "table4", "table5"):
        assert list(result["tables"].rglob(f"{table}.md")), f"{table}.md missing"
        assert list(result["tables"].rglob(f"{table}.tex")), f"{table}.tex missing"
    names = {p.name for p in result["figures"]}
    expected = {"compare_M.png", "compare_S.png", "figure3_grid.png", "000_profile.png", "compare_S_000_profile.png"}
    expected |= {"compare_M_warm.png", "compare_M_warm_000_profile.png"}
    assert expected <= names
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert {c["metric"] for c in summary["checks"]} >= {"EdgeEntropy", "FlyingPoints", "AbsRel"}
    assert {c["mode"] for c in summary["checks"]} == {"M", "S", "M warm"}
    # the warm pair starts from the trained mode-M baseline and has tables of its own
    warm_config = (tmp_path / "runs_warm" / "mixture_M_warm" / "config.yaml").read_text()
    assert str(tmp_path / "runs" / "baseline_M" / "checkpoints" / "best.ckpt") in warm_config
    assert (tmp_path / "tables_warm" / "table1.md").is_file()
    training = {row["run"]: row for row in summary["training"]}
    assert set(summary["constant_AbsRel"]) == {"M", "S"}
    assert "learned" in training["baseline_M"] and "learned" not in training["mixture_M"]
    # QUICK trains two epochs: one validation value per epoch, judged after the best
    assert all(len(row["curve"]) == 2 and row["stability"] >= 1.0 for row in training.values())
    assert {"curves_photometric_S.png", "curves_val_AbsRel_M.png", "curves_component_gap_S.png"} <= names
    page = result["results"].read_text()
    assert "Wall time" in page and "table1" in page and "compare_S.png" in page
    assert (
        "ComponentSplit" in summary["metrics"]["mixture_S"] and "ComponentSplit" not in summary["metrics"]["baseline_S"]
    )

    # reuse: nothing is trained again, the checkpoints are re-evaluated and every artifact is redrawn
    checkpoint = tmp_path / "runs" / "mixture_S" / "checkpoints" / "best.ckpt"
    before = checkpoint.stat().st_mtime_ns
    again = reproduce(tmp_path, ["M", "S"], "S", QUICK, num_images=2, reuse=True, warm_modes=["M"])
    assert checkpoint.stat().st_mtime_ns == before
    assert again["metrics"]["mixture_S"]["AbsRel"] == pytest.approx(result["metrics"]["mixture_S"]["AbsRel"])
    assert json.loads((tmp_path / "summary.json").read_text())["wall_s"] == summary["wall_s"]
