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
    result = reproduce(tmp_path, ["M", "S"], "S", QUICK, num_images=2)
    for table in ("table1", "table2", "table3", "table4"):
        assert list(result["tables"].rglob(f"{table}.md")), f"{table}.md missing"
        assert list(result["tables"].rglob(f"{table}.tex")), f"{table}.tex missing"
    names = {p.name for p in result["figures"]}
    expected = {"compare_M.png", "compare_S.png", "figure3_grid.png", "000_profile.png", "compare_S_000_profile.png"}
    assert expected <= names
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert {c["metric"] for c in summary["checks"]} >= {"EdgeEntropy", "FlyingPoints", "AbsRel"}
    assert {"curves_photometric_S.png", "curves_val_AbsRel_M.png", "curves_component_gap_S.png"} <= names
    page = result["results"].read_text()
    assert "Wall time" in page and "table1" in page and "compare_S.png" in page
    assert (
        "ComponentSplit" in summary["metrics"]["mixture_S"] and "ComponentSplit" not in summary["metrics"]["baseline_S"]
    )

    # reuse: nothing is trained again, the checkpoints are re-evaluated and every artifact is redrawn
    checkpoint = tmp_path / "runs" / "mixture_S" / "checkpoints" / "best.ckpt"
    before = checkpoint.stat().st_mtime_ns
    again = reproduce(tmp_path, ["M", "S"], "S", QUICK, num_images=2, reuse=True)
    assert checkpoint.stat().st_mtime_ns == before
    assert again["metrics"]["mixture_S"]["AbsRel"] == pytest.approx(result["metrics"]["mixture_S"]["AbsRel"])
    assert json.loads((tmp_path / "summary.json").read_text())["wall_s"] == summary["wall_s"]
