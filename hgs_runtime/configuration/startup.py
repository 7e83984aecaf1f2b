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
from pathlib import Path

from ..core.step import StepParams
from ..logs import get_logger
from .params import build_params, dbc_files, load_course_for, load_protocol, load_unit_profile
from .profiles import UnitProfile, profile_warnings
from .settings import (Config, preset_path, resolve_course_path, resolve_sim_path, shadowed_presets,
                       unit_envelope)
from .simfiles import DriverParams, PlantParams, load_driver_params, load_plant_params


log = get_logger("hgs.config")


@dataclass(frozen=True)
class InForce:
    """What a start line says is in force besides the files: the steering unit's envelope and
    where it came from, whether guidance comes on by itself, presets that shadow shipped ones."""

    envelope: str
    envelope_file: str
    guidance_on_start: str
    preset_shadows: str | None  # None: no preset beside the config shadows a shipped one


@dataclass(frozen=True)
class Sources:
    """The file each part of a :class:`StartUp` came from (None: not read, or given inline), each
    path absolute: what a start line names, a trial's manifest hashes and commissioning keys on."""

    config: str | None  # None: the built-in default alone
    unit: str | None
    dbc: tuple[str, ...]  # the runtime's own DBC, then the unit's (a profile's vendor files)
    course: str
    preset: str | None
    plant: str | None
    driver: str | None

    def files(self) -> dict[str, str]:
        """Each file by part (``dbc``, then ``dbc_2``, ... for the unit's DBCs), the parts not read left out."""
        out = {part: path for part, path in vars(self).items() if isinstance(path, str)}
        for i, path in enumerate(self.dbc):
            out["dbc" if i == 0 else f"dbc_{i + 1}"] = path
        return out


@dataclass(frozen=True)
class StartUp:
    """A config and everything read from the files it names (see the module text)."""

    config: Config
    params: StepParams
    profile: UnitProfile | None
    plant: PlantParams | None  # None: a shell that does not simulate (live on a real unit, replay)
    driver: DriverParams | None
    sources: Sources
    in_force: InForce

    def fields(self) -> dict[str, str]:
        """A start line's fields: the files it was read from, by part, and what is in force."""
        files = {f"{part}_file": path if isinstance(path, str) else "; ".join(path)
                 for part, path in vars(self.sources).items() if path is not None}
        return {**files, **{k: v for k, v in vars(self.in_force).items() if v is not None}}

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
    sources = resolve_sources(cfg, profile, plant=plant, simulated=simulated)
    forced = in_force(cfg, profile)
    warn_at_start(cfg, profile, params.protocol)
    return StartUp(
        config=cfg,
        params=params,
        profile=profile,
        plant=load_plant_params(sources.plant) if sources.plant else None,
        driver=load_driver_params(sources.driver) if sources.driver else None,
        sources=sources,
        in_force=forced,
    )


def resolve_sources(cfg: Config, profile: UnitProfile | None, *, plant: bool, simulated: bool) -> Sources:
    """The files a start-up of ``cfg`` (with its unit ``profile``) reads, the plant file when
    ``plant`` and the driver file when ``simulated``: the one place that says which files a
    config depends on (:func:`start_up`, a trial's manifest, the commissioning key)."""
    def absolute(path) -> str:
        return str(Path(path).resolve())

    source = Path(cfg.source)
    return Sources(
        config=absolute(source) if source.is_file() else None,
        unit=absolute(profile.path) if profile is not None else None,
        dbc=tuple(dict.fromkeys(absolute(f) for f in dbc_files(cfg, profile))),
        course=absolute(resolve_course_path(cfg)),
        preset=absolute(preset_path(cfg)) if preset_path(cfg) is not None else None,
        plant=absolute(resolve_sim_path(cfg, cfg.sim.plant)) if plant or simulated else None,
        driver=absolute(resolve_sim_path(cfg, cfg.sim.driver)) if simulated else None,
    )


def sources_of(cfg: Config, *, simulated: bool | None = None) -> Sources:
    """:func:`resolve_sources` of ``cfg`` for a caller that has no :class:`StartUp` (its unit
    profile read again: from the bytes the start-up read, within one command)."""
    simulated = cfg.sim.emulate if simulated is None else simulated
    return resolve_sources(cfg, load_unit_profile(cfg), plant=simulated, simulated=simulated)


def in_force(cfg: Config, profile: UnitProfile | None) -> InForce:
    """What the start line of ``cfg`` says is in force (see :class:`InForce`)."""
    envelope, envelope_file = (profile.envelope, profile.path) if profile is not None else unit_envelope(cfg)
    shadows = "; ".join(f"{used} (shadows the shipped {shipped})" for used, shipped in shadowed_presets(cfg))
    on_start = ("by itself at start, without a host message (watchdog.enable_on_start: true)"
                if cfg.watchdog.enable_on_start else "on the experiment host's enable request")
    return InForce(envelope=envelope.describe(), envelope_file=str(envelope_file), guidance_on_start=on_start,
                   preset_shadows=shadows or None)


def integrity_warnings(cfg: Config, profile: UnitProfile | None, protocol) -> list[str]:
    """The steering and command messages without a checksum or a counter (staleness is then
    their only integrity check), as ``hgs check-config`` lists them."""
    if profile is not None:
        return profile_warnings(profile, protocol)
    out = []
    for m in (*(protocol.steering_parts or (protocol.steering,)), protocol.command, *protocol.command_extra):
        missing = [what for what, field in (("checksum", m.crc), ("counter", m.counter)) if field is None]
        if missing:
            out.append(f"{cfg.source}: protocol.messages.{m.name}: no {' and no '.join(missing)}")
    return out


def log_start(boot: StartUp) -> None:
    """The start line of a shell that has none of its own (``hgs sim``): the files and what is in force."""
    log.info("started_from", **boot.fields())


def warn_at_start(cfg: Config, profile: UnitProfile | None, protocol) -> None:
    """The warnings every shell gives at its start: a preset beside the config that shadows a
    shipped one, a steering or command message without integrity."""
    for used, shipped in shadowed_presets(cfg):
        log.warning("preset_shadows_shipped", used=str(used), shipped=str(shipped),
                    effect="used instead of the shipped preset of that name")
    for warning in integrity_warnings(cfg, profile, protocol):
        log.warning("message_without_integrity", warning=warning)
