"""The import direction of src/uvt, drawn once in docs/architecture.md, holds: no cycles, and every
import goes down the layers (function-level imports count: a lazy import is still a dependency)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"
# Lowest first. A package may import its own modules and anything in a lower layer, nothing beside or above it.
LAYERS = (("core",), ("data",), ("lam", "mvae"), ("policy", "sim"), ("eval",), ("pipeline",), ("sweep",),
          ("report", "analysis", "serve"))
LAYER_OF = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """uvt modules a file imports, anywhere in it (``from uvt.x import y`` counts as uvt.x and uvt.x.y)."""
    tree = ast.parse(path.read_text())
    me = _module_name(path)
    pkg = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("uvt")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:   # relative: resolve against this module's package
                base = pkg.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("uvt"):
                out.add(mod)
                out |= {f"{mod}.{a.name}" for a in node.names}
    return out


def _graph() -> dict[str, set[str]]:
    files = sorted((SRC / "uvt").rglob("*.py"))
    modules = {_module_name(f): f for f in files}
    return {m: {i for i in _imports(f) if i in modules and i != m} for m, f in modules.items()}


def _package(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYER_OF else None


def test_every_uvt_package_has_a_layer():
    pkgs = {p.name for p in (SRC / "uvt").iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert pkgs <= set(LAYER_OF), (
        f"packages without a layer in this test and docs/architecture.md: {pkgs - set(LAYER_OF)}")
    loose = sorted(p.name for p in (SRC / "uvt").glob("*.py") if p.name != "__init__.py")
    assert not loose, f"top-level modules outside every package (give them a package): {loose}"


def test_imports_go_down_the_layers():
    bad = []
    for mod, deps in _graph().items():
        src = _package(mod)
        for dep in deps:
            dst = _package(dep)
            if src is None or dst is None or src == dst:
                continue
            if LAYER_OF[dst] >= LAYER_OF[src]:
                bad.append(f"{mod} -> {dep}")
    assert not bad, "imports that go sideways or up (docs/architecture.md):\n" + "\n".join(sorted(bad))


def test_no_import_cycles():
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


@pytest.mark.parametrize("pkg", ["core"])
def test_the_floor_imports_nothing_above_it(pkg):
    deps = {d for m, ds in _graph().items() if _package(m) == pkg for d in ds}
    assert {_package(d) for d in deps} <= {pkg, None}, sorted(deps)
