"""The package layout: the dependency contract of tests/layer_contract.py holds, catches wrong imports, and
docs/architecture.md describes the folders that exist."""

from __future__ import annotations

import re
import shutil
import textwrap
from pathlib import Path

from layer_contract import LAYERS, check_package

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "mixdepth"


def test_the_package_keeps_the_contract():
    problems = check_package(PACKAGE, conf_dir=ROOT / "conf")
    assert not problems, "dependency contract broken (tests/layer_contract.py):\n" + "\n".join(problems)


def _write(root: Path, files: dict[str, str]) -> Path:
    for name, source in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(source))
    return root


def test_deliberately_wrong_imports_are_caught_and_named(tmp_path):
    package = _write(
        tmp_path / "mixdepth",
        {
            "__init__.py": "",
            "core/__init__.py": "",
            "core/geometry.py": "import math\nimport lightning\n\n\ndef f():\n    from mixdepth.report import plots\n",
            "report/__init__.py": "",
            "report/plots.py": "import matplotlib\n",
            "system.py": "from mixdepth.cli import train\n",
            "cli/__init__.py": "",
            "cli/train.py": "from mixdepth.data import a\n",
            "data/__init__.py": "",
            "data/a.py": "from mixdepth.data.b import thing\n",
            "data/b.py": "import mixdepth.data.a\nfrom mixdepth.report.plots import draw\n",
            "helpers.py": "",
        },
    )
    problems = "\n".join(check_package(package))
    # Lightning in the core, named with file and line:
    assert "mixdepth/core/geometry.py:2: mixdepth.core.geometry (layer core) imports lightning" in problems
    # A lazy import counts too:
    assert "mixdepth/core/geometry.py:6: mixdepth.core.geometry (layer core) imports mixdepth.report.plots" in problems
    # Nothing outside cli may import cli:
    assert "mixdepth/system.py:1: mixdepth.system (layer system) imports mixdepth.cli.train (layer cli)" in problems
    # report reached from the training entry point through data:
    assert (
        "training path reaches mixdepth.report.plots (layer report): mixdepth.cli.train -> mixdepth.data.a -> "
        "mixdepth.data.b -> mixdepth.report.plots" in problems
    )
    assert "mixdepth/data/b.py:2: mixdepth.data.b (layer data) imports mixdepth.report.plots (layer report)" in problems
    assert "import cycle between mixdepth.data.a, mixdepth.data.b" in problems
    assert "mixdepth.helpers" in problems and "belongs to no layer" in problems
    assert "math" not in problems  # the standard library is always allowed


def test_a_wrong_import_injected_into_the_real_package_fails_the_check(tmp_path):
    copy = tmp_path / "mixdepth"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    geometry = copy / "core" / "geometry.py"
    lines = geometry.read_text().splitlines()
    geometry.write_text("\n".join([*lines, "from hydra.utils import instantiate", ""]))
    (copy / "evaluation" / "protocol.py").write_text(
        (copy / "evaluation" / "protocol.py").read_text() + "\nfrom mixdepth.report.figures import save_png\n"
    )
    problems = check_package(copy, conf_dir=ROOT / "conf")
    assert f"mixdepth/core/geometry.py:{len(lines) + 1}: mixdepth.core.geometry (layer core) imports hydra" in (
        "\n".join(problems)
    )
    assert any("mixdepth.evaluation.protocol (layer evaluation) imports mixdepth.report.figures" in p for p in problems)
    assert any(p.startswith("training path reaches mixdepth.report") for p in problems)
    assert len(problems) >= 3


def test_configs_name_no_old_targets(tmp_path):
    conf = _write(tmp_path / "conf", {"variance/old.yaml": "_target_: mixdepth.distribution.VarianceModel\n"})
    problems = check_package(PACKAGE, conf_dir=conf)
    assert problems == [f"{conf / 'variance/old.yaml'}: _target_ mixdepth.distribution.VarianceModel is in no module "
                        "of mixdepth (an old path?)"]  # fmt: skip


def _architecture_folders() -> set[str]:
    text = (ROOT / "docs" / "architecture.md").read_text()
    return set(re.findall(r"`mixdepth/([a-z_]+)/`", text))


def test_architecture_doc_matches_the_folders():
    folders = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    documented = _architecture_folders()
    assert documented == folders, f"docs/architecture.md names {sorted(documented)}, the package has {sorted(folders)}"
    text = (ROOT / "docs" / "architecture.md").read_text()
    for module in re.findall(r"`mixdepth/([a-z_/]+)\.py`", text):
        assert (PACKAGE / f"{module}.py").is_file(), f"docs/architecture.md names mixdepth/{module}.py"
    layer_folders = {prefix.split(".")[0] for prefixes in LAYERS.values() for prefix in prefixes if prefix}
    assert folders <= layer_folders
