"""Steering-unit profiles as the tests use them: one shipped profile loaded once, its command
frames built and read back (by the runtime's codecs and, independently, by cantools on the
unit's own DBC), frames damaged on purpose, a few cycles of the step.

Usage::

    from unitkit import shipped_unit, step_frames

    u = shipped_unit("toyota-lka")             # config/default.yaml with --set unit=toyota-lka (cached)
    u.cfg, u.params, u.profile, u.boot   # the config, step parameters, profile, start-up bundle
    node = u.node()                      # a fresh emulated unit + plant + driver on the course start
    payload, extras = u.command_frames(1.5, True)      # as the command phase encodes them
    raw = u.dbc_raw(payload, extras)     # {message: {signal: raw count}} decoded by cantools
    u.raw_torque(raw)                    # the torque request's signed raw count

Nothing here is cached but the loaded profiles (immutable) and the vendor databases: every
node, state and frame is built fresh per call.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Callable

import cantools

from hgs_runtime.configuration.settings import Config, load_config
from hgs_runtime.configuration.startup import StartUp, start_up
from hgs_runtime.core.command import encode_command, encode_extras, read_back
from hgs_runtime.core.frames import make_frame
from hgs_runtime.core.step import CycleInputs, initial_state, step
from hgs_runtime.sim.node import build_node

REPO = Path(__file__).resolve().parents[1]
UNITS = REPO / "config" / "units"


@dataclass(frozen=True)
class Unit:
    """A shipped profile loaded as ``hgs --set unit=NAME`` loads it."""

    name: str
    cfg: Config
    boot: StartUp  # simulated: the plant and driver files read too

    @property
    def params(self):
        return self.boot.params

    @property
    def profile(self):
        return self.boot.profile

    @property
    def protocol(self):
        return self.boot.params.protocol

    @property
    def layout(self):
        """The command phase's layout (torque, enable or mode request, further messages)."""
        return self.boot.params.tables.command

    @property
    def envelope(self):
        """The envelope the step's checker holds every command to."""
        return self.boot.params.config.command.envelope

    @property
    def torque_field(self):
        c = self.protocol.command
        return c.fields[c.logical.index("torque_request")]

    @property
    def command_codecs(self) -> tuple:
        p = self.protocol
        return (p.command, *p.command_extra)

    @property
    def unit_codecs(self) -> tuple:
        """Every message of the unit's side: steering, then command."""
        return (*self.protocol.steering_parts, *self.command_codecs)

    def node(self, **kwargs):
        """A fresh plant node (emulated unit, vehicle, driver) of this profile."""
        return build_node(self.boot, **kwargs)

    @cached_property
    def db(self):
        """The unit's own DBC file(s), as cantools reads them (no runtime code involved)."""
        return vendor_db(self.profile.dbc)

    def command_frames(self, torque: float, enable: bool, counter: int = 0) -> tuple[bytes, tuple]:
        """The command payload and the further messages' payloads, as the command phase writes
        them (a unit with a lifecycle: enabled is its switch-on request, disabled its idle one)."""
        request = self.layout.mode_on if enable and self.layout.mode_on >= 0 else -1
        return (encode_command(self.layout, torque, enable, counter, request),
                encode_extras(self.layout, enable, counter, request) if self.layout.extras else ())

    def read_back(self, payload: bytes, extras: tuple = ()) -> tuple[float, bool]:
        """(torque, enable) as the runtime's checker reads the frames back."""
        return read_back(self.layout, payload, extras)

    def dbc_raw(self, payload: bytes, extras: tuple = ()) -> dict:
        """{message name: {signal: raw count}} of the command frames, decoded by cantools."""
        out = {}
        for codec, data in zip(self.command_codecs, (payload, *extras)):
            msg = self.db.get_message_by_frame_id(codec.frame_id)
            out[codec.name] = msg.decode(data, decode_choices=False, scaling=False)
        return out

    def raw_torque(self, raw: dict) -> int:
        """The torque request's signed raw count in cantools' decoding (a sign-magnitude pair
        combined: the sign signal's 1 is negative)."""
        c = self.protocol.command
        i = c.logical.index("torque_request")
        value = raw[c.name][c.fields[i].name]
        sign = c.signs[i] if c.signs else ""
        return -value if sign and raw[c.name][sign] else value


@lru_cache(maxsize=None)
def shipped_unit(name: str) -> Unit:
    """The shipped profile ``name`` on config/default.yaml (loaded once; the bundle is immutable)."""
    return load_unit(name)


def load_unit(name: str, *more: str) -> Unit:
    """Profile ``name`` (a shipped name or a path) with further ``--set`` overrides, loaded afresh."""
    cfg = load_config(overrides=[f"unit={name}", *more])
    return Unit(name, cfg, start_up(cfg, simulated=True))


def params_of(name: str, *more: str):
    """(config, step parameters) of profile ``name`` with further overrides, loaded afresh."""
    u = load_unit(name, *more)
    return u.cfg, u.params


@lru_cache(maxsize=None)
def vendor_db(paths: tuple[str, ...]):
    db = cantools.database.Database()
    for path in paths:
        db.add_dbc_file(path)
    return db


# ---------------------------------------------------------------------------
# frames damaged on purpose, a few cycles of the step


def flip_field(data: bytes, field, length: int, bits: int = 1) -> bytes:
    """``data`` with ``bits`` XORed into ``field`` (a checksum's lowest bit, by default)."""
    le = int.from_bytes(data, "little")
    placed, big = field.place(bits)
    if big:
        placed = int.from_bytes(placed.to_bytes(length, "big"), "little")
    return (le ^ placed).to_bytes(length, "little")


def replaced(frames: list, frame_id: int, new: Callable) -> list:
    """``frames`` with the one of ``frame_id`` replaced by ``new(frame)``."""
    return [new(f) if f.arbitration_id == frame_id else f for f in frames]


def with_data(frame, data: bytes):
    return make_frame(frame.arbitration_id, data, frame.dlc, frame.is_extended_id, frame.timestamp)


def step_frames(params, frames: Callable[[int], list], cycles: int = 1):
    """``cycles`` cycles of the step from its initial state, cycle k given ``frames(k)``: the
    final state and each cycle's (outputs, record)."""
    state = initial_state(params)
    outs = []
    for k in range(cycles):
        state, out, rec = step(params, state, CycleInputs(k, frames(k)), k * params.period)
        outs.append((out, rec))
    return state, outs
