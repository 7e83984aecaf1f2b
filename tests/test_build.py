"""The build is the same on every machine: a pinned toolchain, a lock, a build record naming it.

And the crash that an unpinned toolchain once brought (mypyc 2.5.0 compiled a subclass of a
Python exception class so that the garbage collector crashed on it) is kept as a reproducer
that runs against whichever mypyc this venv has, while the project keeps every exception
class out of its compiled modules, so the crash cannot reach it even with that release.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import json
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

from hgs_runtime import _accel

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "lock.txt"
BUILD_IN = ROOT / "requirements" / "build.in"


def _pins(lines) -> dict[str, str]:
    """name -> version of the ``name==version`` lines (names normalised as pip does)."""
    out = {}
    for line in lines:
        m = re.match(r"^([A-Za-z0-9_.-]+)==([^\s;\\]+)", line.strip())
        if m:
            out[re.sub(r"[-_.]+", "-", m.group(1)).lower()] = m.group(2)
    return out


def _setup_module():
    spec = importlib.util.spec_from_file_location("hgs_setup_under_test", ROOT / "setup.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # setup() itself runs only as __main__
    return module


# --------------------------------------------------------------------------------------
# the pins


def test_the_build_requirements_name_the_locked_toolchain():
    requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    build = _pins(requires)
    assert set(build) == {"setuptools", "mypy"}, f"every build requirement pinned exactly, got {requires}"
    locked = _pins(LOCK.read_text().splitlines())
    toolchain = _pins(BUILD_IN.read_text().splitlines())
    for name, version in build.items():
        assert toolchain[name] == version, f"requirements/build.in pins {name} {toolchain[name]}, pyproject {version}"
        assert locked[name] == version, f"requirements/lock.txt has {name} {locked[name]}, pyproject {version}"
    assert locked["pip"] == toolchain["pip"]


def test_every_locked_package_is_pinned_with_hashes():
    text = LOCK.read_text()
    blocks = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 2)[2])
    pinned = [b for b in blocks if "==" in b.split("\n", 1)[0]]
    assert len(pinned) >= 40, "the lock holds the runtime, test and build packages"
    for b in pinned:
        assert "--hash=sha256:" in b, f"no hash for {b.splitlines()[0]}"
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    locked = _pins(text.splitlines())
    for dep in deps:
        name = re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.-]+", dep).group(0)).lower()
        assert name in locked, f"{name} (a dependency in pyproject.toml) is not in requirements/lock.txt"


def test_the_lock_says_how_it_is_regenerated():
    assert "tools/lock" in LOCK.read_text().splitlines()[1]
    assert (ROOT / "tools" / "lock").stat().st_mode & 0o111


# --------------------------------------------------------------------------------------
# the build record and its toolchain


@pytest.mark.skipif(_accel.VARIANT != "compiled", reason="no compiled build in use")
def test_the_build_record_names_its_toolchain_and_version_prints_it():
    tools = _accel.build_record()["toolchain"]
    assert set(tools) == {"mypy", "setuptools", "cc", "python"}
    import mypy.version

    assert tools["mypy"] == mypy.version.__version__
    assert tools["python"] == sys.version
    out = subprocess.run([sys.executable, "-m", "hgs_runtime.cli", "--version"], capture_output=True,
                         text=True, check=True).stdout
    assert out.count("\n") == 1
    assert f"compiled (mypyc {tools['mypy']}, setuptools {tools['setuptools']}, {tools['cc']}" in out


def test_version_names_a_pure_build_and_why():
    out = subprocess.run([sys.executable, "-m", "hgs_runtime.cli", "--version"], capture_output=True, text=True,
                         check=True, env={**_env(), "HGS_PURE_PYTHON": "1"}).stdout
    assert out.startswith("hgs_runtime ") and "pure Python (HGS_PURE_PYTHON is set)" in out


def _env():
    import os

    return dict(os.environ)


def _fake_inplace_build(root: Path, setup, toolchain: dict) -> None:
    """Beside copies of the compiled sources: empty 'extension modules' and a build record."""
    import importlib.machinery

    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    for src in setup.SOURCES:
        target = root / src
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / src, target)
        target.with_name(target.stem + suffix).write_bytes(b"")
    (root / f"native__mypyc{suffix}").write_bytes(b"")
    (root / "hgs_runtime" / "_compiled.json").write_text(json.dumps(
        {"variant": "compiled", "sources": setup._hashes(), "python": sys.version, "toolchain": toolchain,
         "native": "native__mypyc"}))


@pytest.mark.skipif(importlib.util.find_spec("mypy") is None, reason="no mypy in this venv")
def test_an_inplace_build_by_another_toolchain_is_rebuilt(tmp_path, monkeypatch, capsys):
    setup = _setup_module()
    now = setup.toolchain()
    assert set(now) == {"mypy", "setuptools", "cc", "python"} and now["cc"]
    monkeypatch.setattr(setup, "ROOT", tmp_path)
    monkeypatch.setattr(setup, "PKG", tmp_path / "hgs_runtime")
    _fake_inplace_build(tmp_path, setup, now)
    assert setup._fresh_inplace_build(), "the same sources and toolchain: kept"
    for key in ("mypy", "setuptools", "cc"):
        _fake_inplace_build(tmp_path, setup, {**now, key: f"{now[key]} (another)"})
        assert not setup._fresh_inplace_build(), f"built with another {key}: rebuilt"
        assert "another toolchain" in capsys.readouterr().err
    _fake_inplace_build(tmp_path, setup, None)  # a record of before the toolchain was recorded
    assert not setup._fresh_inplace_build()


# --------------------------------------------------------------------------------------
# the crash, and the project's side of it


def test_no_compiled_module_defines_an_exception_class():
    """Exception classes live in plain Python: mypyc 2.5.0 compiled a subclass of a Python exception
    class into one the garbage collector crashes on (the reproducer below)."""
    found = []
    for name in _accel.COMPILED_MODULES:
        module = importlib.import_module(f"hgs_runtime.{name}")
        found += [f"{name}.{n}" for n, obj in vars(module).items()
                  if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == module.__name__]
    assert not found, f"exception classes in compiled modules: {found}"


REPRO_BASE = '''
class BaseConfigError(ValueError):
    """A plain (not compiled) exception class with an attribute."""

    def __init__(self, key: str) -> None:
        self.key = key
        super().__init__(key)
'''
REPRO_COMPILED = '''
from errbase import BaseConfigError


class SubError(BaseConfigError):
    """Compiled by mypyc: a subclass of the plain exception class."""
'''
REPRO_RUN = '''
import gc
import errsub

kept = []
for i in range(2000):
    try:
        raise errsub.SubError("k" * (i % 7))
    except ValueError as e:
        kept.append(e)  # exception -> traceback -> frame -> exception: a cycle for the collector
    if i % 100 == 0:
        kept.clear()
        gc.collect()
print("survived")
'''


@pytest.mark.skipif(importlib.util.find_spec("mypyc") is None, reason="no mypyc in this venv")
@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
def test_mypyc_compiled_subclass_of_a_python_exception_survives_the_collector(tmp_path):
    """The reproducer: with mypyc 2.4.1 it prints 'survived'; with 2.5.0 the process dies of SIGSEGV
    in the garbage collector. A release that crashes here is not one to build hgs_runtime with."""
    import mypy.version

    for name, text in (("errbase.py", REPRO_BASE), ("errsub.py", REPRO_COMPILED), ("run.py", REPRO_RUN)):
        (tmp_path / name).write_text(textwrap.dedent(text))
    built = subprocess.run([sys.executable, "-m", "mypyc", "errsub.py"], cwd=tmp_path, capture_output=True,
                           text=True, timeout=600)
    assert built.returncode == 0, f"mypyc {mypy.version.__version__} did not compile the reproducer:\n{built.stdout}{built.stderr}"
    assert list(tmp_path.glob("errsub.*.so")), "no extension module was built"
    ran = subprocess.run([sys.executable, "-X", "faulthandler", "run.py"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    crash = f"signal {-ran.returncode} ({signal.Signals(-ran.returncode).name})" if ran.returncode < 0 else ""
    assert ran.returncode == 0 and "survived" in ran.stdout, (
        f"mypyc {mypy.version.__version__} crashes the garbage collector on a compiled subclass of a Python "
        f"exception class (the mypyc 2.5.0 crash): exit {ran.returncode} {crash}\n{ran.stderr[-2000:]}")
