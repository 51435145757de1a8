"""``mixdepth-data check``: counts and first offending paths of what the selected splits and mode need; exit code."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from data_trees import KITTI_FOLDER, write_folder_tree, write_kitti_tree

from mixdepth.cli.data_check import main
from mixdepth.data.kitti_benchmark import build_benchmark_list


@pytest.fixture()
def kitti(tmp_path):
    tree = write_kitti_tree(tmp_path / "kitti", frames=range(5), gt_frames=(1, 2, 3))
    build_benchmark_list(
        tree.root / "splits/eigen/test_files.txt",
        tree.root / "data_depth_annotated",
        tree.root / "splits/eigen_benchmark/test_files.txt",
    )
    return tree


def test_a_healthy_tree_passes(kitti, capsys):
    assert main(["check", "data=kitti", f"data.root={kitti.root}", "mode=MS"]) == 0
    out = capsys.readouterr().out
    assert "[train] 6 samples, frames ['0', '-1', '1', 's'], 10 files" in out  # frames 1-3, both sides
    assert "[val] 3 samples" in out and "[test] 3 samples" in out
    assert "OK" in out


def test_missing_and_corrupt_files_are_counted_and_listed(kitti, capsys):
    missing = kitti.root / KITTI_FOLDER / "image_03" / "data" / "0000000004.png"
    corrupt = kitti.root / KITTI_FOLDER / "image_02" / "data" / "0000000002.png"
    missing.unlink()
    corrupt.write_bytes(b"\x89PNG\r\n\x1a\n but then garbage")
    assert main(["check", "data=kitti", f"data.root={kitti.root}", "mode=MS", "--split", "train"]) == 1
    out = capsys.readouterr().out
    assert "[val]" not in out  # only the selected split
    assert "missing: 1, unreadable: 1" in out
    assert f"missing    {missing}" in out and f"unreadable {corrupt}" in out
    # Left frame 2 is read by 1 l, 2 l, 3 l (target or neighbour) and 2 r (stereo partner); right frame 4 by 3 r.
    assert "samples affected: 5" in out
    # Stereo mode needs no temporal neighbours, so right frame 4 is not needed any more.
    assert main(["check", "data=kitti", f"data.root={kitti.root}", "mode=S", "--split", "train"]) == 1
    out = capsys.readouterr().out
    assert "missing: 0, unreadable: 1" in out


def test_a_split_that_cannot_be_built_is_reported(kitti, capsys):
    (kitti.root / "splits/eigen_benchmark/test_files.txt").unlink()
    assert main(["check", "data=kitti", f"data.root={kitti.root}", "--split", "test"]) == 1
    out = capsys.readouterr().out
    assert "[test] cannot build the dataset" in out and "eigen_benchmark/test_files.txt" in out


def test_folder_stereo_needs_right_frames(tmp_path, capsys):
    tree = write_folder_tree(tmp_path / "f", sequences={"a": 3})
    (tree.root / "a" / "right" / "frame_0002.png").unlink()
    assert main(["check", "data=folder", f"data.root={tree.root}", "mode=M"]) == 0
    capsys.readouterr()
    assert main(["check", "data=folder", f"data.root={tree.root}", "mode=S", "--split", "train"]) == 1
    assert "right lacks 1 of the left/ frames" in capsys.readouterr().out


def test_command_line_exit_code(kitti):
    (kitti.root / KITTI_FOLDER / "image_02" / "data" / "0000000003.png").unlink()
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    command = [sys.executable, "-m", "mixdepth.cli.data_check", "check", "data=kitti", f"data.root={kitti.root}",
               "--split", "train", "--no-decode"]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "0000000003.png" in done.stdout and "PROBLEMS FOUND" in done.stdout


# ------------------------------------------------------------------------------------------- the depth-range report
@pytest.fixture(scope="module")
def near_scene(tmp_path_factory):
    """The synthetic street scenes at a fifth of their size: 0.6-15 m, ground-truth median about 2.5 m."""
    from mixdepth.data.synthetic_folder import write_synthetic_folder

    return write_synthetic_folder(tmp_path_factory.mktemp("near") / "tree", samples=4, width=320, world_scale=0.2)


def _check(root, *extra):
    return ["check", "data=folder", f"data.root={root}", "mode=S", "data.height=64", "data.width=320", *extra]


def test_range_report_agrees_with_a_declared_near_range(near_scene, capsys):
    assert main(_check(near_scene)) == 0
    out = capsys.readouterr().out
    assert "expected scene depths [0.6, 15] m" in out and "starts at 3 m" in out
    assert "ground-truth median" in out and "coarse stereo match median" in out
    assert "OUTSIDE" not in out and "WARNING" not in out


def test_range_report_warns_when_the_data_disagrees(near_scene, capsys):
    # The street-scene range for a near scene: both estimates fall outside, and the keys to set are named.
    assert main(_check(near_scene, "data.depth_range=[3.0,75.0]")) == 0  # a warning, not a failed check
    out = capsys.readouterr().out
    assert out.count("OUTSIDE the expected range") == 2
    assert "data.depth_range=[min,max]" in out and "calib.yaml" in out


def test_stereo_sweep_recovers_the_depth_of_a_known_pair():
    from mixdepth.cli.depth_range_check import stereo_sweep_depth
    from mixdepth.data.synthetic import SyntheticDataset

    sample = SyntheticDataset("val", 1, 64, 320, frame_ids=["s"])[0]
    gt_median = float(sample["depth_gt"].median())
    estimate = stereo_sweep_depth(sample, 0.5, 500.0)
    assert abs(math.log(estimate / gt_median)) < math.log(1.5), (estimate, gt_median)


def test_synth_folder_near_scene_lies_in_its_declared_range(tmp_path, capsys):
    from mixdepth.data.calibration import read_folder_calibration
    from mixdepth.data.synthetic_folder import write_synthetic_folder

    root = write_synthetic_folder(tmp_path / "near", samples=4, width=320, scene="near", baseline=0.1)
    calibration = read_folder_calibration(root / "calib.yaml")
    assert calibration.depth_range == (1.0, 5.0) and calibration.baseline == pytest.approx(0.1)
    depth = np.concatenate([np.load(path).ravel() for path in sorted((root / "synthetic" / "depth").glob("*.npy"))])
    assert depth.min() >= 1.0 - 1e-6 and depth.max() <= 5.0 and 1.5 < np.median(depth) < 3.0
    assert main(_check(root)) == 0
    out = capsys.readouterr().out
    assert "expected scene depths [1, 5] m" in out and "OUTSIDE" not in out
    with pytest.raises(ValueError, match="scene"):
        write_synthetic_folder(tmp_path / "other", samples=1, scene="indoor")


def test_synth_folder_refuses_to_overwrite(near_scene):
    from mixdepth.data.synthetic_folder import write_synthetic_folder

    with pytest.raises(FileExistsError, match="calib.yaml"):
        write_synthetic_folder(near_scene, samples=1)
