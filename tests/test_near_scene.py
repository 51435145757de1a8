"""A near-range scene trains with the defaults (slow): the output parametrisation follows the data's depth range.

The built-in street scenes exported at a fifth of their size (0.6-15 m, median 2.5 m) in the folder layout, with a
close-range rig's baseline, ``depth_range`` declared in ``calib.yaml``, trained in mode S by both models. With the
defaults both learn the scene; with the old fixed start (a raw 0 meaning 10 m in a ``[0.1, 100]`` m sigmoid) the
photometric loss starts about four times too far from the scene's disparities and neither does.
"""

from __future__ import annotations

import pytest

from mixdepth.cli.train import train
from mixdepth.config import compose_config
from mixdepth.data.synthetic_folder import write_synthetic_folder

pytestmark = pytest.mark.slow

WORLD_SCALE, BASELINE = 0.2, 0.25
TARGET_ABSREL = 20.0


def _overrides(root) -> list[str]:
    return [
        "data=folder",
        f"data.root={root}",
        "data.height=64",
        "data.width=320",
        "data.batch_size=4",
        "data.num_workers=0",
        "encoder=convnext_atto",
        "mode=S",
        "optimizer.lr=2e-4",
        "trainer.max_epochs=17",
        "scheduler.step_size=13",
        "trainer.enable_progress_bar=false",
        "logger=null",
    ]


@pytest.fixture(scope="module")
def near_scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("near") / "tree"
    return write_synthetic_folder(root, samples=48, height=64, width=320, world_scale=WORLD_SCALE, baseline=BASELINE)


@pytest.mark.parametrize("model", ["baseline", "mixture"])
def test_near_scene_learns_with_the_defaults_but_not_from_the_old_start(near_scene, model, tmp_path):
    results = {}
    for name, extra in (("defaults", []), ("old fixed start", ["model.depth_range=null"])):
        cfg = compose_config("train", [*_overrides(near_scene), f"model={model}", *extra], tmp_path / name)
        results[name] = train(cfg)["metrics"]["AbsRel"]
    assert results["defaults"] <= TARGET_ABSREL, results
    assert results["old fixed start"] > TARGET_ABSREL, results
