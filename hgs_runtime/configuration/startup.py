"""What a shell starts from: every file a config names, read once, checked, and frozen.

:func:`start_up` turns a loaded :class:`~.settings.Config` into a :class:`StartUp`: the unit
profile, the protocol (the runtime's DBC and the profile's), the course, the step's parameters
and, for a shell that simulates, the plant and driver parameters, each beside the path it came
from (:class:`Sources`). The live loop, the simulation, the emulator, commissioning and the
replay receive it and read no file of their own; ``hgs check-config`` builds the bundle ``hgs run``
builds from the same config (with the plant and driver files when ``sim.emulate`` is on).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.step import StepParams
from .params import build_params, load_course_for, load_protocol, load_unit_profile
from .profiles import UnitProfile
from .settings import Config, resolve_course_path, resolve_sim_path
from .simfiles import DriverParams, PlantParams, load_driver_params, load_plant_params


@dataclass(frozen=True)
class Sources:
    """The file each part of a :class:`StartUp` came from (None: not read, or given inline)."""

    config: str
    unit: str | None
    dbc: str
    course: str
    plant: str | None
    driver: str | None


@dataclass(frozen=True)
class StartUp:
    """A config and everything read from the files it names (see the module text)."""

    config: Config
    params: StepParams
    profile: UnitProfile | None
    plant: PlantParams | None  # None: a shell that does not simulate (live on a real unit, replay)
    driver: DriverParams | None
    sources: Sources

    def fields(self) -> dict[str, str]:
        """The files it was read from, by part (a start line's fields)."""
        return {f"{part}_file": path for part, path in vars(self.sources).items() if path is not None}

    def models(self) -> tuple[PlantParams, DriverParams]:
        """The plant and driver parameters of a simulating shell."""
        if self.plant is None or self.driver is None:
            raise ValueError("this start-up read no plant or driver file (start_up(..., simulated=True) does)")
        return self.plant, self.driver


def start_up(cfg: Config, *, simulated: bool | None = None, plant: bool | None = None,
             params: StepParams | None = None) -> StartUp:
    """The start-up bundle of ``cfg``. ``simulated`` (default: the config's ``sim.emulate``) reads
    the plant and driver files too; ``plant`` (default: ``simulated``) the plant file alone (the
    commissioning routine's expected wheel response); ``params`` given (a test's, say) is used as
    the step's."""
    simulated = cfg.sim.emulate if simulated is None else simulated
    plant = simulated or bool(plant)
    profile = load_unit_profile(cfg)
    if params is None:
        params = build_params(cfg, load_course_for(cfg), load_protocol(cfg, profile), profile)
    plant_path = str(resolve_sim_path(cfg, cfg.sim.plant)) if plant else None
    driver_path = str(resolve_sim_path(cfg, cfg.sim.driver)) if simulated else None
    return StartUp(
        config=cfg,
        params=params,
        profile=profile,
        plant=load_plant_params(plant_path) if plant_path else None,
        driver=load_driver_params(driver_path) if driver_path else None,
        sources=Sources(config=cfg.source, unit=profile.path if profile else None,
                        dbc=params.protocol.dbc_path, course=str(resolve_course_path(cfg)),
                        plant=plant_path, driver=driver_path),
    )
