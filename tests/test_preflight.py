"""Pre-flight before the first step, mixdepth-data check with the same checks, folder data without ground truth,
skip_unreadable without bias, frames of another size."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from data_trees import write_folder_tree, write_rgb

from mixdepth.cli.data_check import main as data_main
from mixdepth.cli.train import train
from mixdepth.config import compose_config
from mixdepth.data.checks import PreflightError, check_sample
from mixdepth.data.folder import FolderDataset
from mixdepth.data.images import DatasetError

TINY = ["encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "mode=S", "debug=limit"]
TINY += ["trainer.max_epochs=1", "trainer.limit_train_batches=1"]


def _sample(**changes):
    sample = {"frames": {"0": torch.rand(3, 64, 96)}, "inputs": {"0": torch.rand(3, 64, 96)}, "K": torch.eye(3)}
    sample["depth_gt"] = torch.ones(1, 64, 96)
    sample.update(changes)
    return sample


def test_check_sample_finds_what_training_would_fail_on():
    assert check_sample(_sample(), (64, 96), needs_depth=True) == []
    assert "network input is (32, 96)" in check_sample(_sample(), (32, 96))[0]
    assert "non-finite" in check_sample(_sample(inputs={"0": torch.full((3, 64, 96), float("nan"))}))[0]
    assert "expected [0, 1]" in check_sample(_sample(frames={"0": torch.full((3, 64, 96), 255.0)}))[0]
    assert "(1, H, W)" in check_sample(_sample(depth_gt=torch.ones(1, 5)))[0]
    no_depth = _sample()
    del no_depth["depth_gt"]
    assert check_sample(no_depth) == [] and "no ground truth" in check_sample(no_depth, needs_depth=True)[0]


@pytest.fixture()
def one_d_depth_tree(tmp_path):
    tree = write_folder_tree(tmp_path / "f", sequences={"a": 4})
    for path in (tree.root / "a" / "depth").iterdir():
        path.unlink()
    np.save(tree.root / "a" / "depth" / "frame_0000.npy", np.ones(48 * 128, np.float32))
    return tree


def test_a_1d_depth_map_fails_before_the_first_step_and_in_data_check(one_d_depth_tree, tmp_path, capsys):
    overrides = [*TINY, "data=folder", f"data.root={one_d_depth_tree.root}", "data.val_stride=1"]
    with pytest.raises(PreflightError, match=r"\[val\].*frame_0000.npy must be 2-D"):
        train(compose_config("train", overrides, output_dir=tmp_path / "run"))
    assert not (tmp_path / "run" / "checkpoints").exists()
    assert data_main(["check", "data=folder", f"data.root={one_d_depth_tree.root}", "mode=S"]) == 1
    assert "not a depth map: shape (6144,)" in capsys.readouterr().out


def test_folder_data_without_ground_truth_needs_one_override(tmp_path):
    tree = write_folder_tree(tmp_path / "f", sequences={"a": 4}, with_depth=False)
    cfg = compose_config("train", [*TINY, "data=folder_nogt", f"data.root={tree.root}"], output_dir=tmp_path / "r")
    result = train(cfg)
    assert sorted(p.name for p in (tmp_path / "r" / "checkpoints").iterdir()) == ["last.ckpt"]
    assert result["metrics"] == {} and not (tmp_path / "r" / "metrics.json").exists()


def test_skipped_images_are_not_counted_twice(tmp_path):
    tree = write_folder_tree(tmp_path / "f", sequences={"a": 6})
    write_rgb(tree.root / "a" / "left" / "frame_0002.png", np.zeros((48, 128, 3), np.uint8))
    (tree.root / "a" / "left" / "frame_0002.png").write_bytes(b"broken")
    overrides = [*TINY, "data=folder", f"data.root={tree.root}", "data.skip_unreadable=true", "data.val_stride=1"]
    overrides += ["data.datamodule.train.skip_unreadable=false", "data.datamodule.val.skip_unreadable=false"]
    overrides += ["data.datamodule.val.stride=5"]
    train(compose_config("train", overrides, output_dir=tmp_path / "r"))
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    rows = (tmp_path / "r" / "per_image.csv").read_text().splitlines()[1:]
    indices = [int(row.split(",")[0]) for row in rows]
    assert metrics["num_images"] == 5 and metrics["num_skipped"] == 1
    assert sorted(indices) == [0, 1, 3, 4, 5]


def test_a_stereo_partner_of_another_size_is_an_error(tmp_path):
    tree = write_folder_tree(tmp_path / "f", sequences={"a": 2})
    write_rgb(tree.root / "a" / "right" / "frame_0001.png", np.zeros((40, 128, 3), np.uint8))
    dataset = FolderDataset(tree.root, 64, 96, ["s"])
    with pytest.raises(DatasetError, match=r"right/frame_0001.png is 128x40 but .*left/frame_0001.png is 128x48"):
        dataset[1]
