"""A near-range stereo scene trains with the defaults, because the output parametrisation follows the data's depth
range; with the old fixed start (a [0.1, 100] m sigmoid from 10 m) the baseline does not learn it at all.

The scene is the project's own renderer's close-range tree (``mixdepth-data synth-folder --scene near``: 1-5 m,
median about 2.1 m, ``depth_range: [1, 5]`` in ``calib.yaml``) with a 0.1 m baseline at 96x320, so the old start's
disparity (1.9 px) is 2-10 times smaller than the scene's (3.7-18.6 px), beyond the photometric loss's reach, while
the data range starts at 2.24 m (8.3 px). The question is whether a model can *reach* the scene, so it is scored
on the frames it trains on, with the final weights (no checkpoint chosen on them). Measured runs and their
trajectories: ``docs/results/synthetic.md``, section 4.

The mixture is only required to learn from the data range: from the old start it learns too (18.8 % against 15.6 %
from the data range, measured once), because its two mean heads start apart and in the old sigmoid one of them
lands within reach of the scene. Three trainings: about 20 minutes on two CPU cores.
"""

from __future__ import annotations

import pytest

from mixdepth.config import compose_config

STEPS = 600
TARGET_ABSREL = 20.0  # percent, the bar for "learns the scene"
# Earlier releases' fixed parametrisation, restored by one override (docs/datasets.md).
OLD_START = ["model.depth_range=null"]


@pytest.fixture(scope="module")
def near_tree(tmp_path_factory):
    from mixdepth.data.synthetic_folder import write_synthetic_folder

    root = tmp_path_factory.mktemp("near") / "tree"
    return write_synthetic_folder(root, samples=32, height=96, width=320, scene="near", baseline=0.1)


def _train_absrel(root, output_dir, model: str, extra: list[str]) -> float:
    from mixdepth.cli.train import train

    overrides = [
        "data=folder", f"data.root={root}", "data.height=96", "data.width=320", "data.batch_size=4",
        "data.num_workers=0", "mode=S", f"model={model}", "encoder=convnext_atto", "seed=42",
        "trainer.max_epochs=1000", f"trainer.max_steps={STEPS}", "trainer.enable_progress_bar=false",
        "optimizer.lr=2e-4", "scheduler.step_size=25",  # epochs of 16 steps: the rate drops 10x at step 400
        # Scored with the final weights: nothing is selected on the frames it is scored on.
        "data.datamodule.val=null", "callbacks.model_checkpoint=null",
    ]  # fmt: skip
    result = train(compose_config("train", overrides + extra, output_dir=output_dir))
    return float(result["metrics"]["AbsRel"])


@pytest.mark.slow
def test_baseline_learns_the_near_scene_from_the_data_range_and_not_from_the_old_start(near_tree, tmp_path):
    data_range = _train_absrel(near_tree, tmp_path / "data_range", "baseline", [])
    old_start = _train_absrel(near_tree, tmp_path / "old_start", "baseline", OLD_START)
    assert data_range <= TARGET_ABSREL, (data_range, old_start)
    assert old_start > 3 * TARGET_ABSREL, (data_range, old_start)  # measured: about 400 %, stuck near 10 m


@pytest.mark.slow
def test_mixture_learns_the_near_scene_from_the_data_range(near_tree, tmp_path):
    assert _train_absrel(near_tree, tmp_path / "data_range", "mixture", []) <= TARGET_ABSREL
