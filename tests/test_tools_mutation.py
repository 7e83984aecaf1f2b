"""tools/mutation: the record (a score stays with the code it was measured on, across a move) and
the test selection each module's mutants run against."""

from __future__ import annotations

import importlib.machinery
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def load_tool(name: str):
    """tools/mutation as a module of its own (``name``)."""
    loader = importlib.machinery.SourceFileLoader(name, str(ROOT / "tools" / "mutation"))
    spec = importlib.util.spec_from_loader(loader.name, loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


@pytest.fixture()
def mutation(tmp_path, monkeypatch):
    module = load_tool("hgs_tools_mutation")
    monkeypatch.setattr(module, "ROOT", tmp_path)
    monkeypatch.setattr(module, "RECORD", tmp_path / "record.txt")
    return module


BEFORE = '''"""A phase."""
from __future__ import annotations

from .limits import Limits
from .course import (Course,
                     Locator)


def clamp(value: float, limits: Limits) -> float:
    from math import copysign  # an import inside the code is code
    return copysign(min(abs(value), limits.max_torque), value)
'''


def write(root: Path, module: str, text: str) -> None:
    path = root / "hgs_runtime" / f"{module}.py"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def test_fingerprint_ignores_top_level_imports_docstrings_and_comments_only(mutation):
    moved = BEFORE.replace("from .limits import Limits", "from .limits import Limits  # same package") \
                  .replace("from .course import (Course,\n                     Locator)",
                           "from ..course import Course, Locator")
    assert mutation.fingerprint(moved) == mutation.fingerprint(BEFORE)
    reworded = BEFORE.replace('"""A phase."""', '"""A phase of the core (hgs_runtime.core)."""') \
                     .replace("# an import inside the code is code", "# (comments are never mutated)")
    assert mutation.fingerprint(reworded) == mutation.fingerprint(BEFORE)
    assert mutation.fingerprint(BEFORE.replace("min(", "max(")) != mutation.fingerprint(BEFORE)
    assert mutation.fingerprint(BEFORE.replace("from math import copysign", "from cmath import copysign")) \
        != mutation.fingerprint(BEFORE)


def test_a_moved_module_keeps_its_score_and_a_changed_one_is_stale(mutation, tmp_path, monkeypatch):
    monkeypatch.setattr(mutation, "SAFETY", ("limits", "clamp"))
    write(tmp_path, "limits", "MAX = 5.0\n")
    write(tmp_path, "clamp", BEFORE)
    mutation.write_record({"limits": (mutation.source_fingerprint("limits"), 1.0),
                           "clamp": (mutation.source_fingerprint("clamp"), 0.96)})
    assert mutation.stale_modules(measured_only=True) == []

    (tmp_path / "hgs_runtime" / "clamp.py").unlink()           # moved into core/, its imports adjusted
    write(tmp_path, "core/clamp", BEFORE.replace("from .course", "from ..course"))
    monkeypatch.setattr(mutation, "SAFETY", ("limits", "core/clamp"))
    assert mutation.stale_modules(measured_only=True) == []
    mutation.write_record(mutation.read_record())
    assert mutation.read_record()["core/clamp"] == (mutation.source_fingerprint("core/clamp"), 0.96)
    assert "clamp" not in mutation.read_record()

    write(tmp_path, "core/clamp", BEFORE.replace("min(", "max("))
    assert mutation.stale_modules(measured_only=True) == ["core/clamp"]


def test_the_record_holds_a_score_for_every_safety_module():
    module = load_tool("hgs_tools_mutation_real")
    record = module.read_record()
    assert [m for m in module.SAFETY if not module.measured(m, record)] == []


# the files that hold the rules written against surviving mutants (once tests/test_mutation_*.py, each
# of which joined every module's selection): every recorded score was measured with all of them
SURVIVOR_RULES = ["tests/test_command.py", "tests/test_feeds.py", "tests/test_guidance.py", "tests/test_host.py",
                  "tests/test_lane.py", "tests/test_lifecycle.py", "tests/test_limits_checker.py", "tests/test_step.py",
                  "tests/test_watchdog.py", "tests/test_schemes.py"]


def test_every_module_runs_its_own_tests_and_every_rule_written_against_a_survivor():
    module = load_tool("hgs_tools_mutation_selection")
    assert sorted(module.MODULE_TESTS) == sorted(module.TARGETS)
    left_out = {m: sorted({*module.MUTATION_TESTS, *module.MODULE_TESTS[m], *SURVIVOR_RULES,
                           *(str(p.relative_to(ROOT)) for p in (ROOT / "tests").glob("test_mutation_*.py"))}
                          - set(module.selection(m)))
                for m in module.TARGETS}
    assert {m: files for m, files in left_out.items() if files} == {}
    assert module.MODULE_TESTS["core/command"] == ["tests/test_command.py"]
    assert module.MODULE_TESTS["protocol/schemes"] == ["tests/test_schemes.py"]


def test_every_test_file_the_selection_names_exists():
    """selection() leaves out a file that is not there: a file renamed or folded into another would
    drop out of every selection unseen."""
    module = load_tool("hgs_tools_mutation_files")
    named = {*module.MUTATION_TESTS, *module.SURVIVOR_RULES, *(f for fs in module.MODULE_TESTS.values() for f in fs)}
    assert sorted(f for f in named if not (ROOT / f).is_file()) == []


def test_the_selection_is_the_shared_tests_the_modules_own_and_the_rules_once_each(mutation, tmp_path, monkeypatch):
    """In that order, each file once, a file not there left out, and no file that is not named
    (a tests/test_mutation_*.py joins only when listed)."""
    (tmp_path / "tests").mkdir()
    for name in ("shared", "own", "rules", "other", "test_mutation_unlisted"):
        (tmp_path / "tests" / f"{name}.py").write_text("", encoding="utf-8")
    monkeypatch.setattr(mutation, "MUTATION_TESTS", ["tests/shared.py", "tests/gone.py"])
    monkeypatch.setattr(mutation, "MODULE_TESTS", {"core/a": ["tests/own.py", "tests/shared.py"],
                                                   "core/b": ["tests/other.py"]})
    monkeypatch.setattr(mutation, "SURVIVOR_RULES", ["tests/rules.py", "tests/own.py"])
    assert mutation.selection("core/a") == ["tests/shared.py", "tests/own.py", "tests/rules.py"]
    assert mutation.selection("core/b") == ["tests/shared.py", "tests/other.py", "tests/rules.py", "tests/own.py"]
    assert mutation.selection("core/c") == ["tests/shared.py", "tests/rules.py", "tests/own.py"]
