"""The emulator's own safety and its fault injections, on python-can's virtual bus.

The emulated steering unit (``hgs_runtime.sim.node.PlantNode``, put on a bus by
``hgs_runtime.sim.emulator.Emulator``) must protect the motor by itself: it ignores
bad command frames, clamps to its own limit (6 N·m in config/plant.yaml), cuts the
torque 50 ms after the last valid command and at once on enable 0. Here the test is
the controller: it sends HGS_TorqueCommand frames and reads EPS_Status back.

The fault injections are checked against the frames on the bus. Each frame bundle
of one emulator cycle (EPS_Status, SIM_VehiclePose, SIM_VehicleMotion, extras) is
put on the node's own time axis by the pose it carries: with no guidance the
vehicle drives straight down the chapter-4 course from x = 0 at 60 km/h, so
``x / v`` is the cycle's nominal time, whatever the scheduling of the threads.

The timeout logic is also tested on the bare PlantNode, without a bus or a clock.
"""

from __future__ import annotations

import math
import statistics
import threading
import time

from pathlib import Path

import can
import pytest
import yaml

from hgs_runtime.configuration.startup import start_up
from hgs_runtime.protocol import RejectReason
from hgs_runtime.configuration.params import build_params
from hgs_runtime.sim.emulator import Emulator
from hgs_runtime.sim.node import Injection, build_node, next_send

from stepkit import command_payload
from livekit import (
    PERIOD,
    SPEED,
    Observer,
    decode_command,
    decode_steering,
    flip_crc,
    make_config,
    new_channel,
    virtual_bus,
    wait_until,
)

UNIT_LIMIT = 6.0  # N·m, motor.torque_limit_nm in config/plant.yaml
MOTOR_TAU = 0.010  # s, motor.time_constant_ms
MOTOR_RES = 0.05  # N·m, EPS_Status.MotorTorque resolution
TIMEOUT = 0.05  # s, the unit's command timeout


@pytest.fixture(scope="module")
def setup():
    cfg = make_config("unused")
    return cfg, build_params(cfg)


# ---------------------------------------------------------------------------
# the bus rig


class Commander:
    """Sends HGS_TorqueCommand frames as the runtime would (or wrongly, on request)."""

    def __init__(self, channel: str, proto):
        self.bus = virtual_bus(channel)
        self.codec = proto.command
        self._ti = self.codec.logical.index("torque_request")
        self._ei = self.codec.logical.index("enable")
        self.counter = -1  # last valid counter sent
        self.valid = 0
        self.bad = 0
        self.last_ts: float | None = None
        self.max_gap = 0.0  # longest pause between two frames of one stream

    def payload(self, torque: float, enable: bool, counter: int) -> bytes:
        vals = [0.0] * len(self.codec.logical)
        vals[self._ti] = torque
        vals[self._ei] = 1.0 if enable else 0.0
        return self.codec.encode(vals, counter)

    def _put(self, data: bytes, extended: bool = False) -> None:
        self.bus.send(can.Message(arbitration_id=self.codec.frame_id, is_extended_id=extended,
                                  data=data, dlc=len(data)))
        self.last_ts = time.time()

    def send(self, torque: float, enable: bool = True) -> None:
        self.counter = (self.counter + 1) % self.codec.counter_modulus()
        self._put(self.payload(torque, enable, self.counter))
        self.valid += 1

    def send_bad(self, kind: str, torque: float) -> None:
        nxt = (self.counter + 1) % self.codec.counter_modulus()
        if kind == "crc":
            data = flip_crc(self.codec, self.payload(torque, True, nxt))
        elif kind == "frozen-counter":
            data = self.payload(torque, True, self.counter)  # repeats the last counter
        elif kind == "wrong-dlc":
            data = self.payload(torque, True, nxt)[:-1]
        else:
            raise ValueError(kind)
        self._put(data)
        self.bad += 1

    def stream(self, seconds: float, torque: float, enable: bool = True, bad: str | None = None,
               valid: bool = True, bad_torque: float = 3.0) -> float:
        """120 Hz for ``seconds`` on an absolute schedule; returns the time of the first frame."""
        t0 = time.perf_counter()
        first = None
        for k in range(int(round(seconds / PERIOD))):
            delay = t0 + k * PERIOD - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            if k and self.last_ts is not None:
                self.max_gap = max(self.max_gap, time.time() - self.last_ts)
            if valid:
                self.send(torque, enable)
            if bad is not None:
                self.send_bad(bad, bad_torque)
            first = first or self.last_ts
        return first

    def close(self) -> None:
        self.bus.shutdown()


