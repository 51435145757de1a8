"""Slow end-to-end checks of scale-out and installation: a submitit sweep, a wheel installed into a fresh venv."""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
TINY = ["debug=limit", "encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "mode=S"]
TINY += ["trainer.max_epochs=1", "trainer.limit_train_batches=1", "data.val_samples=2", "data.test_samples=2"]


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", **extra}


@pytest.mark.slow
def test_submitit_local_sweep_runs_two_jobs_to_completion(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    env = _env(PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    command = [sys.executable, "-m", "mixdepth.cli.train", "-m", "hydra/launcher=local", "seed=1,2", *TINY,
               f"hydra.sweep.dir={tmp_path / 'sweep'}"]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=900, cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    for job in ("0", "1"):
        metrics = json.loads((tmp_path / "sweep" / job / "metrics.json").read_text())
        assert metrics["num_images"] == 2
        assert (tmp_path / "sweep" / job / "checkpoints" / "last.ckpt").is_file()
    seeds = {_seed(tmp_path / "sweep" / job) for job in ("0", "1")}
    assert seeds == {1, 2}


def _seed(run_dir: Path) -> int:
    for line in (run_dir / "config.yaml").read_text().splitlines():
        if line.startswith("seed:"):
            return int(line.split(":")[1])
    raise AssertionError(f"no seed in {run_dir / 'config.yaml'}")


@pytest.mark.slow
def test_the_wheel_installs_with_its_configs_and_trains(tmp_path):
    wheels = tmp_path / "wheels"
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", str(REPO), "-w", str(wheels)]
    subprocess.run(build, check=True, capture_output=True, timeout=600, cwd=tmp_path)
    wheel = next(wheels.glob("mixdepth-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    purelib = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()  # fmt: skip
    # The fresh venv sees this environment's packages (torch, lightning, ...) after its own, not this checkout.
    shared = [p for p in {sysconfig.get_paths()["purelib"], *site.getsitepackages()} if Path(p).is_dir()]
    (Path(purelib) / "shared_site.pth").write_text("\n".join(shared) + "\n")
    env = _env(MIXDEPTH_ROOT=str(tmp_path / "work"))
    env.pop("PYTHONPATH", None)
    env.pop("MIXDEPTH_CONFIG_DIR", None)
    subprocess.run([python, "-m", "pip", "install", "--no-deps", str(wheel)], check=True, capture_output=True,
                   timeout=600, env=env)  # fmt: skip
    probe = "import mixdepth.config as c; print(c.__file__); print(c.CONFIG_DIR)"
    where = subprocess.run([python, "-c", probe], check=True, capture_output=True, text=True, env=env, cwd=tmp_path)
    where = where.stdout.split()
    assert where[0].startswith(purelib) and where[1] == str(Path(purelib) / "mixdepth" / "conf")
    (tmp_path / "work").mkdir()
    command = [venv / "bin" / "mixdepth-train", "debug=fdr", "encoder=convnext_atto", "data.height=64",
               "data.width=96", "data.batch_size=2", "mode=S"]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env, cwd=tmp_path / "work")
    assert done.returncode == 0, done.stderr[-3000:]
    assert "run directory:" in done.stdout
