"""A seeded adversarial driver of the control step, the way the live loop drives it, and the
invariants of every command frame that goes out, judged on its bytes decoded with cantools
(independently of the runtime's codecs).

The driver (:class:`Fuzzer`) sends, cycle by cycle, the steering-unit, vehicle-state and
control frames of a vehicle that drifts about the course, and mixes in: random bytes on every
known id (and on the command and status ids: a foreign controller), random DLC 0–15, extreme
raw values with a right CRC, duplicated, skipped and reordered counters and sequences, a
mapped id as a 29-bit id, stale gaps of either feed, random enable / fault-reset / preset
(0–15) toggling, missed and late cycles, error frames and bus errors, failed sends, operator
resets. :func:`run_fuzz` steps it and checks each cycle's command frame:

* a command frame every cycle, 8 bytes (the message's length), its CRC right;
* ``|torque|`` within the config's bound (which is within the unit's envelope);
* between consecutive frames that reached the bus, the rate rule of the limits (one command
  resolution step of slack for the rounding); a cut to 0 always allowed;
* torque 0 and Enable = 0 in every cycle whose state is FAULT, and no torque with Enable = 0;
* no exception.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from pathlib import Path

import cantools

from hgs_runtime.config import Config, load_config
from hgs_runtime.frames import Frame
from hgs_runtime.runtime import build_params
from hgs_runtime.step import CycleInputs, initial_state, step
from hgs_runtime.supervisor import State

from cankit import crc8_sae_j1850

UNITS = Path(__file__).resolve().parents[1] / "config" / "units"


def unit_profiles() -> list[str]:
    """The shipped steering-unit profiles (config/units/NAME.yaml); the reference protocol
    alone until there are profiles."""
    names = sorted(p.stem for p in UNITS.glob("*.yaml")) if UNITS.is_dir() else []
    return names or ["reference"]


def profile_config(name: str) -> Config:
    """config/default.yaml with the profile chosen (the top-level ``unit`` key, where it exists)."""
    if "unit" in Config.__dataclass_fields__:
        return load_config(overrides=[f"unit={name}"])
    assert name == "reference", f"profile {name} but the config has no 'unit' key"
    return load_config()


class CommandDecoder:
    """The command message decoded by cantools from the config's DBC."""

    def __init__(self, cfg: Config, params) -> None:
        cmd = params.protocol.command
        self.message = cantools.database.load_file(cfg.protocol.dbc).get_message_by_name(cmd.name)
        self.torque = cmd.fields[cmd.logical.index("torque_request")].name
        self.enable = cmd.fields[cmd.logical.index("enable")].name if "enable" in cmd.logical else None
        # the reference protocol's CRC-8 J1850 over the 11-bit id (LE) and the payload, CRC byte cleared
        self.crc = (cmd.crc.name if cmd.crc is not None and Path(cfg.protocol.dbc).name == "hgs_eps.dbc" else None)
        self.frame_id = cmd.frame_id
        self.length = cmd.length
        self._seen: dict[bytes, tuple[float, bool, bool]] = {}

    def decode(self, payload: bytes) -> tuple[float, bool, bool]:
        """(torque N·m, enable, CRC right) — each distinct payload decoded once."""
        hit = self._seen.get(payload)
        if hit is None:
            v = self.message.decode(payload, decode_choices=False)
            torque = float(v[self.torque])
            enable = bool(v[self.enable]) if self.enable is not None else torque != 0.0
            crc_ok = True
            if self.crc is not None:
                cleared = bytearray(payload)
                cleared[7] = 0
                crc_ok = v[self.crc] == crc8_sae_j1850(self.frame_id.to_bytes(2, "little") + bytes(cleared))
            hit = (torque, enable, crc_ok)
            self._seen[payload] = hit
        return hit


@dataclass
class FuzzStats:
    cycles: int = 0
    frames_in: int = 0
    states: dict = field(default_factory=dict)  # cycles per State value
    faults: dict = field(default_factory=dict)  # cycles per Fault value
    max_abs_torque: float = 0.0
    failed_sends: int = 0


