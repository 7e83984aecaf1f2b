"""The hot-path rules of the compiled modules, checked on their sources (AST).

The modules in ``hgs_runtime._accel.COMPILED_MODULES`` are compiled with mypyc. What
mypyc cannot compile natively turns into a generic call into the interpreter, so in
these modules:

1. the first docstring line says the module is compiled and points to these rules;
2. a function of ``math`` is called only as ``math.f(x)`` and only where mypyc has a
   native version of it (``NATIVE_MATH``); never through a local alias or ``from math
   import``;
3. ``round()`` is not called (``limits.quantise`` rounds natively, below 2**52);
4. a module-level constant (an UPPER_CASE name) is declared ``Final`` (an ordinary module
   name is a dict lookup on every read: 38 ns against 30 ns per read of a float in a compiled
   loop, mypyc 2.4.1, 2026-12-25). A member of an enum is read as ``Enum.MEMBER`` where the
   enum is defined in a compiled module (1.3 ns, as fast as a ``Final`` alias); an alias
   (``OK: Final = RejectReason.NONE``) is kept only for an enum of a plain-Python module,
   whose member is a generic attribute read (68 ns against 1.3 ns per read);
5. a named tuple is built by position (``tuple.__new__``) only in the two functions made
   for it, whose argument lists are held to the tuple's fields below; every other record
   and state is a class with keyword-only fields.

Exceptions are listed in ``ALLOWED`` with the reason; a new one needs a reason too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from hgs_runtime import _accel
from hgs_runtime.core.frames import Frame
from hgs_runtime.core.step import RECORD_FIELDS

PKG = Path(_accel.__file__).resolve().parent
NATIVE_MATH = {"sin", "cos", "tan", "sqrt", "exp", "log", "floor", "ceil", "fabs", "pow", "copysign", "isinf",
               "isnan", "pi", "e", "inf", "nan", "tau"}
# (module, function, name): why it stays
ALLOWED = {
    ("course.locator", "*", "math.atan2"): "no native atan2; one call per arc projection",
    ("course.pieces", "*", "math.atan2"): "no native atan2; one call per arc projection",
    ("course.pieces", "*", "math.hypot"): "built once per course, not per cycle",
    ("course.geometry", "*", "math.hypot"): "built once per course, not per cycle",
    ("course.geometry", "*", "math.atan2"): "built once per course, not per cycle",
    ("course.geometry", "*", "math.radians"): "built once per course, not per cycle",
    ("course.geometry", "*", "math.isfinite"): "input checks while a course is built",
    ("core.limits", "quantise", "round"): "only for |x| >= 2**52 steps, NaN and inf (as round() raises)",
    ("core.conventions", "*", "math.fmod"): "wrap_angle's branch for an angle outside (-3pi, 3pi]",
    ("core.conventions", "*", "math.atan2"): "heading helpers used at the edges, not per cycle",
    ("core.conventions", "*", "math.isfinite"): "the property test's reference (is_finite is the hot one)",
    ("core.conventions", "*", "math.degrees"): "unit helpers at the edges",
    ("core.conventions", "*", "math.radians"): "unit helpers at the edges",
    ("sim.plant", "*", "math.atan"): "the tyre model's slip angle: one call per RK4 stage",
    ("sim.plant", "*", "math.atan2"): "plant set-up and the sideslip, not in the RK4 loop",
    ("sim.plant", "*", "math.isfinite"): "parameter checks while a plant is built",
    ("sim.plant", "*", "math.tanh"): "the friction model: one call per RK4 stage",
    ("sim.driver", "*", "math.atan2"): "the driver's far-point angle: once per cycle",
    ("sim.driver", "*", "math.atan"): "the driver's far-point angle: once per cycle",
    ("sim.driver", "*", "math.tanh"): "the driver's saturation: once per cycle",
    ("sim.driver", "*", "math.isfinite"): "parameter checks",
    ("sim.node", "*", "math.isfinite"): "built once",
    ("sim.driver", "_expm", "math.log2"): "the driver model's set-up (matrix exponential), not per cycle",
    ("sim.driver", "_prepare", "math.expm1"): "the driver model's set-up, not per cycle",
    ("sim.lockstep", "*", "math.isfinite"): "the summary after a run",
    ("sim.lockstep", "simulate", "round"): "the number of cycles, once per run",
}
POSITIONAL_BUILDERS = {("core.frames", "make_frame"), ("core.step", "cycle_record")}
# (module, name): why a module constant is not Final
NOT_FINAL = {
    ("course.pieces", "_GL3"): "mypyc (2.4) leaves a Final tuple of tuples unset at import (NameError)",
    ("course.pieces", "_GL5"): "the same",
}


def _tree(module: str) -> ast.Module:
    return ast.parse(_accel.source_path(module).read_text(), filename=str(_accel.source_path(module)))


def _functions(tree: ast.Module) -> list[tuple[str, ast.AST]]:
    """Every node with the name of the function it is in ('' at module level)."""
    out: list[tuple[str, ast.AST]] = []

    def visit(node: ast.AST, where: str) -> None:
        for child in ast.iter_child_nodes(node):
            out.append((where, child))
            visit(child, child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else where)

    visit(tree, "")
    return out


def _allowed(module: str, func: str, name: str) -> bool:
    return (module, func, name) in ALLOWED or (module, "*", name) in ALLOWED


MODULES = [m for m in _accel.COMPILED_MODULES if m != "_codecs"]  # (generated; test_protocol checks it)


@pytest.mark.parametrize("module", _accel.COMPILED_MODULES)
def test_first_docstring_line_says_compiled(module):
    doc = ast.get_docstring(_tree(module)) or ""
    assert doc.splitlines()[0].startswith("Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py)"), \
        f"{module}: the first docstring line must say it is compiled (and point to the hot-path rules)"
    assert "hot-path rules" in doc.splitlines()[0]


@pytest.mark.parametrize("module", MODULES)
def test_math_only_natively_and_never_aliased(module):
    bad = []
    for func, node in _functions(_tree(module)):
        if isinstance(node, ast.ImportFrom) and node.module == "math":
            bad.append(f"line {node.lineno}: from math import ...")
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Attribute) \
                and isinstance(node.value.value, ast.Name) and node.value.value.id == "math" \
                and node.value.attr not in ("pi", "e", "inf", "nan", "tau"):
            bad.append(f"line {node.lineno}: an alias of math.{node.value.attr}")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                and isinstance(node.func.value, ast.Name) and node.func.value.id == "math":
            name = f"math.{node.func.attr}"
            if node.func.attr not in NATIVE_MATH and not _allowed(module, func, name):
                bad.append(f"line {node.lineno} ({func or 'module'}): {name} has no native version")
    assert not bad, f"{module}: " + "; ".join(bad)


@pytest.mark.parametrize("module", MODULES)
def test_no_round(module):
    bad = [f"line {node.lineno} ({func})" for func, node in _functions(_tree(module))
           if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "round"
           and not _allowed(module, func, "round")]
    assert not bad, f"{module}: round() in " + ", ".join(bad)


def _is_final(annotation) -> bool:
    node = annotation.value if isinstance(annotation, ast.Subscript) else annotation
    return (isinstance(node, ast.Name) and node.id == "Final") or (
        isinstance(node, ast.Attribute) and node.attr == "Final")


@pytest.mark.parametrize("module", MODULES)
def test_module_constants_are_final(module):
    bad = []
    for node in _tree(module).body:
        if isinstance(node, ast.Assign):
            names = [t.id for t in node.targets if isinstance(t, ast.Name)]
            bad += [f"{n} (line {node.lineno})" for n in names
                    if n.isupper() and n != "__all__" and (module, n) not in NOT_FINAL]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if node.target.id.isupper() and not _is_final(node.annotation):
                bad.append(f"{node.target.id} (line {node.lineno})")
    assert not bad, f"{module}: module constants not declared Final: {', '.join(bad)}"


def _compiled_enums() -> set[str]:
    """The enum classes defined in the compiled modules."""
    return {node.name for m in MODULES for node in _tree(m).body if isinstance(node, ast.ClassDef)
            and any(isinstance(b, ast.Name) and b.id in ("IntEnum", "Enum", "IntFlag") for b in node.bases)}


@pytest.mark.parametrize("module", MODULES)
def test_members_of_compiled_enums_are_not_aliased(module):
    """``X: Final = Mode.FAULT`` buys nothing where ``Mode`` is compiled (rule 4); the member is read as it is."""
    enums = _compiled_enums()
    bad = [f"{node.target.id} (line {node.lineno})" for node in _tree(module).body
           if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
           and isinstance(node.value, ast.Attribute) and isinstance(node.value.value, ast.Name)
           and node.value.value.id in enums]
    assert not bad, f"{module}: aliases of a compiled enum's members: {', '.join(bad)}"


def test_the_compiled_enums_are_found():
    assert {"Mode", "State", "Fault", "Inhibit", "Violation", "CourseStatus"} <= _compiled_enums()


def _builds_by_position(node) -> bool:
    f = node.func if isinstance(node, ast.Call) else None
    if isinstance(f, ast.Attribute) and f.attr == "__new__" and isinstance(f.value, ast.Name) and f.value.id == "tuple":
        return True
    return isinstance(f, ast.Name) and f.id in ("TUPLE_NEW", "_tnew")


@pytest.mark.parametrize("module", MODULES)
def test_named_tuples_are_built_by_position_only_where_checked(module):
    tree = _tree(module)
    bad = []
    for func, node in _functions(tree):
        if isinstance(node, ast.Call) and _builds_by_position(node) and (module, func) not in POSITIONAL_BUILDERS:
            bad.append(f"line {node.lineno} ({func or 'module'})")
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Attribute) and node.value.attr == "__new__" \
                and isinstance(node.value.value, ast.Name) and node.value.value.id == "tuple" \
                and not any(isinstance(t, ast.Name) and t.id == "TUPLE_NEW" for t in node.targets):
            bad.append(f"line {node.lineno}: an alias of tuple.__new__")
    assert not bad, f"{module}: a tuple built by position: {', '.join(bad)}"


def _function(module: str, name: str) -> ast.FunctionDef:
    return next(n for n in ast.walk(_tree(module)) if isinstance(n, ast.FunctionDef) and n.name == name)


def _tuple_built(fn: ast.FunctionDef) -> list[str]:
    call = next(n for n in ast.walk(fn) if isinstance(n, ast.Call) and _builds_by_position(n))
    return [e.id for e in call.args[1].elts]


def test_cycle_record_takes_and_places_every_field_by_name():
    fn = _function("core.step", "cycle_record")
    params = [a.arg for a in fn.args.kwonlyargs]
    assert not fn.args.args, "cycle_record takes keyword arguments only"
    assert tuple(params) == RECORD_FIELDS
    assert tuple(_tuple_built(fn)) == RECORD_FIELDS


def test_make_frame_places_every_field_by_name():
    fn = _function("core.frames", "make_frame")
    assert tuple(_tuple_built(fn)) == Frame._fields
    assert sorted(a.arg for a in fn.args.args) == sorted(Frame._fields)
