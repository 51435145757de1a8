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

from mixdepth.checkpoint import CheckpointError, inference_options, load_system, read_checkpoint
from mixdepth.config import compose_config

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


def test_inference_options_replace_the_trained_ones_and_nothing_else():
    image = torch.rand(1, 3, 64, 96, generator=torch.Generator().manual_seed(0))
    plain, _ = load_system(DATA / "old_layout.ckpt")
    options = {"alpha_guide_radius": 4, "alpha_guide_eps": 1e-3, "alpha_threshold": 0.6}
    guided, config = load_system(DATA / "old_layout.ckpt", inference=options)
    assert (guided.method.alpha_guide_radius, guided.method.alpha_threshold) == (4, 0.6)
    # The returned config is the one trained (what eval_config.json's "train" records); the system's own has them.
    assert config["system"]["method"].get("alpha_guide_radius", 0) == 0
    assert guided.run_config["system"]["method"]["alpha_guide_radius"] == 4
    with torch.no_grad():
        before, after = plain.predict_depth(image), guided.predict_depth(image)
    torch.testing.assert_close(after["mu"], before["mu"])  # the same weights
    assert not torch.allclose(after["alpha"], before["alpha"])
    with pytest.raises(CheckpointError, match=r"\['hint_weight'\] are not inference options.*alpha_guide_radius"):
        load_system(DATA / "old_layout.ckpt", inference={"hint_weight": 1.0})
    with pytest.raises(Exception, match="alpha_guide_radius must be an integer"):
        load_system(DATA / "old_layout.ckpt", inference={"alpha_guide_radius": -1})


def test_eval_and_infer_configs_take_inference_options_from_the_command_line():
    cfg = compose_config("eval", ["ckpt_path=x.ckpt", "inference={alpha_guide_radius:8,alpha_guide_eps:1e-4}"])
    assert inference_options(cfg.inference) == {"alpha_guide_radius": 8, "alpha_guide_eps": 1e-4}
    assert inference_options(compose_config("infer", ["ckpt_path=x.ckpt", "input=a.png"]).inference) == {}
    cfg = compose_config("infer", ["ckpt_path=x.ckpt", "+inference.alpha_threshold=0.6"])
    assert inference_options(cfg.inference) == {"alpha_threshold": 0.6}
    with pytest.raises(CheckpointError, match="inference must be a mapping"):
        inference_options(0.6)
