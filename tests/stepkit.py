"""A test rig around the pure control step: frames from SI values, one cycle at a time.

Usage::

    from stepkit import Rig

    rig = Rig()                                    # config/default.yaml (chapter4, hg-normal)
    rig = Rig(overrides=["watchdog.lane_change_rearm_s=2"])
    rig.vehicle.offset = 1.0                       # 1 m left of the centreline
    c = rig.run()                                  # steering + vehicle frames, one cycle
    c.torque, c.enable                             # decoded from the command frame on the bus
    c.sup_state, c.fault, c.inhibit                # State / Fault / Inhibit of the cycle
    c.record.e_y_m, c.outputs.events               # the cycle record, the step's outputs
    rig.state                                      # the StepState after the cycle
    rig.run_for(1.0)                               # 120 cycles of the same

Each cycle the rig sends, unless told otherwise, one steering-unit frame (from
``rig.steer``), the vehicle-state frames (from ``rig.vehicle``, placed on the
course by station and lateral offset, all with the cycle's sequence value) and,
when ``rig.control`` is not None, one control frame. Counters, CRCs and sequence
values are produced with the protocol's own codecs, the way the plant node does.

Builders (``steering_frame``, ``vehicle_frames``, ``control_frame``,
``command_frame``, ``error_frame``) return :class:`hgs_runtime.core.step.Frame` objects
for hand-built cycles: ``rig.run(frames=[...])`` sends exactly those,
``rig.run(extra=[...])`` adds them to the regular ones. A ``corrupt`` argument
(``"crc"`` or ``"dlc"``) damages a frame; ``advance=False`` keeps the rig's
counter where it was (as if the damaged frame had not been sent by the unit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Iterable, Sequence

import pytest
import yaml

from hgs_runtime.configuration.settings import ConfigError, config_dir, load_config
from hgs_runtime.protocol import MessageCodec, RejectReason
from hgs_runtime.configuration.params import build_params
from hgs_runtime.core.step import CycleInputs, CycleOutputs, CycleRecord, Frame, StepState, initial_state, step
from hgs_runtime.core.supervisor import Fault, Inhibit, State


@lru_cache(maxsize=16)
def _params(overrides: tuple[str, ...]):
    return build_params(load_config(overrides=list(overrides)))


def params_for(overrides: Iterable[str] = ()):
    """StepParams of ``config/default.yaml`` with ``--set``-style overrides (cached)."""
    return _params(tuple(overrides))


def reference_steering_inline(raw: dict) -> tuple[dict, dict]:
    """A config's data ``raw`` without a unit profile, the reference profile's steering message
    mapped in its own protocol section instead; that section's ``signals`` and ``messages``, for
    the test to map the rest."""
    profile = yaml.safe_load((config_dir() / "units" / "reference.yaml").read_text())
    raw["unit"] = None
    sig, msg = raw["protocol"]["signals"], raw["protocol"]["messages"]
    sig["steering"] = dict(profile["signals"]["steering"])
    msg["EPS_Status"] = dict(profile["messages"]["EPS_Status"])
    return sig, msg


def config_error(overrides: Iterable[str]) -> ConfigError:
    """The error ``load_config`` refuses ``config/default.yaml`` with under ``overrides`` (the
    test fails when it takes them)."""
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=list(overrides))
    return ei.value


# ---------------------------------------------------------------------------
# values the rig sends


@dataclass
class SteeringValues:
    driver_torque: float = 0.0  # N·m
    wheel_angle: float = 0.0  # rad
    wheel_rate: float = 0.0  # rad/s
    motor_torque: float = 0.0  # N·m
    unit_state: int = 1  # READY

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class VehicleValues:
    """Vehicle placed relative to the course: station along the centreline, lateral
    offset (+ left), yaw relative to the centreline tangent (+ left). With ``moving``
    the station advances by ``speed · period`` after each cycle. ``xy`` (x, y, yaw)
    overrides the course placement with absolute coordinates."""

    station: float = 100.0
    offset: float = 0.0
    yaw_rel: float = 0.0
    speed: float = 60.0 / 3.6
    yaw_rate: float = 0.0
    sideslip: float = 0.0
    turn_signal: int = 0
    moving: bool = True
    xy: tuple[float, float, float] | None = None


@dataclass
class ControlValues:
    enable_request: int = 1
    preset: int = 1  # index into control.presets: 0 manual, 1 hg-normal, 2 hg-strong, 3 automated
    fault_reset: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


# ---------------------------------------------------------------------------
# one cycle's result


@dataclass
class Cycle:
    inputs: CycleInputs
    outputs: CycleOutputs
    record: CycleRecord
    state: StepState  # the state after the cycle
    torque: float  # decoded from the command payload
    enable: bool  # decoded from the command payload

    @property
    def command(self) -> bytes:
        return self.outputs.command

    @property
    def sup_state(self) -> State:
        return State(self.record.state)

    @property
    def fault(self) -> Fault:
        return Fault(self.record.fault)

    @property
    def inhibit(self) -> Inhibit:
        return Inhibit(self.record.inhibit)

    @property
    def event_names(self) -> list[str]:
        return [e[0] for e in self.outputs.events]

    def events_named(self, name: str) -> list[dict]:
        return [e[1] for e in self.outputs.events if e[0] == name]


# ---------------------------------------------------------------------------


def _flip_crc(codec: MessageCodec, payload: bytes) -> bytes:
    """Invert the CRC field's bits (found by encoding with and without them)."""
    n = codec.length
    assert codec.crc is not None, f"{codec.name} has no CRC"
    placed, big = codec.crc.place(codec.crc.mask)
    if big:
        placed = int.from_bytes(placed.to_bytes(n, "big"), "little")
    le = int.from_bytes(payload, "little") ^ placed
    return le.to_bytes(n, "little")


