"""The package's structure, read from its sources: no import cycle (not even through an
import inside a function), no import of another module's private names, no function
longer than 80 lines (generated code aside), and no function of the core (the step and its
phases, limits, checker, supervisor, lane, guidance, protocol, course) with a cyclomatic
complexity above 20 (radon's measure)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "hgs_runtime"
GENERATED = {"hgs_runtime._codecs"}
MAX_FUNCTION_LINES = 80
MAX_CORE_COMPLEXITY = 20
CORE = ("step", "frames", "feeds", "lane", "host", "guidance", "watchdog", "supervisor", "command", "limits",
        "checker", "protocol", "course")


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _resolve(importer: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = importer.split(".")
    if not _is_package(importer):
        base = base[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(name: str) -> list[tuple[str, str | None, int]]:
    """(imported module, imported name or None, line) of every import in the module, in
    functions too; a name that is a submodule counts as that module."""
    out = []
    for node in ast.walk(ast.parse(MODULES[name].read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(name, node)
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.append((sub, None, node.lineno) if sub in MODULES else (target, a.name, node.lineno))
    return [(m, n, line) for m, n, line in out if m in MODULES]


def _graph() -> dict[str, set[str]]:
    return {name: {m for m, _, _ in _imports(name) if m != name} for name in MODULES}


def test_no_import_cycle():
    graph = _graph()
    # a package's __init__ re-exports its modules: an edge into it is an edge to what it imports,
    # and a module importing its own package's __init__ (implicitly, as Python does) is not a cycle
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                cycles.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_no_import_of_private_names():
    bad = []
    for name in MODULES:
        for module, imported, line in _imports(name):
            if imported is not None and imported.startswith("_") and not imported.startswith("__") \
                    and module != name:
                bad.append(f"{name} (line {line}): {imported} from {module}")
    assert not bad, "private names imported from another module: " + "; ".join(bad)


@pytest.mark.parametrize("name", sorted(set(MODULES) - GENERATED))
def test_no_function_over_80_lines(name):
    long = [f"{n.name} (line {n.lineno}, {n.end_lineno - n.lineno + 1} lines)"
            for n in ast.walk(ast.parse(MODULES[name].read_text()))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, f"{name}: functions over {MAX_FUNCTION_LINES} lines: {', '.join(long)}"


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n.split(".")[1:2] and n.split(".")[1] in CORE))
def test_core_functions_are_simple(name):
    from radon.complexity import cc_visit

    high = [f"{b.fullname} ({b.complexity})" for b in cc_visit(MODULES[name].read_text())
            if b.complexity > MAX_CORE_COMPLEXITY]
    assert not high, f"{name}: cyclomatic complexity above {MAX_CORE_COMPLEXITY}: {', '.join(high)}"


def test_every_package_is_installed():
    """pyproject.toml lists the packages explicitly: a new package folder must be in the list,
    or an install (not an editable one) leaves it out."""
    import tomllib

    listed = set(tomllib.loads((PKG.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {n for n in MODULES if _is_package(n)}
    assert folders <= listed, f"packages missing from pyproject.toml: {sorted(folders - listed)}"
