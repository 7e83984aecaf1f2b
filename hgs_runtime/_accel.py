"""Which variant of the hot modules runs: compiled with mypyc, or pure Python.

The pure-Python modules are the source of truth. ``setup.py`` may compile the modules in
:data:`COMPILED_MODULES` with mypyc (see the README, "Compiled build"); the extension
modules then sit next to the ``.py`` files, and Python would import them in preference.
This module, imported first by the package, decides per process:

* ``HGS_PURE_PYTHON=1`` in the environment: pure Python, whatever is built;
* no compiled build (or an incomplete one): pure Python;
* a compiled build whose recorded source hashes (``_compiled.json``, written by the
  build) do not match the ``.py`` files now: pure Python, with a :class:`StaleBuildWarning`
  -- a compiled module is never used after its source was edited;
* otherwise: the compiled modules.

For pure Python it puts a finder first on ``sys.meta_path`` that loads these modules from
their ``.py`` files, so a stale or unwanted extension module is never imported. The
compiled modules call each other directly, so it is all of them or none.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import sys
import warnings
from pathlib import Path

# module names relative to the package; setup.py reads this list (keep it a literal)
COMPILED_MODULES = (
    "conventions",
    "checker",
    "limits",
    "supervisor",
    "guidance",
    "course",
    "lane",
    "step",
    "sim.plant",
    "sim.driver",
)
BUILD_INFO = "_compiled.json"  # {"sources": {module: sha256 of its .py}, "python": ..., "mypy": ...}

PACKAGE_DIR = Path(__file__).resolve().parent


class StaleBuildWarning(RuntimeWarning):
    """The compiled modules were built from other sources than the ``.py`` files now."""


def source_path(module: str) -> Path:
    return PACKAGE_DIR.joinpath(*module.split(".")).with_suffix(".py")


def source_hashes() -> dict[str, str]:
    return {m: hashlib.sha256(source_path(m).read_bytes()).hexdigest() for m in COMPILED_MODULES}


def _extension_path(module: str) -> Path | None:
    base = source_path(module).with_suffix("")
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        p = base.with_name(base.name + suffix)
        if p.exists():
            return p
    return None


def _decide() -> tuple[str, str]:
    """(variant, reason) with variant "compiled" or "pure"."""
    if os.environ.get("HGS_PURE_PYTHON", "") not in ("", "0"):
        return "pure", "HGS_PURE_PYTHON is set"
    built = [m for m in COMPILED_MODULES if _extension_path(m) is not None]
    if not built:
        return "pure", "no compiled build"
    info_path = PACKAGE_DIR / BUILD_INFO
    try:
        info = json.loads(info_path.read_text())
        recorded = info["sources"]
    except (OSError, ValueError, KeyError, TypeError):
        return "pure", f"compiled modules without a readable {BUILD_INFO} (an interrupted build?)"
    if len(built) != len(COMPILED_MODULES):
        missing = sorted(set(COMPILED_MODULES) - set(built))
        return "pure", f"incomplete compiled build (missing {', '.join(missing)})"
    now = source_hashes()
    stale = [m for m in COMPILED_MODULES if recorded.get(m) != now[m]]
    if stale:
        warnings.warn(
            f"hgs_runtime: the compiled modules are stale (source changed since the build: "
            f"{', '.join(stale)}); using pure Python. Run tools/setup to rebuild, or set "
            f"HGS_PURE_PYTHON=1 to silence this.", StaleBuildWarning, stacklevel=3)
        return "pure", f"stale compiled build ({', '.join(stale)} changed)"
    return "compiled", "mypyc build matches the sources"


class _SourceFirst:
    """Meta path finder: the compiled modules' names load from their ``.py`` files."""

    def __init__(self, package: str):
        self.names = {f"{package}.{m}": source_path(m) for m in COMPILED_MODULES}

    def find_spec(self, fullname, path=None, target=None):
        src = self.names.get(fullname)
        if src is None:
            return None
        return importlib.util.spec_from_file_location(fullname, src)


VARIANT, REASON = _decide()
if VARIANT == "pure" and not any(isinstance(f, _SourceFirst) for f in sys.meta_path):
    sys.meta_path.insert(0, _SourceFirst(__name__.rpartition(".")[0]))


def variant() -> str:
    """"compiled" or "pure", as actually imported (checked on ``hgs_runtime.step``)."""
    from . import step

    return "compiled" if not str(getattr(step, "__file__", "")).endswith(".py") else "pure"


def describe() -> str:
    """One line for benchmark output: which variant runs, and why."""
    return f"{variant()} ({REASON})"


def _pure_python_only():
    """pytest mark for tests that patch module internals (compiled modules call each other
    directly, so a patch is not seen): skipped with the compiled build; tools/test runs them
    with HGS_PURE_PYTHON=1."""
    import pytest

    return pytest.mark.skipif(VARIANT == "compiled", reason="patches module internals, which compiled code "
                              "does not look up; runs with HGS_PURE_PYTHON=1 (tools/test does)")


def __getattr__(name: str):
    if name == "pure_python_only":  # built on first use, so the package never imports pytest itself
        return _pure_python_only()
    raise AttributeError(name)