def command_payload(codec: MessageCodec, torque: float, enable: bool, counter: int) -> bytes:
    """A torque command's payload as a controller encodes it with ``codec`` (its enable, where it has one)."""
    vals = [0.0] * len(codec.logical)
    vals[codec.logical.index("torque_request")] = torque
    if "enable" in codec.logical:
        vals[codec.logical.index("enable")] = 1.0 if enable else 0.0
    return codec.encode(vals, counter)


def overridden(defaults: dict, values: dict, what: str) -> dict:
    """``defaults`` with ``values`` in their place (each a key of ``defaults``: a misspelt one fails)."""
    unknown = set(values) - set(defaults)
    assert not unknown, f"unknown {what} values {unknown}"
    return {**defaults, **values}


class Rig:
    """Holds params and state of the step and builds its input frames."""

    def __init__(self, overrides: Iterable[str] = (), params=None):
        self.params = params if params is not None else params_for(overrides)
        self.protocol = self.params.protocol
        self.period = self.params.period
        self.course = self.params.course
        self.state = initial_state(self.params)
        self.cycle = 0  # index of the next cycle
        self.steer = SteeringValues()
        self.vehicle = VehicleValues()
        self.control: ControlValues | None = None
        self.steer_counter = 0
        self.ctrl_counter = 0
        self.veh_counters = [0] * len(self.protocol.vehicle)
        self.seq = 0
        self.foreign_counter = 0
        self.cycles: list[Cycle] = []

    # -- time ---------------------------------------------------------------
    @property
    def t(self) -> float:
        """Nominal time of the next cycle."""
        return self.cycle * self.period

    def cycles_in(self, seconds: float) -> int:
        return int(round(seconds / self.period))

    # -- frame builders -----------------------------------------------------
    def _counter(self, codec: MessageCodec, attr_value: int, counter: int | None) -> int:
        mod = codec.counter_modulus() or 1
        return (attr_value if counter is None else counter) % mod

    def _frame(self, codec: MessageCodec, vals: dict, own_counter: int, counter: int | None, advance: bool,
               corrupt: str | None, *sequence: int) -> tuple[Frame, int]:
        """A frame of ``codec`` carrying ``vals``, with ``counter`` (None: the rig's ``own_counter``
        for the message), damaged as ``corrupt`` says; and the rig's counter for the message's next
        frame (one on with ``advance``)."""
        c = self._counter(codec, own_counter, counter)
        payload = codec.encode([vals[n] for n in codec.logical], c, *sequence)
        if advance and codec.counter is not None:
            own_counter = (c + 1) % codec.counter_modulus()
        payload, dlc = self._damage(codec, payload, corrupt)
        return Frame(codec.frame_id, payload, dlc, codec.is_extended), own_counter

    @staticmethod
    def _damage(codec: MessageCodec, payload: bytes, corrupt: str | None) -> tuple[bytes, int]:
        if corrupt is None:
            return payload, codec.length
        if corrupt == "crc":
            bad = _flip_crc(codec, payload)
            assert codec.check(bad, codec.length)[0] == RejectReason.CRC
            return bad, codec.length
        if corrupt == "dlc":
            return payload[:-1], codec.length - 1
        raise ValueError(f"unknown corruption {corrupt!r}")

    def steering_frame(self, *, counter: int | None = None, corrupt: str | None = None,
                       advance: bool = True, **values) -> Frame:
        """A steering-unit frame; ``values`` (SI) override ``rig.steer`` for this frame."""
        vals = overridden(self.steer.as_dict(), values, "steering")
        frame, self.steer_counter = self._frame(self.protocol.steering, vals, self.steer_counter, counter, advance,
                                                corrupt)
        return frame

    def vehicle_xy(self) -> tuple[float, float, float]:
        v = self.vehicle
        if v.xy is not None:
            return v.xy
        px, py, h, _ = self.course.pose_at(v.station, extrapolate=True)
        return px - v.offset * math.sin(h), py + v.offset * math.cos(h), h + v.yaw_rel

    def vehicle_frames(self, *, seq: int | None = None, seqs: Sequence[int] | None = None,
                       corrupt: dict | None = None, advance: bool = True, **values) -> list[Frame]:
        """All vehicle-state frames of one instant (same sequence value unless ``seqs``
        gives one per message). ``corrupt`` maps a message index to "crc"/"dlc";
        ``values`` (x, y, yaw, speed, yaw_rate, sideslip, turn_signal) override."""
        x, y, yaw = self.vehicle_xy()
        v = self.vehicle
        vals = overridden({"x": x, "y": y, "yaw": math.remainder(yaw, 2 * math.pi), "speed": v.speed,
                           "yaw_rate": v.yaw_rate, "sideslip": v.sideslip, "turn_signal": v.turn_signal},
                          values, "vehicle")
        s = self.seq if seq is None else seq
        out = []
        for i, vc in enumerate(self.protocol.vehicle):
            si = s if seqs is None else seqs[i]
            frame, self.veh_counters[i] = self._frame(vc, vals, self.veh_counters[i], None, advance,
                                                      (corrupt or {}).get(i), si)
            out.append(frame)
        if advance and seq is None and seqs is None:
            self.seq = (self.seq + 1) % self._seq_modulus()
        return out

    def _seq_modulus(self) -> int:
        sq = self.protocol.vehicle[0].sequence
        return (sq.mask + 1) if sq is not None else 16

    def control_frame(self, *, counter: int | None = None, corrupt: str | None = None,
                      advance: bool = True, **values) -> Frame:
        """A control frame; ``values`` override ``rig.control`` (or the defaults)."""
        cc = self.protocol.control
        assert cc is not None, "the protocol has no control message"
        vals = overridden((self.control or ControlValues()).as_dict(), values, "control")
        frame, self.ctrl_counter = self._frame(cc, vals, self.ctrl_counter, counter, advance, corrupt)
        return frame

    def command_frame(self, torque: float = 1.0, enable: bool = True) -> Frame:
        """A torque command as another controller on the bus would send it."""
        cc = self.protocol.command
        payload = command_payload(cc, torque, enable, self.foreign_counter)
        if cc.counter is not None:
            self.foreign_counter = (self.foreign_counter + 1) % cc.counter_modulus()
        return Frame(cc.frame_id, payload, cc.length, cc.is_extended)

    @staticmethod
    def error_frame() -> Frame:
        return Frame(0, bytes(8), 8, False, True)

    # -- decoding outputs ---------------------------------------------------
    def decode_command(self, payload: bytes) -> tuple[float, bool]:
        """(torque N·m, enable) of a command payload, via the protocol's codec."""
        cc = self.protocol.command
        reason, values, _, _ = cc.check(payload, len(payload))
        assert reason == RejectReason.NONE, f"command frame fails its own check: {reason.name}"
        torque = values[cc.logical.index("torque_request")]
        enable = bool(values[cc.logical.index("enable")]) if "enable" in cc.logical else torque != 0.0
        return torque, enable

    def decode_status(self, payload: bytes) -> dict:
        """Logical name -> value of a status payload, plus ``counter``."""
        sc = self.protocol.status
        reason, values, counter, _ = sc.check(payload, len(payload))
        assert reason == RejectReason.NONE, f"status frame fails its own check: {reason.name}"
        out = dict(zip(sc.logical, values))
        out["counter"] = counter
        return out

    # -- running ------------------------------------------------------------
    def regular_frames(self, steering: bool = True, vehicle: bool = True,
                       control: bool | None = None) -> list[Frame]:
        frames = []
        if steering:
            frames.append(self.steering_frame())
        if vehicle:
            frames.extend(self.vehicle_frames())
        if control if control is not None else self.control is not None:
            frames.append(self.control_frame())
        return frames

    def run(self, frames: Sequence | None = None, *, extra: Sequence = (), steering: bool = True,
            vehicle: bool = True, control: bool | None = None, missed: int = 0, **inputs) -> Cycle:
        """One cycle. ``frames`` replaces the regular frames; ``inputs`` are further
        :class:`CycleInputs` fields (late, tx_failed, bus_error, shutdown, reset).
        ``missed`` skips that many cycle indices first, as the live loop does."""
        self.cycle += missed
        if frames is None:
            frames = self.regular_frames(steering, vehicle, control)
        frames = list(frames) + list(extra)
        inp = CycleInputs(self.cycle, tuple(frames), missed=missed, **inputs)
        t = self.cycle * self.period
        self.state, out, rec = step(self.params, self.state, inp, t)
        torque, enable = self.decode_command(out.command)
        c = Cycle(inp, out, rec, self.state, torque, enable)
        self.cycles.append(c)
        self.cycle += 1
        if self.vehicle.moving and self.vehicle.xy is None:
            self.vehicle.station += self.vehicle.speed * self.period * (1 + missed)
        return c

    def run_n(self, n: int, **kw) -> list[Cycle]:
        return [self.run(**kw) for _ in range(n)]

    def run_for(self, seconds: float, **kw) -> list[Cycle]:
        return self.run_n(self.cycles_in(seconds), **kw)

    def run_until(self, pred, max_cycles: int = 2000, **kw) -> Cycle:
        """Run until ``pred(cycle)`` holds; fails after ``max_cycles``."""
        for _ in range(max_cycles):
            c = self.run(**kw)
            if pred(c):
                return c
        raise AssertionError(f"condition not reached within {max_cycles} cycles")

    def activate(self, max_s: float = 3.0) -> Cycle:
        """Run regular cycles until the supervisor is ACTIVE."""
        return self.run_until(lambda c: c.sup_state == State.ACTIVE, self.cycles_in(max_s))

    def settle(self, seconds: float = 0.5) -> Cycle:
        """Active, then ``seconds`` more so the command reaches its target."""
        self.activate()
        return self.run_for(seconds)[-1]

    @classmethod
    def active(cls, offset: float = 1.0, overrides: Iterable[str] = (), control: bool = False):
        """A rig of this class ACTIVE with the vehicle ``offset`` m left of the centreline (with
        ``control``: the control frames sent too), and its settled torque."""
        rig = cls(overrides=overrides)
        if control:
            rig.control = ControlValues()
        rig.vehicle.offset = offset
        c = rig.settle(0.2)
        assert c.sup_state == State.ACTIVE and abs(c.torque) > 0.3
        return rig, c.torque