class Fuzzer:
    """The adversarial inputs of one seeded run (see the module text)."""

    def __init__(self, params, seed: int) -> None:
        self.p = params
        self.rng = random.Random(seed)
        proto = params.protocol
        self.steering, self.vehicle, self.control = proto.steering, proto.vehicle, proto.control
        self.known = [(c.frame_id, c.is_extended, c.length)
                      for c in (proto.steering, *proto.vehicle, proto.control, proto.command, proto.status)
                      if c is not None]
        self.counters = {c.frame_id: 0 for c in (proto.steering, *proto.vehicle, proto.control) if c is not None}
        self.seq = 0
        self.station, self.offset, self.speed = 50.0, 0.0, 15.0
        self.enable, self.reset, self.preset = 1, 0, 1
        self.gap = {"steering": 0, "vehicle": 0}
        self.k = 0
        self.tx_failed = 0
        self.storm = False  # adversity comes in spells (about a third of the time), so that
        # guidance is granted often enough between them for the limiter to be exercised

    # -- frames of each feed ---------------------------------------------------------
    def _counter(self, codec) -> int:
        mod = codec.counter_modulus() or 1
        c = self.counters[codec.frame_id]
        if mod == 1:
            return 0
        if not self.storm:
            self.counters[codec.frame_id] = (c + 1) % mod
            return c
        r = self.rng.random()
        if r < 0.01:
            step_ = 0  # duplicated
        elif r < 0.02:
            step_ = self.rng.randint(2, mod)  # skipped
        else:
            step_ = 1
        self.counters[codec.frame_id] = (c + step_) % mod
        return c

    def _steering(self) -> Frame:
        rng = self.rng
        vals = {"driver_torque": rng.uniform(-8.0, 8.0), "wheel_angle": rng.uniform(-3.0, 3.0),
                "wheel_rate": rng.uniform(-10.0, 10.0), "motor_torque": rng.uniform(-6.0, 6.0),
                "unit_state": 1 if not self.storm or rng.random() < 0.97 else rng.randint(0, 3)}
        sc = self.steering
        return Frame(sc.frame_id, sc.encode([vals[n] for n in sc.logical], self._counter(sc)), sc.length,
                     sc.is_extended)

    def _vehicle(self) -> list[Frame]:
        rng = self.rng
        self.station += self.speed * self.p.period
        self.offset = max(-1.2, min(1.2, self.offset + rng.gauss(0.0, 0.02)))
        if rng.random() < 0.0005:
            self.offset = rng.uniform(-4.0, 4.0)  # beyond the lane: a lane change
        if rng.random() < 0.0005:
            self.station = rng.uniform(0.0, self.p.course.length)
        if rng.random() < 0.002:
            self.speed = rng.choice((0.0, 1.0, 15.0, 15.0, 30.0, 60.0))
        px, py, h, _ = self.p.course.pose_at(self.station, extrapolate=True)
        vals = {"x": px - self.offset * math.sin(h), "y": py + self.offset * math.cos(h),
                "yaw": math.remainder(h + rng.gauss(0.0, 0.05), 2 * math.pi), "speed": self.speed,
                "yaw_rate": rng.gauss(0.0, 0.1), "sideslip": rng.gauss(0.0, 0.02),
                "turn_signal": 0 if rng.random() < 0.999 else rng.randint(0, 3)}
        seq = self.seq
        self.seq = (seq + (1 if rng.random() < 0.98 else rng.randint(0, 3))) % 16
        out = []
        for vc in self.vehicle:
            s = seq if rng.random() < 0.99 else rng.randint(0, 15)
            mod = vc.sequence.mask + 1 if vc.sequence is not None else 1
            out.append(Frame(vc.frame_id, vc.encode([vals[n] for n in vc.logical], self._counter(vc), s % mod),
                             vc.length, vc.is_extended))
        return out

    def _control(self) -> Frame | None:
        cc = self.control
        if cc is None:
            return None
        rng = self.rng
        if not self.storm and self.preset > 3:
            self.preset = rng.randint(0, 3)
        if rng.random() < 0.003:
            self.enable ^= 1
        if rng.random() < 0.01:
            self.reset ^= 1
        if rng.random() < 0.002:
            self.preset = rng.randint(0, 15) if self.storm else rng.randint(0, 3)
        vals = {"enable_request": self.enable, "fault_reset": self.reset, "preset": self.preset}
        return Frame(cc.frame_id, cc.encode([vals[n] for n in cc.logical], self._counter(cc)), cc.length,
                     cc.is_extended)

    # -- adversarial frames ------------------------------------------------------------
    def _garbage(self) -> Frame:
        rng = self.rng
        fid, ext, _length = rng.choice(self.known)
        dlc = rng.randint(0, 15)
        data = bytes(rng.getrandbits(8) for _ in range(min(dlc, 8) if rng.random() < 0.8 else rng.randint(0, 8)))
        return Frame(fid, data, dlc, ext if rng.random() < 0.9 else not ext)

    def _extreme(self) -> Frame:
        """Extreme raw values (all ones, all zeros, sign bits) on an input id, with a right CRC."""
        rng = self.rng
        fid, ext, length = rng.choice(self.known[:-2])
        data = bytearray(rng.choice((b"\xff" * 8, b"\x00" * 8, b"\x7f" * 8, b"\x80" * 8,
                                     bytes(rng.getrandbits(8) for _ in range(8))))[:length])
        if length == 8 and not ext:
            data[7] = 0
            data[7] = crc8_sae_j1850(fid.to_bytes(2, "little") + bytes(data))
        return Frame(fid, bytes(data), length, ext)

    def inputs(self) -> tuple[CycleInputs, float]:
        """The next cycle's inputs and time (``k · period``, as live)."""
        rng = self.rng
        if rng.random() < 0.004:
            self.storm = rng.random() < 0.35
        if not self.storm:
            return self._calm()
        missed = 0
        if rng.random() < 0.005:
            missed = rng.randint(1, 6)
        self.k += missed
        frames: list = []
        for feed in ("steering", "vehicle"):
            if self.gap[feed] > 0:
                self.gap[feed] -= 1
            elif rng.random() < 0.003:
                self.gap[feed] = rng.randint(1, 12)
        if self.gap["steering"] == 0:
            frames.append(self._steering())
        if self.gap["vehicle"] == 0:
            frames.extend(self._vehicle())
        else:
            self.station += self.speed * self.p.period
        control = self._control()
        if control is not None and rng.random() < 0.9:
            frames.append(control)
        r = rng.random()
        if r < 0.03:
            frames.append(self._garbage())
        elif r < 0.05:
            frames.append(self._extreme())
        elif r < 0.052:
            frames.append(Frame(0, bytes(8), 8, False, True))  # an error frame
        if rng.random() < 0.02 and len(frames) > 1:
            rng.shuffle(frames)  # reordered
        if rng.random() < 0.01 and frames:
            frames.append(frames[rng.randrange(len(frames))])  # duplicated
        inputs = CycleInputs(self.k, frames, missed=missed, late=rng.random() < 0.01, tx_failed=self.tx_failed,
                             bus_error=rng.random() < 0.001, reset=rng.random() < 0.001)
        t = self.k * self.p.period
        self.k += 1
        return inputs, t

    def _calm(self) -> tuple[CycleInputs, float]:
        """A cycle of well-formed frames (the host still toggles enable, reset and preset)."""
        frames = [self._steering(), *self._vehicle()]
        control = self._control()
        if control is not None:
            frames.append(control)
        inputs = CycleInputs(self.k, frames, tx_failed=self.tx_failed)
        t = self.k * self.p.period
        self.k += 1
        return inputs, t

    def sent(self) -> bool:
        """Did this cycle's command reach the bus? (a failed send is told to the next cycle)"""
        r = self.rng.random() if self.storm else 1.0
        self.tx_failed = (1 if r < 0.005 else 0) | (2 if 0.003 < r < 0.008 else 0)
        return not self.tx_failed & 1


