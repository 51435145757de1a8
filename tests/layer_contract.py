"""The dependency contract of the ``mixdepth`` package, and the checker that enforces it (``tests/test_layers.py``).

Every module belongs to exactly one layer (the longest matching prefix in ``LAYERS``). A module may import modules of
its own layer and of the layers listed for it in ``MAY_IMPORT``; nothing else of ``mixdepth``. ``EXTERNAL`` limits
third-party imports where the layer must stay plain. ``TRAINING_ENTRY`` and ``NOT_ON_TRAINING_PATH``: nothing the
training entry point reaches, directly or through other modules, belongs to those layers. Finally the import graph
has no cycles. All ``import`` statements count, also those inside functions (a lazy import is still a dependency).

The training path starts at the training entry point and at every module a Hydra config under ``conf/`` names in a
``_target_`` (Hydra imports those when the training task instantiates the model and data).

``docs/architecture.md`` describes the same layers in prose.
"""

from __future__ import annotations

import ast
import re
import sys
from dataclasses import dataclass
from pathlib import Path

# ------------------------------------------------------------------------------------------------ the contract
# Layer -> module prefixes (dotted, relative to the package root; "" is the package's own __init__).
LAYERS: dict[str, tuple[str, ...]] = {
    "core": ("core",),
    "losses": ("losses",),
    "methods": ("methods",),
    "networks": ("networks",),
    "evaluation": ("evaluation",),
    "data": ("data",),
    "viz": ("viz",),
    "system": ("system", "config", "checkpoint"),
    "report": ("report",),
    "cli": ("cli",),
    "package": ("", "_moved"),
}

# Layer -> the other layers it may import (its own layer is always allowed).
MAY_IMPORT: dict[str, tuple[str, ...]] = {
    "core": (),
    "losses": ("core",),
    "methods": ("core", "losses"),
    "networks": ("core",),
    "evaluation": ("core",),
    "data": ("core",),
    "viz": (),
    "system": ("core", "losses", "methods", "networks", "evaluation", "data", "viz"),
    "report": ("core", "evaluation", "viz", "system"),
    "cli": ("core", "losses", "methods", "networks", "evaluation", "data", "viz", "system", "report"),
    "package": (),
}

# Layer -> the only third-party top-level packages it may import (the standard library is always allowed).
# Layers not listed may import any installed package.
EXTERNAL: dict[str, tuple[str, ...]] = {
    "core": ("torch", "kornia"),
    "losses": ("torch",),
    "methods": ("torch",),
    "package": (),
}

TRAINING_ENTRY = "cli.train"
NOT_ON_TRAINING_PATH = ("report",)
TARGET_PATTERN = re.compile(r"_target_:\s*([\w.]+)")


# ------------------------------------------------------------------------------------------------- the checker
@dataclass(frozen=True)
class Import:
    """One import statement of a module: the mixdepth module (or third-party top-level package) it names."""

    module: str  # the importing module, dotted from the package root ("" for the root __init__)
    target: str  # the imported module, same notation; third-party: its top-level name
    internal: bool
    line: int


