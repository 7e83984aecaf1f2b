"""The package is type-checked: mypy over all of ``hgs_runtime`` with the project's settings
(``[tool.mypy]`` of pyproject.toml) reports no error.

The compiled build type-checks its hot modules anyway (mypyc refuses a type error); this holds
the plain modules to the same. mypy is a build requirement (the mypyc compiler), so a venv set
up by tools/setup has it; without it the check is skipped, saying so.
"""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_reports_no_error_in_the_package(monkeypatch):
    try:
        from mypy import api
    except ImportError:
        pytest.skip("mypy is not installed (a build requirement: tools/setup installs it); the package is not type-checked")
    monkeypatch.chdir(ROOT)  # the files of [tool.mypy] (hgs_runtime) and mypy's cache are the checkout's
    stdout, stderr, status = api.run(["--config-file", str(ROOT / "pyproject.toml")])
    report = (stdout + stderr).strip()
    assert status == 0, f"mypy hgs_runtime (exit {status}):\n{report}"
    assert "error:" not in report, report
