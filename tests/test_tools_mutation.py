"""The mutation record (tools/mutation): a score stays with the code it was measured on, across a move."""

from __future__ import annotations

import importlib.machinery
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture()
def mutation(tmp_path, monkeypatch):
    loader = importlib.machinery.SourceFileLoader("hgs_tools_mutation", str(ROOT / "tools" / "mutation"))
    spec = importlib.util.spec_from_loader(loader.name, loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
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
    loader = importlib.machinery.SourceFileLoader("hgs_tools_mutation_real", str(ROOT / "tools" / "mutation"))
    spec = importlib.util.spec_from_loader(loader.name, loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    record = module.read_record()
    assert [m for m in module.SAFETY if not module.measured(m, record)] == []
