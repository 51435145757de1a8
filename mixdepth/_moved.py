"""Old module paths from before the layered layout (issue 10), kept importable as deprecated aliases.

``MOVED`` maps each old module to its new home. Importing an old name (``import mixdepth.propagation``,
``from mixdepth.metrics import edge_entropy``, a Hydra ``_target_: mixdepth.distribution.VarianceModel`` stored in an
old checkpoint, ``python -m mixdepth.train``) imports the new module, binds it under the old name as well (the same
module object, so classes and functions are identical) and emits a :class:`DeprecationWarning` naming the new path.
Submodules follow their package: ``mixdepth.metrics.edges`` is ``mixdepth.evaluation.metrics.edges``.

New code, configs and docs use the new paths; this table only keeps user code and stored checkpoints working.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings

__all__ = ["MOVED", "new_name", "install"]

MOVED = {
    "mixdepth.geometry": "mixdepth.core.geometry",
    "mixdepth.propagation": "mixdepth.core.propagation",
    "mixdepth.photometric": "mixdepth.core.photometric",
    "mixdepth.photometric_context": "mixdepth.core.photometric_context",
    "mixdepth.window_variance": "mixdepth.core.window_variance",
    "mixdepth.distribution": "mixdepth.core.distribution",
    "mixdepth.metrics": "mixdepth.evaluation.metrics",
    "mixdepth.visualize": "mixdepth.viz.colormaps",
    "mixdepth.figures": "mixdepth.report.figures",
    "mixdepth.curves": "mixdepth.report.curves",
    "mixdepth.pointcloud_io": "mixdepth.report.pointcloud_io",
    "mixdepth.tables": "mixdepth.report.tables",
    "mixdepth.tables_layout": "mixdepth.report.tables",
    "mixdepth.train": "mixdepth.cli.train",
    "mixdepth.eval": "mixdepth.cli.eval",
    "mixdepth.infer": "mixdepth.cli.infer",
}


def new_name(name: str) -> str | None:
    """The current module path of the old module ``name`` (or of a submodule of an old package), else None."""
    for old, new in MOVED.items():
        if name == old or name.startswith(old + "."):
            return new + name[len(old) :]
    return None


class _AliasLoader(importlib.abc.Loader):
    """Puts the module at the new path into ``sys.modules`` under the old name."""

    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> None:
        return None  # a throw-away module; exec_module replaces it in sys.modules

    def exec_module(self, module) -> None:
        old = module.__name__
        warnings.warn(f"{old} moved to {self.new}; the old path will be removed", DeprecationWarning, stacklevel=2)
        # The import system returns whatever sys.modules holds under the old name once this returns.
        sys.modules[old] = importlib.import_module(self.new)

    def get_code(self, name: str):
        """Code of the new module, so that ``python -m <old name>`` runs the new entry point."""
        spec = importlib.util.find_spec(self.new)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "get_code"):
            raise ImportError(f"cannot run {name}: no code for {self.new}")
        warnings.warn(f"python -m {name} is now python -m {self.new}", DeprecationWarning, stacklevel=2)
        return spec.loader.get_code(self.new)


class _AliasFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, name: str, path=None, target=None) -> importlib.machinery.ModuleSpec | None:
        new = new_name(name)
        if new is None:
            return None
        found = importlib.util.find_spec(new)
        return None if found is None else importlib.machinery.ModuleSpec(name, _AliasLoader(new), origin=found.origin)


def install() -> None:
    """Register the alias finder once (called by ``mixdepth/__init__.py``)."""
    # First in line: the path finder would otherwise load a submodule of an aliased package (mixdepth.metrics.edges)
    # a second time, under the old name, from the new package's folder.
    if not any(isinstance(finder, _AliasFinder) for finder in sys.meta_path):
        sys.meta_path.insert(0, _AliasFinder())
