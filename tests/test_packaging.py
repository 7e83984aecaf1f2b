"""Packaging: what a wheel holds beside the modules, and how an editable install is made.

The shipped ``config/`` and ``dbc/`` folders go into a wheel as ``hgs_runtime/_shipped/``
(``setup.py``'s ``BuildPy``), where an installed package's :func:`~hgs_runtime.configuration.settings.config_dir`
finds them. The packages are found where their names put them below the checkout's root, so
an editable install is that root on ``sys.path`` (a ``.pth`` file) and setuptools prints no
notice about an import finder at every set-up.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PURE = {**os.environ, "HGS_PURE_PYTHON": "1"}


def _shipped_sources() -> list[Path]:
    return sorted(f.relative_to(ROOT) for top in ("config", "dbc") for f in (ROOT / top).rglob("*")
                  if f.is_file() and "__pycache__" not in f.parts)


def test_a_built_package_holds_every_shipped_file_where_config_dir_looks(tmp_path):
    lib = tmp_path / "lib"
    done = subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(lib)], cwd=ROOT,
                          env=PURE, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    shipped = lib / "hgs_runtime" / "_shipped"
    for rel in _shipped_sources():
        assert (shipped / rel).read_bytes() == (ROOT / rel).read_bytes(), rel
    assert (ROOT / "config" / "units" / "sensodrive.yaml").relative_to(ROOT) in _shipped_sources()
    # the built package, imported away from the checkout, loads its default config from there
    probe = ("import hgs_runtime.cli, hgs_runtime.configuration.settings as c; cfg = c.load_config(); "
             "print(c.config_dir()); print(cfg.protocol.dbc); print(cfg.unit)")
    run = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True,
                         env={**PURE, "PYTHONPATH": str(lib)})
    assert run.returncode == 0, run.stderr
    config_dir, dbc, unit = run.stdout.split()
    assert Path(config_dir) == shipped / "config"
    assert Path(dbc) == shipped / "dbc" / "hgs_eps.dbc" and Path(unit) == shipped / "config" / "units" / "reference.yaml"


def test_the_packages_are_where_their_names_put_them():
    """No package mapped from another folder: that would make setuptools install an editable
    checkout through an import finder, with its notice at every set-up."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert tool.get("package-dir", {}) == {"": "."}
    for name in tool["packages"]:
        assert (ROOT / Path(*name.split(".")) / "__init__.py").is_file(), name


@pytest.mark.slow
def test_an_editable_install_prints_nothing(tmp_path):
    """pip, quiet, as tools/setup calls it (pure Python, no dependencies: the set-up's own part),
    on a copy of the checkout: no line of output, and the install is a path entry."""
    src = tmp_path / "src"
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        if (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, src / rel)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                    "--upgrade", "pip"], check=True, capture_output=True)  # as tools/setup: the pip that shows backend warnings
    done = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                           "--no-deps", "-e", str(src)], env=PURE, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    ours = [ln for ln in (done.stdout + done.stderr).splitlines()
            if ln.strip() and not ln.startswith("WARNING: Location ")]  # the machine's pip index settings
    assert ours == []
    pth = list(venv.glob("lib/python*/site-packages/__editable__.hgs_runtime-*.pth"))
    assert len(pth) == 1 and pth[0].read_text().strip() == str(src)