def module_names(package_dir: Path) -> dict[str, Path]:
    """Every module of the package at ``package_dir``: ``{dotted name relative to the package: file}``."""
    names = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = list(path.relative_to(package_dir).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def _resolve(package: str, module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """Absolute dotted name of an ``ImportFrom``'s module (handles relative imports)."""
    if not node.level:
        return node.module or ""
    base = f"{package}.{module}" if module else package
    parts = base.split(".")
    parts = parts if is_package else parts[:-1]
    parts = parts[: len(parts) - (node.level - 1)]
    return ".".join(parts + ([node.module] if node.module else []))


def imports_of(package: str, module: str, source: str, known: set[str], is_package: bool = False) -> list[Import]:
    """The imports in ``source`` (module ``module`` of ``package``), mixdepth ones resolved to the module they load:
    ``from package.a import b`` is ``a.b`` when that is a module, else ``a``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [(_resolve(package, module, is_package, node), [alias.name for alias in node.names])]
        else:
            continue
        for name, members in names:
            if name == package or name.startswith(package + "."):
                relative = name[len(package) + 1 :]
                targets = [f"{relative}.{m}" if relative else m for m in members or []]
                submodules = [t for t in targets if t in known]
                for target in submodules or [relative]:
                    found.append(Import(module, target, True, node.lineno))
            elif name and name.split(".")[0] != "__future__":
                found.append(Import(module, name.split(".")[0], False, node.lineno))
    return found


def layer_of(module: str) -> str | None:
    """The layer of a module (longest matching prefix), or None."""
    best, best_length = None, -1
    for layer, prefixes in LAYERS.items():
        for prefix in prefixes:
            matches = module == prefix or (prefix and module.startswith(prefix + "."))
            if matches and len(prefix) > best_length:
                best, best_length = layer, len(prefix)
    return best


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (or a module importing itself)."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []
    counter = [0]

    def visit(node: str) -> None:
        index[node] = low[node] = counter[0]
        counter[0] += 1
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1 or node in graph.get(node, ()):
                cycles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return cycles


def config_targets(conf_dir: Path, package: str, known: set[str]) -> tuple[set[str], list[str]]:
    """The package's modules named by ``_target_`` in the YAML configs under ``conf_dir`` (``a.b.Class`` -> the
    longest prefix that is a module), and a problem line for each target in no module of the package."""
    found, problems = set(), []
    for path in sorted(conf_dir.rglob("*.yaml")):
        for target in TARGET_PATTERN.findall(path.read_text()):
            if target.startswith(package + "."):
                parts = target[len(package) + 1 :].split(".")
                prefixes = [".".join(parts[:n]) for n in range(len(parts), 0, -1)]
                module = next((prefix for prefix in prefixes if prefix in known), None)
                if module is None:
                    problems.append(f"{path}: _target_ {target} is in no module of {package} (an old path?)")
                else:
                    found.add(module)
    return found, problems


def check_package(package_dir: Path, package: str = "mixdepth", conf_dir: Path | None = None) -> list[str]:
    """Every breach of the contract in the package at ``package_dir``, one readable line each (empty: all kept).

    ``conf_dir``: the Hydra configs whose ``_target_`` modules join the training path (None: the entry alone).
    """
    modules = module_names(package_dir)
    known = set(modules)
    stdlib = set(sys.stdlib_module_names)
    problems: list[str] = []
    graph: dict[str, set[str]] = {m: set() for m in modules}

    def show(module: str) -> str:
        return f"{package}.{module}" if module else package

    for module, path in modules.items():
        layer = layer_of(module)
        if layer is None:
            problems.append(f"{show(module)} ({path}) belongs to no layer: add it to LAYERS in tests/layer_contract.py")
            continue
        for item in imports_of(package, module, path.read_text(), known, path.name == "__init__.py"):
            where = f"{path.relative_to(package_dir.parent)}:{item.line}"
            if not item.internal:
                allowed = EXTERNAL.get(layer)
                if allowed is not None and item.target not in stdlib and item.target not in allowed:
                    problems.append(
                        f"{where}: {show(module)} (layer {layer}) imports {item.target}; "
                        f"layer {layer} may import only the standard library and {', '.join(allowed) or 'nothing'}"
                    )
                continue
            if item.target not in known:
                problems.append(f"{where}: {show(module)} imports {show(item.target)}, which is no module")
                continue
            if item.target != module:
                graph[module].add(item.target)
            target_layer = layer_of(item.target)
            if target_layer != layer and target_layer not in MAY_IMPORT[layer]:
                problems.append(
                    f"{where}: {show(module)} (layer {layer}) imports {show(item.target)} (layer {target_layer}); "
                    f"layer {layer} may import only {', '.join(MAY_IMPORT[layer]) or 'nothing'} besides itself"
                )
    roots = {TRAINING_ENTRY} & set(graph)
    if conf_dir is not None:
        targets, target_problems = config_targets(conf_dir, package, known)
        roots |= targets
        problems += target_problems
    if roots:
        reached, todo, via = set(roots), sorted(roots), {}
        while todo:
            current = todo.pop()
            for nxt in graph[current]:
                if nxt not in reached:
                    reached.add(nxt)
                    via[nxt] = current
                    todo.append(nxt)
        for module in sorted(reached):
            if layer_of(module) in NOT_ON_TRAINING_PATH:
                chain, step = [module], module
                while step in via:
                    step = via[step]
                    chain.append(step)
                path_text = " -> ".join(show(m) for m in reversed(chain))
                problems.append(f"training path reaches {show(module)} (layer {layer_of(module)}): {path_text}")
    for cycle in _cycles(graph):
        problems.append(f"import cycle between {', '.join(show(m) for m in cycle)}")
    return problems
