"""The folder layout for users' own footage: sampling per mode, intrinsics after resize/crop/flip, stereo geometry,
ground truth, clear errors for what is missing, skipping unreadable samples, and a train + eval run."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
import torch
from data_trees import stereo_alignment_errors, write_folder_tree, write_rgb

from mixdepth.config import compose_config
from mixdepth.data.augment import hflip_sample
from mixdepth.data.calibration import CalibrationError
from mixdepth.data.folder import FolderDataset
from mixdepth.data.images import DatasetError


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return write_folder_tree(tmp_path_factory.mktemp("folder"))


def _stored(path, height, width) -> torch.Tensor:
    """A stored image resized to the network size as the loader does, (3, H, W) in [0, 1]."""
    image = cv2.resize(cv2.imread(str(path))[:, :, ::-1], (width, height), interpolation=cv2.INTER_AREA)
    return torch.from_numpy(image.transpose(2, 0, 1) / 255.0).float()


def test_targets_per_mode(tree):
    monocular = FolderDataset(tree.root, 32, 96, ["-1", "1"])
    assert len(monocular) == 3 + 2  # first and last frame of each sequence only serve as neighbours
    sample = monocular[0]
    assert set(sample["frames"]) == {"0", "-1", "1"} and "T_stereo" not in sample
    expected = _stored(tree.root / "seq_a" / "left" / "frame_0000.png", 32, 96)
    torch.testing.assert_close(sample["frames"]["-1"], expected, atol=1e-6, rtol=0)
    stereo = FolderDataset(tree.root, 32, 96, ["s"])
    assert len(stereo) == 9 and stereo[0]["T_stereo"][0, 3].item() == pytest.approx(-tree.baseline)
    assert FolderDataset(tree.root, 32, 96, ["-1", "1", "s"], sequences=["seq_b"]).__len__() == 2


def test_intrinsics_after_resize_crop_and_flip(tree):
    # Stored 128x48 -> 96x32: fx * 0.75, fy * 2/3, c' = (c + 0.5) s - 0.5.
    K = FolderDataset(tree.root, 32, 96, [])[0]["K"]
    expected = [[75.0, 0.0, (63.2 + 0.5) * 0.75 - 0.5], [0.0, 101.0 * 2 / 3, (23.9 + 0.5) * 2 / 3 - 0.5], [0, 0, 1]]
    torch.testing.assert_close(K, torch.tensor(expected))
    # Crop rows 8-39, columns 16-111 (already 96x32): principal point moves by (-16, -8), nothing is scaled.
    cropped = FolderDataset(tree.root, 32, 96, [], crop=[8, 40, 16, 112], ground_truth="filter")
    sample = cropped[0]
    torch.testing.assert_close(sample["K"], torch.tensor([[100.0, 0, 47.2], [0, 101.0, 15.9], [0, 0, 1]]))
    stored = cv2.imread(str(tree.root / "seq_a" / "left" / "frame_0000.png"))[8:40, 16:112, ::-1]
    torch.testing.assert_close(sample["frames"]["0"], torch.from_numpy(stored.transpose(2, 0, 1) / 255.0).float())
    assert sample["depth_gt"].shape == (1, 32, 96)
    # Crop then resize to 48x64 (half the crop's width, 1.5x its height).
    K = FolderDataset(tree.root, 48, 48, [], crop=[8, 40, 16, 112])[0]["K"]
    expected = [[50.0, 0, (47.2 + 0.5) * 0.5 - 0.5], [0, 151.5, (15.9 + 0.5) * 1.5 - 0.5], [0, 0, 1]]
    torch.testing.assert_close(K, torch.tensor(expected))
    flipped = hflip_sample(cropped[0])
    assert flipped["K"][0, 2].item() == pytest.approx(95 - 47.2, abs=1e-5)


def test_stereo_pair_warped_with_true_depth_lines_up(tree):
    ds = FolderDataset(tree.root, 48, 128, ["s"])
    for sample in (ds[1], hflip_sample(ds[1])):
        error, wrong_error, _ = stereo_alignment_errors(sample, tree.depth)
        assert error < 0.03 and wrong_error > 4 * error, (error, wrong_error)


def test_right_targets_pair_with_the_left_image(tree, tmp_path):
    both = FolderDataset(tree.root, 48, 128, ["-1", "1", "s"], sides=["left", "right"])
    assert len(both) == 2 * 5  # each side's targets, first and last frame only neighbours
    index = next(i for i, t in enumerate(both.targets) if t.side == "right" and t.position == 2)
    sample = both[index]
    sequence = tree.root / both.targets[index].sequence
    torch.testing.assert_close(sample["frames"]["0"], _stored(sequence / "right" / "frame_0002.png", 48, 128))
    torch.testing.assert_close(sample["frames"]["s"], _stored(sequence / "left" / "frame_0002.png", 48, 128))
    torch.testing.assert_close(sample["frames"]["-1"], _stored(sequence / "right" / "frame_0001.png", 48, 128))
    assert sample["T_stereo"][0, 3].item() == pytest.approx(tree.baseline)  # the left camera sits to the left
    assert sequence / "left" / "frame_0002.png" in both.sample_files(index)
    for candidate in (sample, hflip_sample(sample)):
        error, wrong_error, _ = stereo_alignment_errors(candidate, tree.depth)
        assert error < 0.03 and wrong_error > 4 * error, (error, wrong_error)
    # Ground truth belongs to the left images: evaluation keeps the left targets only.
    assert len(FolderDataset(tree.root, 32, 96, [], sides=["left", "right"], ground_truth="filter")) == 9
    assert FolderDataset(tree.root, 32, 96, ["s"], sides="auto").sides == ("left", "right")
    monocular = tmp_path / "monocular"
    write_folder_tree(monocular, sequences={"seq": 3}, with_depth=False)
    shutil.rmtree(monocular / "seq" / "right")
    assert FolderDataset(monocular, 32, 96, ["-1", "1"], sides="auto").sides == ("left",)
    with pytest.raises(FileNotFoundError, match="right targets"):
        FolderDataset(monocular, 32, 96, ["-1", "1"], sides=["right"])
    with pytest.raises(ValueError, match="sides"):
        FolderDataset(tree.root, 32, 96, ["s"], sides=["centre"])


def test_ground_truth_from_npy_and_png(tree):
    ds = FolderDataset(tree.root, 32, 96, [], ground_truth="filter")
    assert len(ds) == 9
    png, npy = ds[0]["depth_gt"], ds[1]["depth_gt"]  # frame 0 is a 16-bit PNG, frame 1 a .npy
    assert png.shape == npy.shape == (1, 48, 128)
    assert png[0, 0, 0] == 0 and npy[0, 0, 0] == 0  # NaN / 0 = invalid
    assert png[0, 5, 5].item() == pytest.approx(round(tree.depth * 256) / 256) and npy[0, 5, 5].item() == tree.depth
    assert "depth_gt" not in FolderDataset(tree.root, 32, 96, [])[0]


def test_per_sequence_calibration_overrides_the_root_one(tmp_path):
    tree = write_folder_tree(tmp_path / "f", per_sequence_calib="fx: 50\nfy: 50\ncx: 10\ncy: 20\n")
    ds = FolderDataset(tree.root, 48, 128, [])
    assert ds[0]["K"][0, 0].item() == 50.0 and ds[0]["K"][1, 2].item() == 20.0  # seq_a
    assert ds[5]["K"][0, 0].item() == 100.0  # seq_b uses ROOT/calib.yaml
    with pytest.raises(DatasetError, match=r"seq_a/calib.yaml"):  # no baseline there, needed by stereo
        FolderDataset(tree.root, 48, 128, ["s"])


def test_what_is_missing_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="folder dataset root not found"):
        FolderDataset(tmp_path / "nowhere", 32, 96, [])
    tree = write_folder_tree(tmp_path / "f", sequences={"short": 2}, with_depth=False)
    with pytest.raises(DatasetError, match=r"short has 2 frame\(s\).*mode M needs at least 3"):
        FolderDataset(tree.root, 32, 96, ["-1", "1"])
    with pytest.raises(DatasetError, match="no ground truth under"):
        FolderDataset(tree.root, 32, 96, [], ground_truth="filter")
    assert "depth_gt" not in FolderDataset(tree.root, 32, 96, [], ground_truth="auto")[0]
    (tree.root / "short" / "right" / "frame_0001.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"short/right lacks 1 of the left/ frames.*frame_0001.png"):
        FolderDataset(tree.root, 32, 96, ["s"])
    for path in (tree.root / "short" / "right").iterdir():
        path.unlink()
    (tree.root / "short" / "right").rmdir()
    with pytest.raises(FileNotFoundError, match=r"stereo \(mode S/MS\) needs .*short/right"):
        FolderDataset(tree.root, 32, 96, ["s"])
    (tree.root / "calib.yaml").write_text("# calibration\nfx: 100\nfy: 1OO\ncx: 60\ncy: 20\n")
    with pytest.raises(CalibrationError, match=r"calib.yaml:3: fy must be a number"):
        FolderDataset(tree.root, 32, 96, [])
    (tree.root / "calib.yaml").write_text("fx: 100\nfy: 100\n")
    with pytest.raises(CalibrationError, match=r"calib.yaml: missing cx, cy"):
        FolderDataset(tree.root, 32, 96, [])
    (tree.root / "calib.yaml").unlink()
    with pytest.raises(FileNotFoundError, match="no calibration for"):
        FolderDataset(tree.root, 32, 96, [])


def test_corrupt_image_fails_or_is_skipped(tmp_path):
    tree = write_folder_tree(tmp_path / "f", sequences={"a": 3}, with_depth=False)
    (tree.root / "a" / "left" / "frame_0001.png").write_bytes(np.random.default_rng(0).bytes(200))
    with pytest.raises(DatasetError, match=r"cannot decode image .*a/left/frame_0001.png"):
        FolderDataset(tree.root, 32, 96, [])[1]
    ds = FolderDataset(tree.root, 32, 96, [], skip_unreadable=True)
    with pytest.warns(UserWarning, match=r"skipping unreadable sample 1 .*frame_0001.png.*1 skipped"):
        samples = [ds[i]["index"] for i in range(len(ds))]
    assert samples == [0, 2, 2] and ds.skipped == 1
    write_rgb(tree.root / "a" / "left" / "frame_0001.png", np.zeros((48, 128, 3), np.uint8))


def test_trains_and_evaluates_on_a_folder(tree, tmp_path):
    from mixdepth.cli.train import train

    overrides = ["data=folder", f"data.root={tree.root}", "mode=S", "debug=limit", "encoder=convnext_atto",
                 "data.height=64", "data.width=96", "data.batch_size=2", "trainer.max_epochs=1",
                 "trainer.limit_train_batches=2"]  # fmt: skip
    result = train(compose_config("train", overrides, output_dir=tmp_path))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["num_images"] == 9 and np.isfinite(metrics["AbsRel"])
    assert result["metrics"]["RMSE"] == pytest.approx(metrics["RMSE"])
