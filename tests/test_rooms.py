"""The package's rooms and the imports allowed between them, as each package's ``__init__`` states them.

Every import of a module of hgs_runtime, at the top or inside a function, counts. A room is a
subpackage (``core``, ``configuration``, …) or a top-level module (``logs``, ``_accel``, …).
"""

from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "hgs_runtime"

def room(module: str) -> str:
    first = module.split(".")[0] if module else "__init__"
    return "__init__" if first in ("", "__version__") else first


# the top-level modules, which have no __init__ to say it: room -> the rooms it may import
TOP_LEVEL = {"logs": set(), "progress": set(), "files": set(), "values": set(), "_accel": {"core"}, "_codecs": {"protocol"},
             "__init__": {"_accel"}}


def may_import(package: Path) -> set[str] | None:
    """The rooms a package's ``__init__`` says it may import (its "May import:" paragraph; the
    names in double backticks), None for "every room"."""
    text = ast.get_docstring(ast.parse((package / "__init__.py").read_text(encoding="utf-8"))) or ""
    paragraph = next((p for p in text.split("\n\n") if p.startswith("May import:")), "")
    assert paragraph, f"{package.name}/__init__.py: no 'May import:' paragraph"
    if "every room" in paragraph:
        return None
    return {room(name.split(".")[0]) for name in paragraph.split("``")[1::2]}


ALLOWED = {**TOP_LEVEL, **{init.parent.name: may_import(init.parent) for init in PKG.glob("*/__init__.py")}}

def module_name(path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(PKG).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts = parts[:-1]
    return ".".join(parts), is_package


def imported(path: Path) -> set[str]:
    """The modules of hgs_runtime ``path`` imports (names below hgs_runtime), wherever in the file."""
    name, is_package = module_name(path)
    here = name.split(".") if name else []
    package = here if is_package else here[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[:len(package) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
            if node.module:
                found.add(target)
            else:
                found.update(f"{target}.{a.name}".strip(".") for a in node.names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("hgs_runtime."):
            found.add(node.module.removeprefix("hgs_runtime."))
        elif isinstance(node, ast.Import):
            found.update(a.name.removeprefix("hgs_runtime.") for a in node.names if a.name.startswith("hgs_runtime."))
    return found


def import_graph() -> dict[str, set[str]]:
    """Every module of the package (``""`` for its ``__init__``) and the modules it imports."""
    return {module_name(path)[0]: imported(path) for path in PKG.rglob("*.py")}


def edges() -> set[tuple[str, str]]:
    """(module, imported module) for every import across two rooms."""
    return {(name or "__init__", target) for name, targets in import_graph().items() for target in targets
            if room(name) != room(target)}


def test_every_import_across_rooms_is_allowed():
    wrong = sorted((a, b) for a, b in edges() if ALLOWED[room(a)] is not None and room(b) not in ALLOWED[room(a)])
    assert wrong == [], "imports across rooms that the room map does not allow:\n" + "\n".join(
        f"  {a} -> {b}" for a, b in wrong)


# the rooms that read files, or whose modules do: what the core must never reach
READERS = {"configuration", "files"}


def reached_from_core(graph: dict[str, set[str]]) -> set[str]:
    """Every module the core's modules import, directly or through the rooms they import."""
    reached, todo = set(), [m for m in graph if room(m) == "core"]
    while todo:
        module = todo.pop()
        if module not in reached:
            reached.add(module)
            todo.extend(graph.get(module, ()))
    return reached


READING = ("open(", "read_text(", "read_bytes(", "file_text(", "file_bytes(", "import yaml", "load_file(",
           "add_dbc_file(", "np.load(", "LogReader(")


def reads_files(module: str) -> bool:
    """Whether a module's source opens, reads or parses a file itself (the calls that do)."""
    path = PKG.joinpath(*module.split("."))
    source = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    text = source.read_text(encoding="utf-8") if source.is_file() else ""
    return any(word in text for word in READING)


def test_the_core_reads_no_file_nor_reaches_a_module_that_does():
    """Nothing the core imports, directly or through protocol, course and values, reads a file
    or imports the configuration (which reads them)."""
    reached = reached_from_core(import_graph())
    assert {room(m) for m in reached} <= {"core", "protocol", "course", "values", "_codecs"}, sorted(reached)
    assert sorted(m for m in reached if room(m) in READERS or reads_files(m)) == []


def test_the_reading_scan_sees_the_modules_that_read():
    assert reads_files("configuration.yamlfile") and reads_files("configuration.dbc_files") and reads_files("files")
    assert not reads_files("core.step") and not reads_files("values")


def test_every_room_is_in_the_map_and_says_what_lives_there():
    rooms = {room(module_name(p)[0]) for p in PKG.rglob("*.py")}
    assert rooms == set(ALLOWED), rooms ^ set(ALLOWED)
    for init in PKG.glob("*/__init__.py"):
        text = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
        assert not text.startswith("May import"), f"{init.relative_to(PKG.parent)}: first say what lives there"
        assert set(ALLOWED[init.parent.name] or ()) <= set(ALLOWED), init


def test_no_two_modules_share_a_file_name():
    names = Counter(p.name for p in PKG.rglob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    assert [n for n, count in names.items() if count > 1] == []


# rooms that import each other, and why: the core's vocabulary (its conventions: SI units and
# ISO 8855 signs, written once) is what protocol and course are written in, and the core steps
# their codecs and projections; the generated codecs use protocol's integrity tables
TWO_WAY = {
    frozenset({"core", "course"}): "course uses core.conventions; the core projects onto the course",
    frozenset({"core", "protocol"}): "protocol.schema uses core.conventions (UNIT_TO_SI); the core runs the codecs",
    frozenset({"_codecs", "protocol"}): "the generated codecs use protocol.integrity; protocol loads them",
}


def test_no_two_rooms_import_each_other_but_the_cores_vocabulary():
    pairs = {(room(a), room(b)) for a, b in edges()}
    two_way = {frozenset(p) for p in pairs if p[::-1] in pairs}
    assert two_way <= set(TWO_WAY), sorted(tuple(sorted(p)) for p in two_way - set(TWO_WAY))
    assert set(TWO_WAY) <= two_way, f"no longer two-way (delete from TWO_WAY): {set(TWO_WAY) - two_way}"
