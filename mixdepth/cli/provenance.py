"""Where a run came from: the code version, the software and the machine, written as ``provenance.json``.

Two runs of the same command and seed are not always bit-identical across machines (thread counts and kernel
choices differ), and the mixture's boundaries amplify small differences over a long run. A run directory therefore
records what produced it, next to ``config.yaml``: the git commit of the code (and whether the checkout had
uncommitted changes, naming the files), the versions of the libraries the numbers depend on, the host, the thread
count and the accelerator. A resumed run appends its own entry instead of replacing the first one, so the file
tells every machine a run was trained on.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

__all__ = ["PROVENANCE_FILE", "code_version", "collect_provenance", "record_provenance"]

PROVENANCE_FILE = "provenance.json"
PACKAGES = ("torch", "lightning", "kornia", "timm", "hydra-core", "omegaconf", "numpy")
# Enough changed files to recognise the state of a checkout without copying a whole diff into every run.
MAX_CHANGED_FILES = 50


def _git(repo: Path, *args: str) -> str:
    done = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=30, check=True)
    return done.stdout


def code_version(source: Path | None = None) -> dict[str, Any]:
    """The git state of the checkout holding ``source`` (default: this package's folder).

    Returns ``{"commit", "dirty", "changed_files"}`` (``changed_files`` as ``git status --porcelain`` lines, at most
    :data:`MAX_CHANGED_FILES`), or ``{"commit": None, "reason": ...}`` where the code is not tracked by a git
    checkout (an installed wheel, also one installed into a virtual environment inside some checkout, whose commit
    would say nothing about the installed code) or git is missing.
    """
    source = Path(__file__).resolve().parents[1] if source is None else Path(source).resolve()
    try:
        top = Path(_git(source, "rev-parse", "--show-toplevel").strip())
        _git(top, "ls-files", "--error-unmatch", str(source))  # fails where the checkout does not track the code
        commit = _git(top, "rev-parse", "HEAD").strip()
        changed = [line for line in _git(top, "status", "--porcelain").splitlines() if line.strip()]
    except (OSError, subprocess.SubprocessError) as error:
        reason = f"{source} is not tracked by a git checkout, or git is unavailable ({str(error).strip()})"
        return {"commit": None, "reason": reason}
    return {"commit": commit, "dirty": bool(changed), "changed_files": changed[:MAX_CHANGED_FILES]}


def _package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def collect_provenance(source: Path | None = None) -> dict[str, Any]:
    """One entry of ``provenance.json``: start time (UTC), command line as typed, code version, packages, machine."""
    cuda = torch.cuda.is_available()
    return {
        "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        # The interpreter's own command line: "python -m mixdepth.cli.train ..." stays that, where sys.argv would
        # start with the module's file.
        "command": list(getattr(sys, "orig_argv", sys.argv)),
        "code": code_version(source),
        "python": platform.python_version(),
        "packages": _package_versions(),
        "host": platform.node(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "accelerator": torch.cuda.get_device_name(0) if cuda else "cpu",
    }


def record_provenance(output_dir: Path, entry: dict[str, Any]) -> Path:
    """Append ``entry`` to ``output_dir/provenance.json`` (a list: the first start, then one entry per resume).

    Raises:
        ValueError: the existing file is not a list of entries written by this function (it is left untouched).
    """
    path = Path(output_dir) / PROVENANCE_FILE
    entries: list[dict[str, Any]] = []
    if path.is_file():
        try:
            entries = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{path} is not valid JSON ({error}); move it away to start a new record") from error
        if not isinstance(entries, list):
            raise ValueError(f"{path} holds a {type(entries).__name__}, not a list of run entries; move it away")
    entries.append(entry)
    path.write_text(json.dumps(entries, indent=2) + "\n")
    return path
