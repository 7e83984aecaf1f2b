"""A seeded adversarial driver of the control step, the way the live loop drives it, and the
invariants of every command frame that goes out, judged on its bytes decoded with cantools
from the unit profile's DBC files and its checksum worked out here (:func:`checksum_right`),
independently of the runtime's codecs; it runs for every shipped unit profile.

The driver (:class:`Fuzzer`) sends, cycle by cycle, the steering-unit, vehicle-state and
control frames of a vehicle that drifts about the course, and mixes in: random bytes on every
known id (and on the command and status ids: a foreign controller), random DLC 0–15, extreme
raw values with a right CRC, duplicated, skipped and reordered counters and sequences, a
mapped id as a 29-bit id, stale gaps of either feed, random enable / fault-reset / preset
(0–15) toggling, missed and late cycles, error frames and bus errors, failed sends, operator
resets. :func:`run_fuzz` steps it and checks each cycle's command frame:

* a command frame every cycle, of the message's length, with each further command message of
  the profile, every checksum right (the profile's scheme);
* ``|torque|`` within the config's bound (which is within the unit's envelope);
* between consecutive frames that reached the bus, the rate rule of the limits (one command
  resolution step of slack for the rounding); a cut to 0 always allowed;
* torque 0 and Enable = 0 in every cycle whose state is FAULT, and no torque with Enable = 0
  (with a unit lifecycle the enable is the mode request "on"; the emulated unit reports the
  mode last requested);
* no exception.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from pathlib import Path

import cantools
from crccheck.crc import Crc8Autosar

from hgs_runtime.config import Config, load_config
from hgs_runtime.frames import Frame
from hgs_runtime.runtime import build_params, load_unit_profile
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


def _nibbles(value: int, count: int) -> int:
    return sum((value >> (4 * i)) & 0xF for i in range(count))


def checksum_right(spec: dict, message, frame_id: int, payload: bytes, raw: dict) -> bool:
    """Is the frame's checksum the one the profile's ``messages:`` entry names? Worked out here
    from each scheme's definition (CRC-8 SAE J1850 and the byte sum and nibble sum by hand,
    AUTOSAR's CRC-8H2F by crccheck), not by the runtime's integrity code."""
    if "crc" in spec:  # the reference unit's: CRC-8 SAE J1850 over the 11-bit id (LE) and the payload, CRC byte cleared
        pos = message.get_signal_by_name(spec["crc"]).start // 8
        cleared = bytearray(payload)
        cleared[pos] = 0
        return raw[spec["crc"]] == crc8_sae_j1850(frame_id.to_bytes(2, "little") + bytes(cleared))
    chk = spec.get("checksum", "none")
    if chk == "none" or chk is None:
        return True
    sig, scheme = chk["signal"], chk["scheme"]
    pos = message.get_signal_by_name(sig).start // 8
    if scheme == "sum8":  # the low byte of the id's bytes, the length and every other data byte
        total = sum(b for i, b in enumerate(payload) if i != pos)
        if chk.get("include_id"):
            total += (frame_id & 0xFF) + (frame_id >> 8 & 0xFF) + (frame_id >> 16 & 0xFF) + (frame_id >> 24)
        if chk.get("include_length"):
            total += len(payload)
        return raw[sig] == total & 0xFF
    if scheme == "nibble4":  # (base - the id's nibbles - every data nibble but the checksum's) mod 16
        total = _nibbles(frame_id, 8) + sum(_nibbles(b, 2) for b in payload) - raw[sig]
        return raw[sig] == (int(chk.get("base", 0)) - total) % 16
    if scheme == "crc8":
        assert (chk["poly"], chk["init"], chk["xor_out"]) == (0x2F, 0xFF, 0xFF), f"no independent CRC for {chk}"
        lo, hi = chk.get("bytes", [0, -1])
        covered = payload[lo:(hi + 1) or None]
        data_id = chk["data_id"]
        if isinstance(data_id, list):
            data_id = data_id[raw[spec["counter"]] % len(data_id)]
        return raw[sig] == Crc8Autosar.calc(bytes(covered) + bytes([data_id]))
    raise AssertionError(f"no independent check of the checksum scheme {scheme!r}")


class CommandDecoder:
    """Every command message decoded by cantools from the unit profile's DBC files (the
    profile's scaling and sign signals applied here), its checksum checked by
    :func:`checksum_right`: the runtime's codecs decide nothing here."""

    def __init__(self, cfg: Config, params) -> None:
        proto = params.protocol
        profile = load_unit_profile(cfg)
        db = cantools.database.Database()
        for path in (profile.dbc if profile is not None else (cfg.protocol.dbc,)):
            db.add_dbc_file(path)
        specs = {**(dict(cfg.protocol.messages) if cfg.protocol.messages else {}),
                 **(profile.messages if profile is not None else {})}
        self.codecs = (proto.command, *proto.command_extra)
        self.messages = [db.get_message_by_frame_id(c.frame_id) for c in self.codecs]
        self.specs = [dict(specs.get(c.name) or {}) for c in self.codecs]
        lc = profile.lifecycle if profile is not None else None
        self.mode_on = lc.switch_on[-1].request if lc is not None else None
        cmd = proto.command
        i = cmd.logical.index("torque_request")
        f = cmd.fields[i]
        self.torque, self.factor, self.offset = f.name, f.factor, f.offset
        self.sign = (cmd.signs[i] or None) if cmd.signs else None
        self.frame_id = cmd.frame_id
        self.length = cmd.length
        self._seen: dict[tuple, tuple[float, bool, bool, int | None]] = {}

    def _enable(self, raws: list[dict]) -> tuple[bool | None, int | None]:
        mode = None
        for codec, raw in zip(self.codecs, raws):
            for lname in ("enable", "mode_request"):
                if lname not in codec.logical:
                    continue
                i = codec.logical.index(lname)
                value = raw[codec.fields[i].name]
                if lname == "mode_request":
                    mode = int(value)
                    return int(value) == self.mode_on, mode
                vm = codec.value_maps[i] if codec.value_maps else None
                return (value == vm[1] if vm is not None else bool(value)), mode
        return None, mode

    def decode(self, payload: bytes, extra: tuple = ()) -> tuple[float, bool, bool, int | None]:
        """(torque N·m, enable, every checksum right, the mode request) — each distinct set of
        payloads decoded once."""
        key = (payload, *extra)
        hit = self._seen.get(key)
        if hit is None:
            frames = (payload, *extra)
            assert len(frames) == len(self.codecs), f"{len(frames)} command frames, not {len(self.codecs)}"
            raws = [m.decode(p, decode_choices=False, scaling=False) for m, p in zip(self.messages, frames)]
            crc_ok = all(checksum_right(spec, m, c.frame_id, p, raw)
                         for spec, m, c, p, raw in zip(self.specs, self.messages, self.codecs, frames, raws))
            torque = raws[0][self.torque] * self.factor + self.offset
            if self.sign is not None and raws[0][self.sign]:
                torque = -torque
            torque = float(torque) + 0.0
            enable, mode = self._enable(raws)
            hit = (torque, enable if enable is not None else torque != 0.0, crc_ok, mode)
            self._seen[key] = hit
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
        self.steering, self.vehicle, self.control = proto.steering_parts or (proto.steering,), proto.vehicle, \
            proto.control
        inputs = [c for c in (*self.steering, *proto.vehicle, proto.control) if c is not None]
        self.inputs_known = [(c.frame_id, c.is_extended, c.length) for c in inputs]
        self.known = self.inputs_known + [(c.frame_id, c.is_extended, c.length)
                                          for c in (proto.command, *proto.command_extra, proto.status)]
        self.counters = {c.frame_id: 0 for c in inputs}
        # the unit's state: a unit with a lifecycle reports the mode last requested (as the
        # emulated unit does), any other one of its ready states
        self.ready = sorted(proto.unit_state_ready)
        self.states = sorted({*proto.unit_state_ready, *proto.unit_state_fault})
        self.reported = self.ready[0]
        self.follows = params.config.lifecycle is not None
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

    def _steering(self) -> list[Frame]:
        rng = self.rng
        vals = {"driver_torque": rng.uniform(-8.0, 8.0), "wheel_angle": rng.uniform(-3.0, 3.0),
                "wheel_rate": rng.uniform(-10.0, 10.0), "motor_torque": rng.uniform(-6.0, 6.0),
                "unit_state": self.reported if not self.storm or rng.random() < 0.97 else rng.choice(self.states)}
        return [Frame(sc.frame_id, sc.encode([vals[n] for n in sc.logical], self._counter(sc)), sc.length,
                      sc.is_extended) for sc in self.steering]

    def answer(self, mode: int | None) -> None:
        """The unit's answer to the cycle's mode request (with a lifecycle)."""
        if self.follows and mode is not None:
            self.reported = mode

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
        fid, ext, length = rng.choice(self.inputs_known)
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
            frames.extend(self._steering())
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
        frames = [*self._steering(), *self._vehicle()]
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
    slack = abs(dec.factor) + 1e-9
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
        where += "".join(f" + {x.hex()}" for x in out.extra)
        torque, enable, crc_ok, mode = dec.decode(payload, out.extra)
        fz.answer(mode)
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