class FramesTap:
    """A node as the emulator sees it, telling ``tap(t, frames)`` what each cycle generates
    (the compiled build's node is a native class: its methods cannot be replaced)."""

    def __init__(self, node, tap):
        self._node = node
        self._tap = tap

    def frames(self, t):
        out = self._node.frames(t)
        self._tap(t, out)
        return out

    def __getattr__(self, name):
        return getattr(self._node, name)


class EmuRig:
    def __init__(self, injections=(), duration_s: float | None = None):
        self.channel = new_channel()
        self.cfg = make_config(self.channel)
        self.params = build_params(self.cfg)
        self.proto = self.params.protocol
        self.node = build_node(start_up(self.cfg, simulated=True, params=self.params), injections=[Injection.parse(s) for s in injections])
        # what the node generates each cycle, with its own time: (t, time.time(), frames)
        self.generated: list[tuple[float, float, list]] = []
        self.obs = Observer(self.channel)
        self.cmd = Commander(self.channel, self.proto)
        self.emu_bus = virtual_bus(self.channel)
        tapped = FramesTap(self.node, lambda t, out: self.generated.append((t, time.time(), out)))
        self.emu = Emulator(tapped, self.emu_bus, self.params.period)
        self.error: BaseException | None = None
        self._closed = False

        def target():
            try:
                self.emu.run(duration_s)
            except BaseException as e:
                self.error = e

        self.thread = threading.Thread(target=target, name="emulator", daemon=True)
        self.thread.start()

    def steering(self, after: float | None = None):
        out = [decode_steering(self.proto, m) for m in self.obs.frames(self.proto.steering.frame_id)]
        return [s for s in out if after is None or s.ts > after]

    def wait_steering(self, n: int, after: float | None = None, timeout: float = 3.0):
        assert wait_until(lambda: len(self.steering(after)) >= n, timeout), "too few EPS_Status frames"
        return self.steering(after)

    def wait_processed(self, timeout: float = 2.0) -> None:
        c = self.node.counters
        total = self.cmd.valid + self.cmd.bad
        assert wait_until(lambda: c.commands_ok + c.commands_rejected >= total, timeout), \
            f"emulator took {c.commands_ok + c.commands_rejected} of {total} command frames"

    def disturbed(self) -> str | None:
        """Why a run says nothing about the unit, if the machine stalled one side."""
        if self.cmd.max_gap > 0.04:
            return f"the test's command stream paused {self.cmd.max_gap * 1e3:.0f} ms"
        skipped = round(self.node.t / PERIOD) + 1 - self.emu.cycles
        if skipped > 1:
            return f"the emulator skipped {skipped} overrun cycles"
        return None

    def join(self, timeout: float = 5.0) -> None:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "Emulator.run did not return"
        self._raise_error()

    def _raise_error(self) -> None:
        """An exception that ended the emulator's thread fails the test (once)."""
        if self.error is not None:
            error, self.error = self.error, None
            raise error

    def close(self) -> None:
        """Stop and release everything; then fail if the emulator's thread had died."""
        if self._closed:
            return
        self._closed = True
        self.emu.stop()
        self.thread.join(5.0)
        self.emu_bus.shutdown()
        self.cmd.close()
        self.obs.close()
        self._raise_error()


@pytest.fixture
def emu():
    made: list[EmuRig] = []

    def make(*injections, duration_s=None) -> EmuRig:
        r = EmuRig(injections, duration_s)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def test_a_dead_emulator_thread_fails_the_test_that_closes_its_rig():
    rig = EmuRig()

    def broken_send(*_args, **_kwargs):
        raise RuntimeError("emulator broke")

    rig.emu.bus.send = broken_send
    try:
        assert wait_until(lambda: not rig.thread.is_alive(), 3.0)
    finally:
        with pytest.raises(RuntimeError, match="emulator broke"):
            rig.close()
    assert rig.error is None  # raised once: a fixture closing the rig again stays quiet


def on_unit(emu, body, attempts: int = 3):
    """Run ``body(rig)``; repeat on a fresh channel only if the run was disturbed by
    the machine (a paused command stream or an overrun emulator)."""
    for i in range(attempts):
        rig = emu()
        try:
            return body(rig)
        except AssertionError as e:
            why = rig.disturbed()
            if why is None or i == attempts - 1:
                e.add_note(f"attempt {i + 1}/{attempts}; disturbed: {why or 'no'}")
                raise
            print(f"retrying on a fresh channel: {why}")
        finally:
            rig.close()


