"""mixdepth-infer: outputs for images of mixed sizes and formats, failures reported by name, intrinsics, PLY."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from mixdepth.checkpoint import CheckpointError
from mixdepth.cli.infer import _report, image_intrinsics, load_image, run_infer
from mixdepth.cli.train import train
from mixdepth.config import compose_config
from mixdepth.report.pointcloud_io import read_ply

TINY = ["debug=limit", "encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "mode=S"]
TINY += ["trainer.max_epochs=1", "trainer.limit_train_batches=1", "data.val_samples=2", "test_after_fit=false"]
SIZES = {"small.png": (50, 70), "large.jpg": (120, 200), "wide.jpeg": (33, 161)}


@pytest.fixture(scope="module")
def mixture_ckpt(tmp_path_factory):
    out = tmp_path_factory.mktemp("infer_run")
    result = train(compose_config("train", [*TINY, "model=mixture"], output_dir=out))
    return result["last_ckpt"]


@pytest.fixture(scope="module")
def baseline_ckpt(tmp_path_factory):
    """An untrained baseline saved in mixdepth's checkpoint format (only the outputs' presence is checked)."""
    out = tmp_path_factory.mktemp("baseline")
    cfg = compose_config("train", [*TINY, "model=baseline"], output_dir=out)
    system = instantiate(cfg.system)
    config = OmegaConf.to_container(cfg, resolve=True)
    path = out / "baseline.ckpt"
    torch.save({"state_dict": system.state_dict(), "mixdepth": {"config": config, "method": "BaselineMethod"}}, path)
    return str(path)


@pytest.fixture()
def image_dir(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for name, (h, w) in SIZES.items():
        assert cv2.imwrite(str(folder / name), rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
    return folder


def _cfg(ckpt, input_path, output, **extra):
    return {"ckpt_path": str(ckpt), "input": str(input_path), "output": str(output), "device": "cpu",
            "progress": False, **extra}  # fmt: skip


def test_outputs_for_mixed_sizes_and_formats(mixture_ckpt, image_dir, tmp_path):
    out = tmp_path / "out"
    result = run_infer(_cfg(mixture_ckpt, image_dir, out, ply=True, ply_binary=True))
    assert result["failures"] == {}
    for name, (h, w) in SIZES.items():
        stem = name.split(".")[0]
        depth_png = cv2.imread(str(out / f"{stem}_depth.png"), cv2.IMREAD_UNCHANGED)
        depth = np.load(out / f"{stem}_depth.npy")
        assert depth_png.dtype == np.uint16 and depth_png.shape == (h, w)
        assert depth.dtype == np.float32 and depth.shape == (h, w)
        assert np.all(depth > 0) and np.all(np.isfinite(depth))
        np.testing.assert_array_equal(depth_png, np.clip(np.round(depth * 256), 0, 65535).astype(np.uint16))
        for suffix in ("depth_color", "alpha", "uncertainty"):
            assert cv2.imread(str(out / f"{stem}_{suffix}.png")).shape == (h, w, 3), suffix
        uncertainty = np.load(out / f"{stem}_uncertainty.npy")
        assert uncertainty.shape == (h, w) and np.all(uncertainty >= 0)
        points, colors = read_ply(out / f"{stem}.ply")
        assert points.shape == (h * w, 3) and colors.shape == (h * w, 3)
        np.testing.assert_allclose(points[:, 2], depth.reshape(-1), rtol=1e-6)  # z is the depth, row-major
        # Colours are the input pixels (BGR on disk, RGB in the PLY).
        rgb = cv2.imread(str(image_dir / name))[..., ::-1].reshape(-1, 3)
        np.testing.assert_array_equal(colors, rgb)


def test_inference_options_reach_the_outputs(mixture_ckpt, image_dir, tmp_path):
    # Component 2 wherever alpha reaches 0.01 (all but everywhere) against eq. 14: one checkpoint, two selections.
    run_infer(_cfg(mixture_ckpt, image_dir / "small.png", tmp_path / "plain"))
    run_infer(_cfg(mixture_ckpt, image_dir / "small.png", tmp_path / "first", inference={"alpha_threshold": 0.01}))
    plain, first = (np.load(tmp_path / folder / "small_depth.npy") for folder in ("plain", "first"))
    assert not np.array_equal(plain, first)
    with pytest.raises(CheckpointError, match="not inference options"):
        run_infer(_cfg(mixture_ckpt, image_dir / "small.png", tmp_path / "bad", inference={"alpha_weight": 2.0}))


def test_single_file_with_given_intrinsics(mixture_ckpt, image_dir, tmp_path):
    out = tmp_path / "single"
    result = run_infer(_cfg(mixture_ckpt, image_dir / "small.png", out, ply=True, ply_binary=False, fx=100.0))
    assert list(result["outputs"]) == [str(image_dir / "small.png")]
    depth = np.load(out / "small_depth.npy")
    points, _ = read_ply(out / "small.ply")
    # Pixel (u, v) = (69, 0): x = (u - cx) z / fx with cx = (W - 1) / 2 = 34.5; fy = fx, cy = 24.5.
    z = depth[0, 69]
    np.testing.assert_allclose(points[69], [(69 - 34.5) * z / 100.0, (0 - 24.5) * z / 100.0, z], rtol=1e-5)


def test_bad_files_are_named_and_the_rest_is_processed(mixture_ckpt, image_dir, tmp_path, capsys):
    (image_dir / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n this is not really a png")
    (image_dir / "notes.txt").write_text("not an image")
    result = run_infer(_cfg(mixture_ckpt, image_dir, tmp_path / "out"))
    assert sorted(result["failures"]) == sorted([str(image_dir / "broken.png"), str(image_dir / "notes.txt")])
    assert "cannot read image" in result["failures"][str(image_dir / "broken.png")]
    assert "not an image file" in result["failures"][str(image_dir / "notes.txt")]
    assert len(result["outputs"]) == len(SIZES)
    assert (tmp_path / "out" / "large_depth.png").is_file()
    assert _report(result) == 1
    err = capsys.readouterr().err
    assert "broken.png" in err and "notes.txt" in err
    skipped = run_infer(_cfg(mixture_ckpt, image_dir, tmp_path / "out2", skip_non_images=True))
    assert list(skipped["failures"]) == [str(image_dir / "broken.png")]


def test_baseline_writes_no_mixture_maps(baseline_ckpt, image_dir, tmp_path):
    out = tmp_path / "base"
    result = run_infer(_cfg(baseline_ckpt, image_dir / "large.jpg", out))
    assert result["failures"] == {}
    names = sorted(p.name for p in out.iterdir())
    assert names == ["large_depth.npy", "large_depth.png", "large_depth_color.png"]


def test_missing_checkpoint_and_input(tmp_path, image_dir, mixture_ckpt):
    with pytest.raises(CheckpointError, match="not found"):
        run_infer(_cfg(tmp_path / "nope.ckpt", image_dir, tmp_path / "out"))
    with pytest.raises(FileNotFoundError, match="input not found"):
        run_infer(_cfg(mixture_ckpt, tmp_path / "no_such_dir", tmp_path / "out"))
    command = [sys.executable, "-m", "mixdepth.cli.infer", f"ckpt_path={tmp_path / 'nope.ckpt'}",
               f"input={image_dir}", f"output={tmp_path / 'out'}", f"hydra.run.dir={tmp_path / 'hydra'}"]  # fmt: skip
    # This checkout's mixdepth, not whichever one is installed (the command runs outside the repository).
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parent.parent), os.environ.get("PYTHONPATH", "")]),
    }
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert done.returncode == 2
    assert "checkpoint not found" in done.stderr and "nope.ckpt" in done.stderr


def test_intrinsics_defaults():
    # KITTI's own camera at its own size (independent numbers from the KITTI calibration).
    K = image_intrinsics(375, 1242)
    np.testing.assert_allclose(K, [[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]], atol=1e-9)
    half = image_intrinsics(188, 621)  # fx scales with the width, fy with the height
    assert half[0, 0] == pytest.approx(721.5377 / 2) and half[1, 1] == pytest.approx(721.5377 * 188 / 375)
    trained = {"data": {"normalized_intrinsics": [1.0, 2.0, 0.5, 0.5]}}
    np.testing.assert_allclose(image_intrinsics(10, 20, train_config=trained), [[20, 0, 9.5], [0, 20, 4.5], [0, 0, 1]])
    np.testing.assert_allclose(image_intrinsics(10, 20, fy=7.0, cx=3.0), [[7, 0, 3], [0, 7, 4.5], [0, 0, 1]])
    with pytest.raises(ValueError, match="together with cx"):
        image_intrinsics(10, 20, cx=3.0)


def test_load_image_errors(tmp_path):
    gray = tmp_path / "gray.png"
    cv2.imwrite(str(gray), np.full((4, 5), 77, np.uint8))
    assert load_image(gray).shape == (4, 5, 3)
    with pytest.raises(ValueError, match="not an image file"):
        load_image(tmp_path / "model.ckpt")