def run_fuzz(cfg: Config, seed: int, cycles: int, params=None) -> FuzzStats:
    """Step ``cycles`` cycles of seeded adversarial inputs; an invariant that breaks raises
    AssertionError naming the seed, the cycle and the frame. The bound and the rates are the
    config's (``cfg.limits``), the rounding slack the command signal's resolution (from the DBC);
    ``params`` (default: built from ``cfg``) is what is stepped."""
    params = params if params is not None else build_params(cfg)
    dec = CommandDecoder(cfg, params)
    lim = cfg.limits
    bound, rate_up, rate_down = lim.max_torque_nm, lim.rate_up_nm_per_s, lim.rate_down_nm_per_s
    slack = abs(dec.message.get_signal_by_name(dec.torque).scale) + 1e-9
    fz = Fuzzer(params, seed)
    state = initial_state(params)
    stats = FuzzStats()
    prev_torque, prev_t = 0.0, None
    fault = int(State.FAULT)
    for _ in range(cycles):
        inputs, t = fz.inputs()
        state, out, rec = step(params, state, inputs, t)
        payload = out.command
        where = f"seed {seed}, cycle {inputs.cycle}, t={t:.4f} s, command {payload.hex() if payload else payload}"
        assert payload is not None and len(payload) == dec.length, f"no command frame: {where}"
        torque, enable, crc_ok = dec.decode(payload)
        assert crc_ok, f"wrong CRC: {where}"
        assert abs(torque) <= bound + 1e-9, f"|torque| {torque} over {bound} N·m: {where}"
        assert enable or torque == 0.0, f"torque {torque} with Enable 0: {where}"
        if rec.state == fault:
            assert torque == 0.0 and not enable, f"torque {torque} / enable {enable} in FAULT: {where}"
        if fz.sent():
            if prev_t is not None and torque != 0.0:
                dt = t - prev_t
                a_new, a_old = abs(torque), abs(prev_torque)
                if prev_torque == 0.0 or (prev_torque > 0.0) == (torque > 0.0):
                    need = ((a_new - a_old - slack) / rate_up if a_new >= a_old
                            else (a_old - a_new - slack) / rate_down)
                else:
                    need = max(0.0, a_old - slack) / rate_down + max(0.0, a_new - slack) / rate_up
                assert need <= dt * (1.0 + 1e-9), (
                    f"rate: {prev_torque} -> {torque} N·m in {dt:.4f} s: {where}")
            prev_torque, prev_t = torque, t
        else:
            stats.failed_sends += 1
        stats.cycles += 1
        stats.frames_in += len(inputs.frames)
        stats.states[rec.state] = stats.states.get(rec.state, 0) + 1
        stats.faults[rec.fault] = stats.faults.get(rec.fault, 0) + 1
        stats.max_abs_torque = max(stats.max_abs_torque, abs(torque))
    return stats
