"""The architecture, checked: the import layers, no package cycles, no function over 100 lines.

Layers, bottom to top (a module may import its own layer and the ones below it, never above;
module-level and function-level imports alike)::

    foundation   errors util config results
    geometry
    types
    io
    algorithms   fusion registration graph mapping eval vision sim recognition objpose
                 odometry slam uav places   (no cycles among these packages)
    apps
    batch
    cli

This is the import-linter "layers" contract written as a test, so CI needs nothing extra.
"""

from __future__ import annotations

import ast
import collections
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "posekit"

LAYERS: list[set[str]] = [
    {"errors", "util", "config", "results", "<root>"},
    {"geometry"},
    {"types"},
    {"io"},
    {"fusion", "registration", "graph", "mapping", "eval", "vision", "sim", "recognition", "objpose",
     "odometry", "slam", "uav", "places"},
    {"apps"},
    {"batch"},
    {"cli", "__main__"},
]
LAYER_OF = {pkg: k for k, layer in enumerate(LAYERS) for pkg in layer}
ALGORITHMS = LAYERS[4]
#: Inside the foundation: results writes config files, config and util raise posekit errors.
FOUNDATION_ORDER = {"errors": 0, "util": 1, "config": 1, "results": 2, "<root>": 3}


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "<root>"


def _imports(path: Path) -> list[tuple[str, int]]:
    """Every posekit module imported by ``path`` (any depth), with its line."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    module = _module_name(path)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == "posekit"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                if path.name != "__init__.py":
                    base = base[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "posekit":
                found.append((target, node.lineno))
    return found


FILES = sorted(SRC.rglob("*.py"))


def _violations() -> list[str]:
    bad = []
    for path in FILES:
        src = _package(_module_name(path))
        for target, line in _imports(path):
            dst = _package(target)
            if dst == src:
                continue
            where = f"{path.relative_to(SRC.parent)}:{line} imports {target}"
            if LAYER_OF[dst] > LAYER_OF[src]:
                bad.append(f"{where}: layer {LAYER_OF[dst]} from layer {LAYER_OF[src]}")
            elif LAYER_OF[dst] == LAYER_OF[src] == 0 and FOUNDATION_ORDER[dst] > FOUNDATION_ORDER[src]:
                bad.append(f"{where}: foundation module imports one above it")
    return bad


def test_every_package_has_a_layer():
    packages = {_package(_module_name(p)) for p in FILES}
    assert packages <= set(LAYER_OF), f"packages without a layer: {sorted(packages - set(LAYER_OF))}"


def test_no_import_climbs_a_layer():
    bad = _violations()
    assert not bad, "imports that climb a layer:\n" + "\n".join(bad)


def test_algorithm_packages_have_no_cycles():
    graph: dict[str, set[str]] = collections.defaultdict(set)
    for path in FILES:
        src = _package(_module_name(path))
        if src in ALGORITHMS:
            graph[src] |= {d for d in (_package(t) for t, _ in _imports(path)) if d in ALGORITHMS and d != src}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node: str, stack: list[str]) -> bool:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle.extend(stack[stack.index(nxt):] + [node, nxt] if nxt in stack else [node, nxt])
                return True
            if state.get(nxt) is None and visit(nxt, stack + [node]):
                return True
        state[node] = 2
        return False

    for pkg in sorted(graph):
        if state.get(pkg) is None and visit(pkg, []):
            break
    assert not cycle, "algorithm packages import each other in a cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(SRC)))
def test_no_function_over_100_lines(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    long = [f"{n.name} (line {n.lineno}, {n.end_lineno - n.lineno + 1} lines)" for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > 100]
    assert not long, f"{path.relative_to(SRC.parent)}: functions over 100 lines: {long}"


#: Function-level posekit imports that stay, with the reason.
LAZY_IMPORTS = {
    "posekit/batch/executor.py:make_executor": "the Ray executor imports ray, an optional extra",
    # numba is a core dependency, but a broken install (numba built for another numpy) must fall
    # back to the numpy engines: the kernel modules are imported once numba is known to import
    "posekit/registration/compiled.py:kernels": "numba kernels, imported once numba imports",
    "posekit/slam/correlative.py:_kernels": "numba kernels, imported once numba imports",
    "posekit/recognition/esf.py:_kernel": "numba kernels, imported once numba imports",
    "posekit/objpose/distance_field.py:_kernel": "numba kernels, imported once numba imports",
    "posekit/uav/pose_ekf.py:_kernels": "numba kernels, imported once numba imports",
    "posekit/io/registry.py:all_formats": "plugin discovery: the io package finds its format modules",
}


def test_function_level_imports_only_where_allowed():
    """posekit modules are imported at module level, except in a CLI command's ``run`` (one import
    of its job keeps ``posekit -h`` fast) and the optional-dependency cases of ``LAZY_IMPORTS``."""
    allowed_dirs = {"cli"}
    bad = []
    for path in FILES:
        if _package(_module_name(path)) in allowed_dirs:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            if f"{path.relative_to(SRC.parent)}:{fn.name}" in LAZY_IMPORTS:
                continue
            for node in ast.walk(fn):
                relative = isinstance(node, ast.ImportFrom) and bool(node.level)
                from_posekit = isinstance(node, ast.ImportFrom) and (node.module or "").startswith("posekit")
                import_posekit = isinstance(node, ast.Import) and any(a.name.startswith("posekit") for a in node.names)
                if relative or from_posekit or import_posekit:
                    bad.append(f"{path.relative_to(SRC.parent)}:{node.lineno} in {fn.name}()")
    assert not bad, "function-level posekit imports:\n" + "\n".join(sorted(set(bad)))


def test_the_cli_imports_only_jobs_lazily():
    """A CLI module's function-level posekit imports are its job (``posekit.apps`` / ``posekit.batch``):
    everything else it needs is imported at module level, so ``posekit -h`` stays fast only by
    deferring the jobs."""
    bad = []
    for path in FILES:
        if _package(_module_name(path)) != "cli":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                module = node.module or "" if isinstance(node, ast.ImportFrom) else ""
                if module.startswith("posekit") and _package(module) not in ("apps", "batch"):
                    bad.append(f"{path.relative_to(SRC.parent)}:{node.lineno} imports {module}")
    assert not bad, "the CLI imports more than its jobs in functions:\n" + "\n".join(bad)
