"""Virtual KITTI 2 loader on a tiny tree in the real format (rgb jpg, depth png in cm, text ground truth with
headers): samples, intrinsics, extrinsics-based transforms, dense ground truth, errors, training and evaluation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from data_trees import VKITTI_BASELINE, write_vkitti2_tree
from hydra.utils import instantiate

from mixdepth.config import compose_config
from mixdepth.core.photometric import photometric_error
from mixdepth.core.propagation import warp
from mixdepth.data.calibration import CalibrationError
from mixdepth.data.images import DatasetError
from mixdepth.data.vkitti2 import VKitti2Dataset
from mixdepth.evaluation import evaluate, write_results


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("vkitti2")
    return root, write_vkitti2_tree(root)


def test_samples_intrinsics_and_transforms(tree):
    root, info = tree
    ds = VKitti2Dataset(root, 32, 96, ["-1", "1", "s"], scenes=["Scene01", "Scene20"], cameras=[0, 1])
    assert len(ds) == 2 * 2 * 2  # scenes x cameras x the frames with both neighbours (1, 2)
    sample = ds[0]
    assert set(sample["frames"]) == {"0", "-1", "1", "s"} and sample["frames"]["s"].shape == (3, 32, 96)
    # 160x48 -> 96x32: fx * 0.6, fy * 2/3, c' = (c + 0.5) s - 0.5.
    expected = [[93.5 * 0.6, 0, (79.5 + 0.5) * 0.6 - 0.5], [0, 93.5 * 2 / 3, (24.0 + 0.5) * 2 / 3 - 0.5], [0, 0, 1]]
    torch.testing.assert_close(sample["K"], torch.tensor(expected))
    assert sample["T_stereo"][0, 3].item() == pytest.approx(-VKITTI_BASELINE, abs=1e-6)
    # The camera drives 0.8 m forward per frame: a static point is 0.8 m closer in the next frame.
    assert sample["poses_gt"]["1"][2, 3].item() == pytest.approx(-0.8, abs=1e-6)
    assert sample["poses_gt"]["-1"][2, 3].item() == pytest.approx(0.8, abs=1e-6)
    right_target = next(ds[i] for i in range(len(ds)) if ds.targets[i].camera == 1)
    assert right_target["T_stereo"][0, 3].item() == pytest.approx(VKITTI_BASELINE, abs=1e-6)
    depth = sample["depth_gt"]
    assert depth.shape == (1, 48, 160)
    assert depth[0, 10, 10].item() == pytest.approx(6.0) and depth[0, 0, 0].item() == pytest.approx(655.35)


def test_scenes_variations_and_stride_select_frames(tree):
    root, _ = tree
    assert len(VKitti2Dataset(root, 32, 96, [], scenes=["Scene20"])) == 4
    assert len(VKitti2Dataset(root, 32, 96, [], scenes=["Scene20"], stride=3)) == 2
    with pytest.raises(FileNotFoundError, match=r"Scene99/clone/intrinsic.txt"):
        VKitti2Dataset(root, 32, 96, [], scenes=["Scene99"])
    with pytest.raises(FileNotFoundError, match=r"Scene01/fog/intrinsic.txt"):
        VKitti2Dataset(root, 32, 96, [], scenes=["Scene01"], variations=["fog"])


def test_stereo_pair_warped_with_true_depth_lines_up(tree):
    root, info = tree
    ds = VKitti2Dataset(root, 48, 160, ["s"], scenes=["Scene01"], ground_truth=False)
    sample = ds[1]
    disp = torch.full((1, 1, 48, 160), 1.0 / info["depth"])
    warped, valid = warp(sample["frames"]["s"][None], disp, sample["K"][None], sample["T_stereo"][None])
    error = photometric_error(warped, sample["frames"]["0"][None])[valid].median()
    assert error < 0.05  # JPEG compression leaves a small residual


def test_malformed_text_ground_truth_names_file_and_line(tmp_path):
    write_vkitti2_tree(tmp_path, scenes=("Scene01",), frames=3)
    text = tmp_path / "vkitti_2.0.3_textgt" / "Scene01" / "clone"
    lines = (text / "intrinsic.txt").read_text().splitlines()
    (text / "intrinsic.txt").write_text("\n".join(lines[1:]) + "\n")
    with pytest.raises(CalibrationError, match=r"intrinsic.txt:1: expected the header 'frame cameraID"):
        VKitti2Dataset(tmp_path, 32, 96, [], scenes=["Scene01"])
    lines[3] = "1 0 93.5 93.5 79.5"
    (text / "intrinsic.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(CalibrationError, match=r"intrinsic.txt:4: expected 6 numbers, got 5"):
        VKitti2Dataset(tmp_path, 32, 96, [], scenes=["Scene01"])
    (text / "intrinsic.txt").write_text("\n".join(lines[:3] + lines[4:]) + "\n")
    ds = VKitti2Dataset(tmp_path, 32, 96, [], scenes=["Scene01"])
    with pytest.raises(DatasetError, match=r"intrinsic.txt: no row for frame 1 camera 0"):
        ds[1]
    depth = tmp_path / "vkitti_2.0.3_depth/Scene01/clone/frames/depth/Camera_0/depth_00002.png"
    depth.write_bytes(b"garbage")
    with pytest.raises(DatasetError, match=r"cannot decode depth map .*depth_00002.png"):
        ds[2]


def test_a_few_training_steps_and_dense_evaluation(tree, tmp_path):
    root, _ = tree
    overrides = ["data=vkitti2", f"data.root={root}", "mode=S", "encoder=convnext_atto", "data.height=64",
                 "data.width=96", "data.batch_size=2", "data.num_workers=0", "data.train_scenes=[Scene01]",
                 "data.test_scenes=[Scene20]"]  # fmt: skip
    cfg = compose_config("train", overrides, output_dir=tmp_path)
    assert cfg.data.dense_gt is True
    torch.manual_seed(0)
    datamodule = instantiate(cfg.data.datamodule)
    system = instantiate(cfg.system)
    optimizer = torch.optim.Adam(system.parameters(), lr=1e-4)
    batch = next(iter(datamodule.train_dataloader()))
    assert set(batch["frames"]) == {"0", "s"} and batch["T_stereo"].shape == (2, 4, 4)
    for _ in range(2):
        loss = system.compute_losses(batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        assert torch.isfinite(loss)
    summary, rows = evaluate(system, datamodule.test_dataloader(), cfg.data.eval_min_depth, cfg.data.eval_max_depth,
                             median_scaling=False, dense_gt=cfg.data.dense_gt, progress=False)  # fmt: skip
    write_results(tmp_path, summary, rows)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["num_images"] == 4
    for key in ("AbsRel", "EdgeAcc", "EdgeComp", "FlyingPoints"):
        assert np.isfinite(metrics[key]), key


@pytest.mark.slow
def test_trains_and_evaluates_on_vkitti2(tree, tmp_path):
    from mixdepth.cli.train import train

    root, _ = tree
    overrides = ["data=vkitti2", f"data.root={root}", "mode=M", "debug=limit", "encoder=convnext_atto",
                 "data.height=64", "data.width=96", "data.batch_size=2", "data.val_stride=1",
                 "data.train_scenes=[Scene01]", "data.test_scenes=[Scene20]"]  # fmt: skip
    train(compose_config("train", overrides, output_dir=tmp_path))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["num_images"] == 4 and "EdgeAcc" in metrics
