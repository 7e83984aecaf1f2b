"""Running the ``hgs`` command line from a test."""

from __future__ import annotations

import sys

import structlog

from hgs_runtime import cli

HGS = [sys.executable, "-m", "hgs_runtime.cli"]  # ``hgs`` as a subprocess


def hgs(argv) -> int:
    """``hgs ...`` in this process; structlog is reset afterwards, since ``cli.main``
    binds it to the sys.stderr of the moment (a pytest capture that is closed later)."""
    try:
        return cli.main(list(argv))
    finally:
        structlog.reset_defaults()
