"""KITTI raw / Eigen Benchmark loaders on a tiny tree in the real format: samples, intrinsics, stereo geometry,
ground truth, the KEB list command, errors, skipping unreadable samples, and a train + eval run."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
from data_trees import (
    KITTI_DATE,
    KITTI_DRIVE,
    KITTI_FOLDER,
    stereo_alignment_errors,
    texture,
    write_kitti_tree,
    write_rgb,
    write_split,
)

from mixdepth.config import compose_config
from mixdepth.data.augment import hflip_sample
from mixdepth.data.calibration import CalibrationError
from mixdepth.data.images import DatasetError
from mixdepth.data.kitti import KittiDataset
from mixdepth.data.kitti_benchmark import build_benchmark_list
from mixdepth.data.kitti_benchmark import main as keb_main


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return write_kitti_tree(tmp_path_factory.mktemp("kitti"))


def dataset(tree, split="train", frame_ids=("-1", "1", "s"), height=64, width=96, **kwargs):
    return KittiDataset(tree.root, tree.root / "splits" / split, height, width, list(frame_ids), **kwargs)


def test_samples_have_the_documented_keys_and_shapes(tree):
    ds = dataset(tree, "eigen_zhou/train_files.txt")
    assert len(ds) == 12  # frames 1..6, both sides
    sample = ds[0]
    for key in ("frames", "inputs"):
        assert set(sample[key]) == {"0", "-1", "1", "s"}
        for image in sample[key].values():
            assert image.shape == (3, 64, 96) and image.dtype == torch.float32
            assert 0.0 <= float(image.min()) and float(image.max()) <= 1.0
    assert sample["K"].shape == (3, 3) and sample["K"].dtype == torch.float32
    assert sample["T_stereo"].shape == (4, 4) and "depth_gt" not in sample
    assert sample["index"] == 0
    # The neighbours are the adjacent frames of the same camera: frame 0 and 2 of image_02 for line "1 l".
    stored = cv2.imread(str(tree.root / KITTI_FOLDER / "image_02" / "data" / "0000000002.png"))[:, :, ::-1]
    expected = cv2.resize(stored, (96, 64), interpolation=cv2.INTER_AREA).transpose(2, 0, 1) / 255.0
    torch.testing.assert_close(sample["frames"]["1"], torch.from_numpy(expected).float(), atol=1e-6, rtol=0)


def test_intrinsics_are_scaled_by_hand_and_the_baseline_comes_from_p_rect(tree):
    ds = dataset(tree, "eigen_zhou/train_files.txt")
    left, right = ds[0], ds[1]  # "1 l" and "1 r"
    # Stored 208x64 (S_rect) -> network 96x64: fx' = fx * 96/208, cx' = (cx + 0.5) * 96/208 - 0.5, y unchanged.
    expected = torch.tensor([[120.0 * 96 / 208, 0.0, (101.3 + 0.5) * 96 / 208 - 0.5], [0.0, 120.0, 31.7], [0, 0, 1]])
    torch.testing.assert_close(left["K"], expected)
    torch.testing.assert_close(right["K"], expected)
    # P_rect_02[0,3] / fx = 0.0599 and P_rect_03[0,3] / fx = -0.4727 (up to the tiny tz term): 0.5326 m apart.
    assert left["T_stereo"][0, 3].item() == pytest.approx(-0.5326, abs=1e-5)
    assert right["T_stereo"][0, 3].item() == pytest.approx(0.5326, abs=1e-5)
    torch.testing.assert_close(left["T_stereo"][:3, :3], torch.eye(3))
    flipped = hflip_sample(left)
    assert flipped["K"][0, 2].item() == pytest.approx(95 - expected[0, 2].item(), abs=1e-5)
    assert flipped["T_stereo"][0, 3].item() == pytest.approx(0.5326, abs=1e-5)


@pytest.mark.parametrize("size", [(64, 208), (64, 96)])
def test_stereo_pair_warped_with_true_depth_lines_up(tree, size):
    ds = dataset(tree, "eigen_zhou/train_files.txt", frame_ids=("s",), height=size[0], width=size[1])
    for index in (0, 1):  # left target, right target
        for sample in (ds[index], hflip_sample(ds[index])):
            error, wrong_error, valid_fraction = stereo_alignment_errors(sample, tree.depth)
            assert valid_fraction > 0.8
            assert error < 0.03, f"sample {index}: error {error:.4f}"
            assert wrong_error > 4 * error, f"sample {index}: wrong sign {wrong_error:.4f} vs {error:.4f}"


def test_ground_truth_is_full_resolution_uint16_over_256(tree):
    with pytest.warns(UserWarning, match="2 of 6 frames have no ground truth"):
        ds = dataset(
            tree, "eigen_zhou/val_files.txt", (), ground_truth="filter", gt_root=tree.root / "data_depth_annotated"
        )
    assert len(ds) == 4  # frames 1, 2, 3, 5 have ground truth
    sample = ds[3]
    gt_file = tree.root / "data_depth_annotated/train" / KITTI_DRIVE / "proj_depth/groundtruth/image_02/0000000005.png"
    raw = cv2.imread(str(gt_file), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    assert sample["depth_gt"].shape == (1, 64, 208)
    torch.testing.assert_close(sample["depth_gt"][0], torch.from_numpy(raw.astype(np.float32) / 256.0))
    assert set(sample["frames"]) == {"0"}


def test_benchmark_list_keeps_the_eigen_frames_with_ground_truth(tree, tmp_path, capsys):
    output = tmp_path / "eigen_benchmark" / "test_files.txt"
    kept, total = build_benchmark_list(
        tree.root / "splits/eigen/test_files.txt", tree.root / "data_depth_annotated", output
    )
    assert (kept, total) == (4, 8)
    assert output.read_text().splitlines() == [f"{KITTI_FOLDER} {f:010d} l" for f in (1, 2, 3, 5)]
    assert keb_main(["--eigen-test", str(tree.root / "splits/eigen/test_files.txt"), "--gt-root",
                     str(tree.root / "data_depth_annotated"), "--output", str(output)]) == 0  # fmt: skip
    assert "4 of 8" in capsys.readouterr().out


def test_errors_name_the_file_and_line(tmp_path):
    tree = write_kitti_tree(tmp_path / "k", frames=range(4), gt_frames=())
    with pytest.raises(FileNotFoundError, match="KITTI root not found.*nowhere"):
        KittiDataset(tmp_path / "nowhere", "x.txt", 64, 96, [])
    with pytest.raises(FileNotFoundError, match="split file not found.*missing.txt"):
        dataset(tree, "missing.txt")
    (tree.root / "splits" / "empty.txt").write_text("\n")
    with pytest.raises(DatasetError, match="empty.txt is empty"):
        dataset(tree, "empty.txt")
    (tree.root / "splits" / "bad.txt").write_text(f"{KITTI_FOLDER} 1 l\n{KITTI_FOLDER} 2 x\n")
    with pytest.raises(DatasetError, match=r"bad.txt:2: the side must be 'l' or 'r'"):
        dataset(tree, "bad.txt")
    # A missing frame and a corrupt image fail when loaded, naming the file.
    write_split(tree.root / "splits" / "two.txt", [(1, "l"), (2, "l")])
    (tree.root / KITTI_FOLDER / "image_03" / "data" / "0000000001.png").unlink()
    ds = dataset(tree, "two.txt", frame_ids=("s",))
    with pytest.raises(FileNotFoundError, match=r"image_03/data/0000000001\.png"):
        ds[0]
    (tree.root / KITTI_FOLDER / "image_02" / "data" / "0000000002.png").write_bytes(b"\x89PNG garbage bytes")
    with pytest.raises(DatasetError, match=r"cannot decode image .*image_02/data/0000000002\.png"):
        ds[1]
    # A malformed calibration line.
    calib = tree.root / KITTI_DATE / "calib_cam_to_cam.txt"
    lines = calib.read_text().splitlines()
    number = next(i for i, line in enumerate(lines) if line.startswith("P_rect_02")) + 1
    lines[number - 1] = "P_rect_02: 7.2e+02 0.0 6.1e+02 oops"
    calib.write_text("\n".join(lines) + "\n")
    with pytest.raises(CalibrationError, match=rf"calib_cam_to_cam.txt:{number}: expected numbers"):
        dataset(tree, "two.txt")
    lines[number - 1] = "P_rect_02: 7.2e+02 0.0 6.1e+02"
    calib.write_text("\n".join(lines) + "\n")
    with pytest.raises(CalibrationError, match=rf"calib_cam_to_cam.txt:{number}: P_rect_02 needs 12 numbers"):
        dataset(tree, "two.txt")


def test_skip_unreadable_returns_the_next_sample_and_counts(tmp_path):
    tree = write_kitti_tree(tmp_path / "k", frames=range(5), gt_frames=())
    write_split(tree.root / "splits" / "three.txt", [(1, "l"), (2, "l"), (3, "l")])
    (tree.root / KITTI_FOLDER / "image_02" / "data" / "0000000002.png").write_bytes(b"not a png at all")
    ds = dataset(tree, "three.txt", frame_ids=(), skip_unreadable=True)
    first = ds[0]
    with pytest.warns(UserWarning, match=r"skipping unreadable sample 1 .*0000000002\.png.*1 skipped so far"):
        replaced = ds[1]
    assert replaced["index"] == 2 and ds.skipped == 1
    assert first["index"] == 0
    with pytest.warns(UserWarning, match="2 skipped so far"):
        assert [ds[i]["index"] for i in range(len(ds))] == [0, 2, 2] and ds.skipped == 2


def test_jpeg_frames_are_found(tmp_path):
    tree = write_kitti_tree(tmp_path / "k", frames=range(3), gt_frames=(), suffix=".jpg")
    sample = dataset(tree, "eigen_zhou/train_files.txt")[0]
    assert sample["frames"]["s"].shape == (3, 64, 96)


@pytest.fixture(scope="module")
def kitti_run(tree, tmp_path_factory):
    from mixdepth.cli.train import train

    build_benchmark_list(
        tree.root / "splits/eigen/test_files.txt",
        tree.root / "data_depth_annotated",
        tree.root / "splits/eigen_benchmark/test_files.txt",
    )
    out = tmp_path_factory.mktemp("kitti_run")
    overrides = ["data=kitti", f"data.root={tree.root}", "mode=S", "debug=limit", "encoder=convnext_atto",
                 "data.height=64", "data.width=96", "data.batch_size=2", "trainer.max_epochs=1",
                 "trainer.limit_train_batches=2"]  # fmt: skip
    with pytest.warns(UserWarning, match="no ground truth"):
        result = train(compose_config("train", overrides, output_dir=out))
    return out, result


def test_trains_and_evaluates_on_kitti(kitti_run):
    out, result = kitti_run
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["num_images"] == 4  # the KEB frames with ground truth: 1, 2, 3, 5
    assert np.isfinite(metrics["AbsRel"]) and (out / "checkpoints" / "last.ckpt").is_file()


def test_benchmark_config_evaluates_a_checkpoint(kitti_run, tree, tmp_path):
    from mixdepth.cli.eval import run_eval

    out, _ = kitti_run
    overrides = [f"ckpt_path={out / 'checkpoints' / 'last.ckpt'}", "data=kitti_benchmark", f"data.root={tree.root}",
                 "data.num_workers=0", "data.batch_size=2"]  # fmt: skip
    result = run_eval(compose_config("eval", overrides, output_dir=tmp_path))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["num_images"] == 4 and metrics["AbsRel"] == pytest.approx(result["metrics"]["AbsRel"])


def test_loading_benchmark_reports_throughput(capsys):
    from mixdepth.cli.bench_data import bench_data_loading

    result = bench_data_loading(num_workers=0, batch_size=1, batches=1, height=96, width=320)
    assert result["seconds_per_batch"] > 0
    assert result["images_per_s"] == pytest.approx(1 / result["seconds_per_batch"])
    assert result["frames_per_s"] == pytest.approx(4 * result["images_per_s"])
    assert "images/s" in capsys.readouterr().out


def test_a_stereo_partner_of_another_size_is_refused_naming_it(tmp_path):
    # The frames of a sample share one intrinsic matrix: a right image of another size must not be resized silently.
    tree = write_kitti_tree(tmp_path / "k", frames=range(3), gt_frames=())
    right = tree.root / KITTI_FOLDER / "image_03" / "data" / "0000000001.png"
    write_rgb(right, texture(tree.height, tree.width + 20))
    write_split(tree.root / "splits" / "one.txt", [(1, "l")])
    with pytest.raises(DatasetError, match=r"0000000001\.png is 228x64 but .*0000000001\.png is 208x64"):
        dataset(tree, "one.txt", frame_ids=("s",))[0]
