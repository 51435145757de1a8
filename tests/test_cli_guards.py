"""Inputs and outputs of mixdepth-infer and -eval, and typed configuration: clear errors before anything is written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from mixdepth.cli.infer import run_infer
from mixdepth.cli.infer_paths import InferPathError
from mixdepth.cli.train import train
from mixdepth.config import ConfigValueError, check_config, compose_config

REPO = Path(__file__).resolve().parent.parent
TINY = ["debug=limit", "encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "mode=S"]
TINY += ["trainer.max_epochs=1", "trainer.limit_train_batches=1", "data.val_samples=2", "test_after_fit=false"]


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return train(compose_config("train", TINY, output_dir=tmp_path_factory.mktemp("run")))["last_ckpt"]


@pytest.fixture()
def images(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.random.default_rng(0).integers(0, 256, (40, 60, 3), dtype=np.uint8))
    return folder


def _cfg(ckpt, input_path, output, **extra):
    return {"ckpt_path": str(ckpt), "input": None if input_path is None else str(input_path), "output": str(output),
            "device": "cpu", "progress": False, **extra}  # fmt: skip


def test_output_inside_the_input_is_refused(ckpt, images):
    for output in (images, images / "depth"):
        with pytest.raises(InferPathError, match=f"output={output} is inside input={images}"):
            run_infer(_cfg(ckpt, images, output))
    assert sorted(p.name for p in images.iterdir()) == ["a.png"]


def test_existing_outputs_are_kept_unless_overwrite(ckpt, images, tmp_path):
    out = tmp_path / "out"
    run_infer(_cfg(ckpt, images, out))
    before = (out / "a_depth.npy").read_bytes()
    np.save(out / "a_depth.npy", np.zeros(3))
    with pytest.raises(InferPathError, match=r"already holds outputs .*a_depth.png.*overwrite=true"):
        run_infer(_cfg(ckpt, images, out))
    assert np.load(out / "a_depth.npy").shape == (3,)
    run_infer(_cfg(ckpt, images, out, overwrite=True))
    assert (out / "a_depth.npy").read_bytes() == before


def test_no_input_empty_folder_and_tiny_image(ckpt, tmp_path):
    with pytest.raises(InferPathError, match="no input given"):
        run_infer(_cfg(ckpt, None, tmp_path / "out"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(InferPathError, match="holds no file to process"):
        run_infer(_cfg(ckpt, tmp_path / "empty", tmp_path / "out"))
    cv2.imwrite(str(tmp_path / "dot.png"), np.zeros((1, 1, 3), np.uint8))
    result = run_infer(_cfg(ckpt, tmp_path / "dot.png", tmp_path / "out"))
    assert "too small" in result["failures"][str(tmp_path / "dot.png")]
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def _run(module, *args, cwd):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    command = [sys.executable, "-m", module, *args, f"hydra.run.dir={cwd / 'hydra'}"]
    return subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=cwd, env=env)


def test_cli_exit_codes_for_an_empty_folder_and_an_ignored_group(ckpt, tmp_path):
    (tmp_path / "empty").mkdir()
    done = _run("mixdepth.cli.infer", f"ckpt_path={ckpt}", f"input={tmp_path / 'empty'}", cwd=tmp_path)
    assert done.returncode == 2 and "holds no file to process" in done.stderr
    done = _run("mixdepth.cli.eval", f"ckpt_path={ckpt}", "+encoder=resnet18", cwd=tmp_path)
    assert done.returncode != 0 and "does not use the config group or key 'encoder'" in done.stderr


@pytest.mark.parametrize(
    "override, message",
    [
        ("optimizer.lr=abc", "optimizer.lr='abc' must be a number"),
        ("model.alpha_weight=abc", "model.alpha_weight='abc' must be a number"),
        ("optimizer.lr=-1", "optimizer.lr=-1 must be a positive number"),
        ("data.height=32", "data.height must be a multiple of 32 .* at least 64, got 32"),
        ("trainer.max_steps=-5", "trainer.max_steps=-5 must be an integer >= -1"),
    ],
)
def test_wrong_types_and_ranges_are_refused_naming_the_key(override, message, tmp_path):
    with pytest.raises(ConfigValueError, match=message):
        check_config(compose_config("train", [override], output_dir=tmp_path))


def test_trainer_keys_settable_and_debug_wins_over_experiment(tmp_path):
    cfg = compose_config("train", ["trainer.max_steps=7", "trainer.gradient_clip_val=1.0"], output_dir=tmp_path)
    assert cfg.trainer.max_steps == 7 and cfg.trainer.gradient_clip_val == 1.0
    cfg = compose_config("train", ["experiment=synthetic_cpu", "debug=profiler"], output_dir=tmp_path)
    assert cfg.trainer.max_epochs == 1
    check_config(cfg)
