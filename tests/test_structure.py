"""Tier 1: the structure the code keeps: dependencies point one way (``ui -> operators ->
ikd_addon``), no import circle, no import placed inside a function to hide one, and the zip's
folders hold only what Blender runs. Read from the source, so it needs neither numpy nor bpy."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ikd_addon", "operators", "ui")
LAYER = {"ikd_addon": 0, "operators": 1, "ui": 2}


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def _resolve(module: str, path: Path, node: ast.ImportFrom, known: dict) -> list[str]:
    """The project modules one ``from ... import ...`` names."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    parts = package.split(".") if package else []
    if node.level:
        parts = parts[: len(parts) - node.level + 1] if node.level > 1 else parts
        base = parts + (node.module.split(".") if node.module else [])
    else:
        base = node.module.split(".")
    named = ".".join(base)
    out = []
    for alias in node.names:
        candidate = f"{named}.{alias.name}" if named else alias.name
        out.append(candidate if candidate in known else named)
    return [m for m in out if m in known]


def _type_checking(node: ast.If) -> bool:
    return isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"


def _imports(module: str, path: Path, known: dict) -> tuple[set[str], list[int]]:
    """Module-level project imports, and the lines of imports inside functions."""
    tree = ast.parse(path.read_text())
    top: set[str] = set()
    nested: list[int] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                continue
            inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.ImportFrom):
                names = _resolve(module, path, child, known)
                if names and in_function:
                    nested.append(child.lineno)
                elif not in_function:
                    top.update(names)
            visit(child, inner)

    visit(tree, False)
    return top, nested


def _graph() -> dict[str, set[str]]:
    known = _modules()
    return {m: _imports(m, p, known)[0] for m, p in known.items()}


def test_dependencies_point_one_way():
    wrong = [
        (m, d)
        for m, deps in _graph().items()
        for d in deps
        if LAYER[d.split(".")[0]] > LAYER[m.split(".")[0]]
    ]
    assert not wrong, f"imports against ui -> operators -> ikd_addon: {wrong}"


def test_no_import_circle():
    graph = _graph()
    # A package's __init__ that imports its modules is the package, not a circle through it.
    edges = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def walk(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(edges.get(m, ())):
            if state.get(d) == 1:
                return stack[stack.index(d) :] + [d]
            if d not in state and (found := walk(d)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state:
            circle = walk(m)
            assert circle is None, " -> ".join(circle)


def test_no_project_import_inside_a_function():
    known = _modules()
    hidden = {
        str(p.relative_to(ROOT)): lines
        for m, p in known.items()
        if (lines := _imports(m, p, known)[1])
    }
    assert not hidden, f"imports inside functions: {hidden}"


def test_the_checker_sees_a_circle_and_a_hidden_import(tmp_path, monkeypatch):
    """The checks above bite: a made-up circle and a function-level import are found."""
    pkg = tmp_path / "ikd_addon"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import x\n")
    (pkg / "b.py").write_text("from .a import y\n\ndef f():\n    from . import a\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGES", ("ikd_addon",))
    with pytest.raises(AssertionError, match="ikd_addon.a -> ikd_addon.b -> ikd_addon.a"):
        test_no_import_circle()
    with pytest.raises(AssertionError, match="imports inside functions"):
        test_no_project_import_inside_a_function()


def test_the_extension_holds_no_test_only_module():
    """What only tests, scripts and the bench use lives with them, outside the zip."""
    users: dict[str, set[str]] = {}
    for m, deps in _graph().items():
        for d in deps:
            users.setdefault(d, set()).add(m)
    unused = [m for m, p in _modules().items() if p.name != "__init__.py" and not users.get(m)]
    assert not unused, f"modules nothing in the extension imports: {unused}"
