"""The errors of the simulation's parameter files (plant, driver).

Plain Python on purpose: no exception class is defined in a module that is compiled
(``hgs_runtime._accel.COMPILED_MODULES``). A mypyc-compiled subclass of a Python exception
class crashed the garbage collector with mypyc 2.5.0 (see ``tests/test_build.py``); an
error is raised once per bad file, so nothing is gained by compiling it.
"""

from __future__ import annotations

from typing import ClassVar

from hgs_runtime.configuration.yamlfile import ConfigError

__all__ = ["SimConfigError", "PlantConfigError", "DriverConfigError"]


class SimConfigError(ConfigError):
    """A simulation config file is malformed; names the file, the key and what was expected."""

    top_level: ClassVar[str] = "<document>"


class PlantConfigError(SimConfigError):
    """Error in ``config/plant.yaml`` (or another plant parameter file)."""


class DriverConfigError(SimConfigError):
    """Error in ``config/driver.yaml`` (or another driver parameter file)."""