def settled(values) -> float:
    """The value the torque settled at: the median of the second half of a stream."""
    return statistics.median(values[len(values) // 2:])


# ---------------------------------------------------------------------------
# the unit's own safety, on the bus


def test_motor_torque_follows_valid_commands_with_a_lag(emu):
    def body(rig):
        rig.wait_steering(5)
        t0 = rig.cmd.stream(0.3, 2.0)
        sts = rig.steering(after=t0)
        assert all(s.reason == RejectReason.NONE for s in sts)
        motor = [s.motor_torque for s in sts]
        nonzero = [m for m in motor if m != 0.0]
        assert nonzero, "the motor never moved"
        # first-order lag, tau = 10 ms: one period in, about 57 % of the step
        assert 0.0 < nonzero[0] <= 2.0 * (1 - math.exp(-2 * PERIOD / MOTOR_TAU)) + MOTOR_RES
        assert settled(motor) == pytest.approx(2.0, abs=MOTOR_RES)
        assert max(motor) <= 2.0 + MOTOR_RES  # no overshoot
        assert statistics.mode(s.unit_state for s in sts[len(sts) // 2:]) == 2  # ACTIVE
        rig.wait_processed()
        assert rig.node.counters.commands_rejected == 0
        assert rig.node.counters.commands_ok == rig.cmd.valid

    on_unit(emu, body)


@pytest.mark.parametrize("command", [8.0, -8.0])
def test_motor_torque_is_clamped_at_the_unit_limit(emu, command):
    def body(rig):
        rig.wait_steering(5)
        t0 = rig.cmd.stream(0.3, command)
        motor = [s.motor_torque for s in rig.steering(after=t0)]
        assert settled(motor) == pytest.approx(math.copysign(UNIT_LIMIT, command), abs=MOTOR_RES)
        assert max(abs(m) for m in motor) <= UNIT_LIMIT + MOTOR_RES

    on_unit(emu, body)


def test_commands_stop_torque_zero_after_the_50_ms_timeout(emu):
    def body(rig):
        rig.wait_steering(5)
        rig.cmd.stream(0.2, 2.0)
        t_last = rig.cmd.last_ts
        sts = rig.wait_steering(20, after=t_last)
        motor = [s.motor_torque for s in sts]
        i0 = next(i for i, m in enumerate(motor) if m == 0.0)
        # the unit cuts at the first cycle more than 50 ms (6 periods) after the one
        # that took the last command, i.e. 50 ms + one period; a steering frame shows
        # the torque of the cycle before, and the cycle running when the command was
        # sent may still report (+1): at most 1 + 7 + 1 frames
        assert 1 <= i0 <= 1 + math.ceil(TIMEOUT / PERIOD + 1) + 1, motor[:12]
        assert all(m == 0.0 for m in motor[i0:])
        assert rig.node.counters.timeouts == 1
        assert all(s.unit_state == 1 for s in sts[i0 + 1:])  # back to READY

    on_unit(emu, body)


def test_enable_zero_cuts_the_torque_at_once(emu):
    def body(rig):
        rig.wait_steering(5)
        rig.cmd.stream(0.2, 2.0)
        t_dis = rig.cmd.stream(0.15, 2.0, enable=False)
        motor = [s.motor_torque for s in rig.steering(after=t_dis)]
        i0 = next(i for i, m in enumerate(motor) if m == 0.0)
        # no ramp, no timeout: the next steering frame after the cycle that took the
        # disabled command reports 0 (the cycle running at the time may still report: +1)
        assert i0 <= 2, motor[:6]
        assert all(m == 0.0 for m in motor[i0:])
        assert rig.node.counters.commands_rejected == 0

    on_unit(emu, body)


@pytest.mark.parametrize("bad", ["crc", "frozen-counter", "wrong-dlc"])
def test_bad_command_frames_are_ignored_and_counted(emu, bad):
    def body(rig):
        rig.wait_steering(5)
        # valid 1 N·m frames, each followed by a bad 3 N·m one
        t0 = rig.cmd.stream(0.3, 1.0, bad=bad)
        rig.wait_processed()
        c = rig.node.counters
        assert c.commands_rejected == rig.cmd.bad == 36
        assert c.commands_ok == rig.cmd.valid == 36
        motor = [s.motor_torque for s in rig.steering(after=t0)]
        assert settled(motor) == pytest.approx(1.0, abs=MOTOR_RES)
        assert max(motor) <= 1.0 + MOTOR_RES
        # then bad frames only: never applied, and the unit times out to 0
        t1 = rig.cmd.stream(0.15, 1.0, bad=bad, valid=False)
        rig.wait_processed()
        assert c.commands_rejected == rig.cmd.bad == 36 + 18
        assert c.commands_ok == 36
        motor = [s.motor_torque for s in rig.wait_steering(20, after=t1)]
        assert max(motor) <= 1.0 + MOTOR_RES
        assert motor[-1] == 0.0
        assert c.timeouts == 1

    on_unit(emu, body)


def test_an_extended_id_frame_is_not_a_command(emu):
    rig = emu()
    rig.wait_steering(5)
    t0 = time.time()
    for k in range(24):
        rig.cmd._put(rig.cmd.payload(2.0, True, k % 16), extended=True)
        time.sleep(PERIOD)
    motor = [s.motor_torque for s in rig.wait_steering(5, after=t0)]
    assert rig.node.counters.commands_ok == 0
    assert max(abs(m) for m in motor) == 0.0


def test_the_plant_is_advanced_over_skipped_cycles():
    channel = new_channel()
    cfg = make_config(channel)
    params = build_params(cfg)
    node = build_node(start_up(cfg, simulated=True, params=params))
    bus = virtual_bus(channel)
    offset = [0.0]
    emu: list[Emulator] = []

    def clock():  # jumps 6.5 periods ahead at the 10th cycle: an overrun, deterministically
        if emu and emu[0].cycles == 10 and offset[0] == 0.0:
            offset[0] = 6.5 * PERIOD
        return time.perf_counter() + offset[0]

    emu.append(Emulator(node, bus, params.period, clock=clock))
    try:
        emu[0].run(0.3)
    finally:
        bus.shutdown()
    skipped = round(node.t / PERIOD) + 1 - emu[0].cycles
    assert skipped >= 4  # the overrun happened and was skipped
    # driving straight at 60 km/h from x = 0: x is the simulated time times v
    assert node.plant.state.x == pytest.approx(SPEED * (node.t + PERIOD), abs=0.02)


# ---------------------------------------------------------------------------
# fault injections, frame by frame
#
# Every frame seen on the bus is paired with the emulator cycle that generated it
# (the node's ``frames(t)`` calls are logged with their t), so a frame is inside or
# outside the injection window by the node's own time, whatever the scheduling.

INJ_START, INJ_DUR, RUN_S = 0.2, 0.25, 0.7


def bundles_on_bus(rig):
    """One dict per emulator cycle: t, wall (time.time() when generated) and the
    frames observed on the bus for it (steer, pose, motion, cmd, other)."""
    flat = [(i, f) for i, (_, _, fs) in enumerate(rig.generated) for f in fs]
    assert wait_until(lambda: rig.obs.count() >= len(flat), 2.0)
    seen = rig.obs.frames()
    assert len(seen) == len(flat)
    out = [{"t": t, "wall": w, "steer": [], "pose": None, "motion": None, "cmd": [], "other": []}
           for t, w, _ in rig.generated]
    p = rig.proto
    for (i, f), m in zip(flat, seen):
        fid = f.arbitration_id
        # the bus carries exactly what the node generated, in order
        assert (m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc) == (fid, f.is_extended_id,
                                                                              f.data[:f.dlc], f.dlc)
        b = out[i]
        if fid == p.steering.frame_id:
            b["steer"].append(m)
        elif fid == p.vehicle[0].frame_id:
            b["pose"] = m
        elif fid == p.vehicle[1].frame_id:
            b["motion"] = m
        elif fid == p.command.frame_id:
            b["cmd"].append(m)
        else:
            b["other"].append(m)
    return out


def check_drop_steering(rig, inj, bs):
    for b in bs:
        assert len(b["steer"]) == (0 if inj.active(b["t"]) else 1)
        assert b["pose"] is not None and b["motion"] is not None


def check_drop_vehicle(rig, inj, bs):
    for b in bs:
        assert (b["pose"] is None and b["motion"] is None) == inj.active(b["t"])
        assert len(b["steer"]) == 1  # the steering unit goes on


def check_crc(rig, inj, bs):
    for b in bs:
        (m,) = b["steer"]
        reason = rig.proto.steering.check(bytes(m.data), m.dlc)[0]
        assert reason == (RejectReason.CRC if inj.active(b["t"]) else RejectReason.NONE)


def check_vehicle_crc(rig, inj, bs):
    for b in bs:
        for codec, m in zip(rig.proto.vehicle, (b["pose"], b["motion"])):
            reason = codec.check(bytes(m.data), m.dlc)[0]
            assert reason == (RejectReason.CRC if inj.active(b["t"]) else RejectReason.NONE)
        assert rig.proto.steering.check(bytes(b["steer"][0].data), 8)[0] == RejectReason.NONE


def check_wrong_dlc(rig, inj, bs):
    for b in bs:
        (m,) = b["steer"]
        if inj.active(b["t"]):
            assert m.dlc == 7 and len(m.data) == 7
            assert rig.proto.steering.check(bytes(m.data), m.dlc)[0] == RejectReason.DLC
        else:
            assert m.dlc == 8 and rig.proto.steering.check(bytes(m.data), m.dlc)[0] == RejectReason.NONE


def check_counter(rig, inj, bs):
    steer = [(b["t"], decode_steering(rig.proto, b["steer"][0])) for b in bs]
    assert all(s.reason == RejectReason.NONE for _, s in steer)  # only the counter is wrong
    assert len({s.counter for t, s in steer if inj.active(t)}) == 1  # frozen
    # rolling before and after the window (the first frame after it still carries the
    # frozen value: the node steps the counter after encoding)
    end = inj.start_s + inj.duration_s
    for part in ([s for t, s in steer if t < inj.start_s], [s for t, s in steer if t >= end]):
        assert len(part) > 10
        assert all(b.counter == (a.counter + 1) % 16 for a, b in zip(part, part[1:]))


def check_second_controller(rig, inj, bs):
    for b in bs:
        if inj.active(b["t"]):
            (m,) = b["cmd"]
            c = decode_command(rig.proto, m)
            assert c.reason == RejectReason.NONE and c.enable and c.torque == pytest.approx(1.0)
        else:
            assert not b["cmd"]
    ctrs = [decode_command(rig.proto, m).counter for b in bs for m in b["cmd"]]
    assert len(ctrs) > 10 and all(y == (x + 1) % 16 for x, y in zip(ctrs, ctrs[1:]))


def check_flood(rig, inj, bs):
    for b in bs:
        if inj.active(b["t"]):
            assert len(b["other"]) == 40 and all(m.arbitration_id == 0x7F0 for m in b["other"])
        else:
            assert not b["other"]


def check_stall(rig, inj, bs):
    for b in bs:
        quiet = not (b["steer"] or b["pose"] or b["motion"] or b["cmd"] or b["other"])
        assert quiet == inj.active(b["t"])
    before = max(b["pose"].timestamp for b in bs if b["t"] < inj.start_s)
    after = min(b["pose"].timestamp for b in bs if b["t"] >= inj.start_s + inj.duration_s)
    assert after - before > 0.6 * inj.duration_s  # silence on the bus


def check_unit_fault(rig, inj, bs):
    for b in bs:
        s = decode_steering(rig.proto, b["steer"][0])
        assert s.unit_state == (3 if inj.active(b["t"]) else 1)  # else READY: no command applied


def check_turn_signal(rig, inj, bs):
    mc = rig.proto.vehicle[1]
    i = mc.logical.index("turn_signal")
    for b in bs:
        values = mc.check(bytes(b["motion"].data), b["motion"].dlc)[1]
        assert values[i] == (2 if inj.active(b["t"]) else 0)


INJECTIONS = {
    "drop-steering": check_drop_steering,
    "drop-vehicle": check_drop_vehicle,
    "crc": check_crc,
    "vehicle-crc": check_vehicle_crc,
    "wrong-dlc": check_wrong_dlc,
    "counter": check_counter,
    "second-controller": check_second_controller,
    "flood": check_flood,
    "stall": check_stall,
    "unit-fault": check_unit_fault,
    "turn-signal": check_turn_signal,
}


@pytest.mark.parametrize("kind", list(INJECTIONS))
def test_fault_injection_on_the_bus(emu, kind):
    spec = f"{kind}@{INJ_START}:{INJ_DUR}"
    rig = emu(spec, duration_s=RUN_S)
    rig.join()
    bs = bundles_on_bus(rig)
    inj = Injection.parse(spec)
    assert sum(1 for b in bs if inj.active(b["t"])) > 15
    assert sum(1 for b in bs if not inj.active(b["t"])) > 30
    INJECTIONS[kind](rig, inj, bs)


def test_fault_injection_delay_holds_frames_back(emu):
    spec = f"delay@{INJ_START}:{INJ_DUR}:0.15"
    inj = Injection.parse(spec)
    rig = emu(spec, duration_s=RUN_S)
    rig.join()
    n = sum(len(fs) for _, _, fs in rig.generated)
    assert wait_until(lambda: rig.obs.count() >= n, 2.0)  # all released before the end
    # the pose frame carries the position, so it identifies the cycle that made it
    pose_id = rig.proto.vehicle[0].frame_id
    made = {bytes(f.data): (t, w) for t, w, fs in rig.generated for f in fs if f.arbitration_id == pose_id}
    seen = [(made[bytes(m.data)], m.timestamp) for m in rig.obs.frames(pose_id)]
    assert len(seen) == len(made)
    held = [ts - w for (t, w), ts in seen if inj.active(t)]
    prompt = [ts - w for (t, w), ts in seen if not inj.active(t)]
    assert len(held) > 15 and len(prompt) > 30
    assert min(held) >= 0.15 - 0.005  # held back by the injected 0.15 s
    assert statistics.median(prompt) < 0.01 and max(prompt) < 0.1
    held_t = [t for (t, _), _ in seen if inj.active(t)]
    assert held_t == sorted(held_t)  # released in order
    # released frames are interleaved after the window with the prompt ones, as on a
    # bus behind a congested gateway
    order = [t for (t, _), _ in seen]
    assert order != sorted(order)


def test_fault_injection_parse():
    assert Injection.parse("crc@0.5:1") == Injection("crc", 0.5, 1.0)
    assert Injection.parse("flood@2:3:80") == Injection("flood", 2.0, 3.0, 80.0)
    inj = Injection.parse("stall@8")
    assert inj.duration_s == math.inf and inj.active(1e6) and not inj.active(7.99)
    assert Injection.parse("drop-steering") == Injection("drop-steering", 0.0)
    with pytest.raises(ValueError, match="unknown fault injection"):
        Injection.parse("explode@1")


# ---------------------------------------------------------------------------
# the bare PlantNode: timeout logic and motor, deterministic


def make_node(setup, *injections):
    cfg, params = setup
    return build_node(start_up(cfg, simulated=True, params=params), injections=[Injection.parse(s) for s in injections]), params.protocol.command


def test_node_times_out_50_ms_after_the_last_valid_command(setup):
    node, c = make_node(setup)
    assert node.applied_command(0.0) == (0.0, False)  # nothing received yet
    node.receive(c.frame_id, command_payload(c, 2.0, True, 0), 8, 0.0)
    for k in range(0, 7):  # up to 6 periods = 50 ms: still applied
        assert node.applied_command(k * PERIOD) == (2.0, True), k
    assert node.applied_command(7 * PERIOD) == (0.0, False)  # 58.3 ms > 50 ms
    assert node.applied_command(8 * PERIOD) == (0.0, False)
    assert node.counters.timeouts == 1
    # a new valid command (next counter) engages again at once
    node.receive(c.frame_id, command_payload(c, -1.5, True, 1), 8, 9 * PERIOD)
    assert node.applied_command(9 * PERIOD) == (-1.5, True)
    assert node.counters.commands_ok == 2 and node.counters.commands_rejected == 0


def test_node_timeout_comes_from_the_config():
    cfg = make_config("unused", "sim.unit_command_timeout_s=0.1")
    params = build_params(cfg)
    node, c = build_node(start_up(cfg, simulated=True, params=params)), params.protocol.command
    assert node.command_timeout_s == 0.1
    node.receive(c.frame_id, command_payload(c, 2.0, True, 0), 8, 0.0)
    for k in range(0, 13):  # up to 12 periods = 100 ms: still applied
        assert node.applied_command(k * PERIOD) == (2.0, True), k
    assert node.applied_command(13 * PERIOD) == (0.0, False)  # 108.3 ms > 100 ms
    assert node.counters.timeouts == 1
    # the counter rule resynchronises after the same timeout: a jump 90 ms on is still a
    # bad counter, one 110 ms on (a restarted controller) is taken at once
    node.receive(c.frame_id, command_payload(c, 1.0, True, 1), 8, 0.2)
    node.receive(c.frame_id, command_payload(c, 1.0, True, 9), 8, 0.29)
    assert node.counters.commands_rejected == 1
    node.receive(c.frame_id, command_payload(c, -1.0, True, 5), 8, 0.41)
    assert node.applied_command(0.41) == (-1.0, True)


def test_node_timeout_is_measured_from_the_last_valid_frame(setup):
    node, c = make_node(setup)
    node.receive(c.frame_id, command_payload(c, 2.0, True, 0), 8, 0.0)
    for k in range(1, 10):  # bad frames keep coming, but they do not refresh the timeout
        node.receive(c.frame_id, flip_crc(c, command_payload(c, 2.0, True, 1)), 8, k * PERIOD)
    assert node.applied_command(6 * PERIOD) == (2.0, True)
    assert node.applied_command(7 * PERIOD) == (0.0, False)
    assert node.counters.commands_rejected == 9


def test_node_ignore_timeout_injection_keeps_the_last_command(setup):
    node, c = make_node(setup, "ignore-timeout@0")
    node.receive(c.frame_id, command_payload(c, 2.0, True, 0), 8, 0.0)
    assert node.applied_command(1.0) == (2.0, True)  # a broken unit, on purpose
    assert node.counters.timeouts == 0


def test_node_rejects_bad_command_frames(setup):
    node, c = make_node(setup)
    node.receive(c.frame_id, command_payload(c, 1.0, True, 5), 8, 0.0)
    good = node.applied_command(0.0)
    bad = [
        (flip_crc(c, command_payload(c, 3.0, True, 6)), 8),  # CRC
        (command_payload(c, 3.0, True, 6)[:7], 7),  # DLC
        (command_payload(c, 3.0, True, 5), 8),  # counter repeated
        (command_payload(c, 3.0, True, 8), 8),  # counter jumped (frames lost)
    ]
    for i, (data, dlc) in enumerate(bad, 1):
        node.receive(c.frame_id, data, dlc, 0.001 * i)
        assert node.applied_command(0.001 * i) == good
        assert node.counters.commands_rejected == i
    node.receive(0x123, command_payload(c, 3.0, True, 9), 8, 0.01)  # another id: not a command at all
    assert node.counters.commands_rejected == 4 and node.counters.commands_ok == 1
    node.receive(c.frame_id, command_payload(c, 3.0, True, 9), 8, 0.01)  # in step with the last seen
    assert node.applied_command(0.01) == (3.0, True)


def test_node_motor_lag_clamp_and_disable(setup):
    node, c = make_node(setup)
    t = 0.0
    node.receive(c.frame_id, command_payload(c, 2.0, True, 0), 8, t)
    node.frames(t)
    node.advance(PERIOD)
    assert node.plant.state.motor_torque == pytest.approx(2.0 * (1 - math.exp(-PERIOD / MOTOR_TAU)), rel=1e-9)
    for k in range(1, 40):  # 8 N·m asked, the unit clamps at its own 6 N·m
        t = k * PERIOD
        node.receive(c.frame_id, command_payload(c, 8.0, True, k % 16), 8, t)
        node.frames(t)
        node.advance(PERIOD)
    assert node.plant.state.motor_torque == pytest.approx(UNIT_LIMIT, abs=1e-6)
    t = 40 * PERIOD
    node.receive(c.frame_id, command_payload(c, 8.0, False, 40 % 16), 8, t)
    assert node.applied_command(t) == (0.0, False)
    node.frames(t)
    node.advance(PERIOD)
    assert node.plant.state.motor_torque == 0.0  # at once, no lag


def test_node_non_finite_torque_is_not_applied(setup):
    node, c = make_node(setup)
    node.receive(c.frame_id, command_payload(c, 2.0, True, 0), 8, 0.0)
    node.cmd_torque = math.nan  # as if a decoder let one through
    assert node.applied_command(0.0) == (0.0, False)


def test_node_resynchronises_the_counter_after_a_timeout(setup):
    node, c = make_node(setup)
    node.receive(c.frame_id, command_payload(c, 2.0, True, 5), 8, 0.0)
    assert node.applied_command(1.0) == (0.0, False)  # timed out
    node.receive(c.frame_id, command_payload(c, 1.0, True, 0), 8, 1.0)  # a restarted controller
    assert node.applied_command(1.0) == (1.0, True)


# ---------------------------------------------------------------------------
# each steering message at its own declared period (a profile's period_s)

REPO = Path(__file__).resolve().parents[1]


def reference_at(tmp_path, period_s: float):
    """A node of the reference profile whose EPS_Status is declared at ``period_s``."""
    profile = yaml.safe_load((REPO / "config" / "units" / "reference.yaml").read_text(encoding="utf-8"))
    profile["dbc"] = str(REPO / "dbc" / "hgs_eps.dbc")
    profile["messages"]["EPS_Status"]["period_s"] = period_s
    path = tmp_path / "reference-at-its-period.yaml"
    path.write_text(yaml.safe_dump(profile, sort_keys=False), encoding="utf-8")
    cfg = make_config("unused", f"unit={path}")
    params = build_params(cfg)
    return build_node(start_up(cfg, simulated=True, params=params)), params.protocol


def steering_cycles(node, protocol, cycles, times=None) -> list[tuple[int, int]]:
    """(cycle, counter) of every EPS_Status frame the node sends over ``cycles`` cycles (or at
    the cycles of ``times``), as a steering unit does, with its vehicle frames every cycle."""
    sent = []
    for k in (times if times is not None else range(cycles)):
        frames = node.frames(k * PERIOD)
        assert sum(f.arbitration_id == protocol.vehicle[0].frame_id for f in frames) == 1  # every cycle
        for f in frames:
            if f.arbitration_id == protocol.steering.frame_id:
                reason, _, counter, _ = protocol.steering.check(bytes(f.data), f.dlc)
                assert reason == RejectReason.NONE
                sent.append((k, counter))
        node.advance(PERIOD)
    return sent


def test_a_steering_message_of_50_hz_goes_out_on_its_own_grid_from_120_hz_cycles(tmp_path):
    node, protocol = reference_at(tmp_path, 0.02)
    sent = steering_cycles(node, protocol, 120)
    cycles = [k for k, _ in sent]
    # the first cycle at or after each n·20 ms: gaps of 3, 2, 3, 2, 2 cycles, 20 ms on average
    assert cycles == [math.ceil(n * 2.4 - 1e-9) for n in range(50)]
    assert [b - a for a, b in zip(cycles, cycles[1:])][:10] == [3, 2, 3, 2, 2, 3, 2, 3, 2, 2]
    assert all(-1e-9 <= k * PERIOD - n * 0.02 < PERIOD for n, k in enumerate(cycles))  # less than a cycle late
    # the counter steps once per frame sent, not per cycle
    assert [c for _, c in sent] == [n % 16 for n in range(50)]


def test_after_skipped_cycles_a_message_goes_out_once_and_keeps_its_grid(tmp_path):
    node, protocol = reference_at(tmp_path, 0.02)
    # cycles 0, then 10 (the emulator overran 9), then on: no burst of the missed frames
    sent = steering_cycles(node, protocol, 0, times=[0, 10, 11, 12, 13, 14, 15])
    assert [k for k, _ in sent] == [0, 10, 12, 15]  # 0 ms; 83 ms for the 20-80 ms points; 100 ms; 120 ms
    assert [c for _, c in sent] == [0, 1, 2, 3]
    assert next_send(10 * PERIOD, 0.02) == pytest.approx(0.1)
    assert next_send(12 * PERIOD, 0.02) == pytest.approx(0.12)  # 12 cycles is 100 ms, within rounding


@pytest.mark.parametrize("period_s", [0.0, PERIOD, 0.005], ids=["the runtime's", "the cycle's", "shorter"])
def test_a_message_at_the_cycles_period_or_faster_goes_out_every_cycle(tmp_path, period_s):
    node, protocol = reference_at(tmp_path, period_s)
    assert [k for k, _ in steering_cycles(node, protocol, 30)] == list(range(30))


def test_embedded_emulator_runs_half_a_period_after_the_loops_deadlines():
    """Beside the live loop in one process, the plant's cycles fall between the loop's
    deadlines (both on the grid of whole periods of perf_counter), so its python work
    never holds the GIL at a deadline of the loop."""
    from hgs_runtime.live.loop import LiveLoop
    from hgs_runtime.sim.emulator import PHASE_EMBEDDED

    channel = new_channel()
    cfg = make_config(channel)
    params = build_params(cfg)
    wakes: list[float] = []
    node = build_node(start_up(cfg, simulated=True, params=params))
    # the emulator's cycle time on its clock, when it generates its frames
    tapped = FramesTap(node, lambda t, out: wakes.append(time.perf_counter()))
    bus = virtual_bus(channel)
    emu = Emulator(tapped, bus, params.period, phase=PHASE_EMBEDDED)
    th = threading.Thread(target=emu.run, args=(0.35,), daemon=True)
    lat: list[float] = []
    loop_bus = virtual_bus(channel)

    def on_cycle(*_):
        lat.append(time.perf_counter())
        if len(lat) >= 30:
            loop.stop_now()

    # stopped after 30 cycles: a timed run shorter than live.shutdown_ramp_s would ramp out
    # (and end) at its first cycle
    loop = LiveLoop(params, loop_bus, cfg.live, cfg.watchdog.late_threshold_s, on_cycle=on_cycle)
    th.start()
    try:
        loop.run(5.0)  # (a bound in case the loop stalls; stop_now ends it after 30 cycles)
    finally:
        th.join(2.0)
        bus.shutdown()
        loop_bus.shutdown()
    T = params.period
    phases = sorted((w / T) % 1.0 for w in wakes)
    # the emulator wakes at (n + 0.5)·T, a little late at most; the loop at whole n·T
    assert len(phases) >= 20
    assert 0.5 <= phases[len(phases) // 2] < 0.75, phases[len(phases) // 2]
    # the loop's cycles end shortly after whole n·T (wake, drain, step, send: well under T/2)
    loop_phases = sorted((w / T) % 1.0 for w in lat)
    assert len(loop_phases) == 30
    assert loop_phases[len(loop_phases) // 2] < 0.3, loop_phases[len(loop_phases) // 2]
