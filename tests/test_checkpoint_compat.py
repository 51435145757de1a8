"""Checkpoints and imports from before the layered layout (issue 10) keep working."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch

from mixdepth.checkpoint import load_system, read_checkpoint

DATA = Path(__file__).parent / "data"


def test_a_checkpoint_of_the_old_layout_loads_and_predicts_as_before():
    stored = read_checkpoint(DATA / "old_layout.ckpt")["mixdepth"]["config"]["system"]
    assert stored["method"]["variance"]["_target_"] == "mixdepth.distribution.VarianceModel"  # an old path
    system, config = load_system(DATA / "old_layout.ckpt", expected_method="MixtureMethod")
    reference = json.loads((DATA / "old_layout_prediction.json").read_text())
    image = torch.rand(1, 3, 64, 96, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        depth = system.predict_depth(image)["depth"]
    assert list(depth.shape) == reference["shape"] and torch.isfinite(depth).all()
    torch.testing.assert_close(depth[0, 0, 0, :8], torch.tensor(reference["depth_row0_first8"]), rtol=1e-4, atol=1e-4)
    assert depth.mean().item() == pytest.approx(reference["depth_mean"], rel=1e-4)
    from mixdepth.core.distribution import VarianceModel

    assert isinstance(system.method.variance, VarianceModel)


OLD_TO_NEW = [
    ("mixdepth.propagation", "warp_with_variance", "mixdepth.core.propagation"),
    ("mixdepth.metrics", "edge_entropy", "mixdepth.evaluation.metrics"),
    ("mixdepth.metrics", "pointcloud_metrics", "mixdepth.evaluation.metrics"),
    ("mixdepth.metrics.edges", "edge_entropy", "mixdepth.evaluation.metrics.edges"),
    ("mixdepth.distribution", "VarianceModel", "mixdepth.core.distribution"),
    ("mixdepth.geometry", "pose_vec_to_matrix", "mixdepth.core.geometry"),
    ("mixdepth.visualize", "colorize_depth", "mixdepth.viz.colormaps"),
    ("mixdepth.tables", "generate_tables", "mixdepth.report.tables"),
    ("mixdepth.tables_layout", "render_markdown", "mixdepth.report.tables"),
    ("mixdepth.train", "train", "mixdepth.cli.train"),
    ("mixdepth.infer", "run_infer", "mixdepth.cli.infer"),
]


@pytest.mark.parametrize(("old", "name", "new"), OLD_TO_NEW)
def test_old_import_paths_are_deprecated_aliases_of_the_new_modules(old, name, new):
    sys.modules.pop(old, None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        module = importlib.import_module(old)
    assert module is importlib.import_module(new)
    assert getattr(module, name) is getattr(importlib.import_module(new), name)
    assert any(issubclass(w.category, DeprecationWarning) and new in str(w.message) for w in caught)


def test_the_old_command_still_runs():
    done = subprocess.run([sys.executable, "-m", "mixdepth.infer", "ckpt_path=/no/such.ckpt", "input=/nowhere"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode != 0 and "checkpoint not found" in done.stderr
