"""Tests of the pure control step: nominal guidance, every watchdog path, the output checker.

Every torque/enable asserted here is the one decoded from the command frame payload
with the protocol's command codec, i.e. what would go on the bus. "The very cycle"
means the cycle whose inputs first show the condition.

The default config is used throughout (config/default.yaml: chapter4 course, 120 Hz,
hg-normal preset, 5 N·m / 5 N·m/s up / 20 N·m/s down, ramp in 1 s, ramp out 0.5 s,
stale after 3 periods, 3 bad frames of 10 fault, 3 misses in 120 cycles fault).
"""

from __future__ import annotations

import math

import pytest

import hgs_runtime.core.command as command_mod
import hgs_runtime.core.step as step_mod
from hgs_runtime.core.limits import Limited
from hgs_runtime.core.checker import Violation
from hgs_runtime.configuration.settings import load_config
from hgs_runtime.course import CourseStatus
from hgs_runtime.protocol import RejectReason
from hgs_runtime.core.step import Frame
from hgs_runtime.core.supervisor import Fault, Inhibit, State
from stepkit import ControlValues, Rig, params_for
from hgs_runtime._accel import pure_python_only

CFG = load_config()
PERIOD = 1.0 / CFG.rate_hz
MAX_T = CFG.limits.max_torque_nm
RATE_UP = CFG.limits.rate_up_nm_per_s
RAMP_IN = CFG.limits.ramp_in_s
RAMP_OUT = CFG.limits.ramp_out_s
T_NEAR = CFG.lane_errors.near_time_s
V60 = 60.0 / 3.6
# hg-normal (thesis study I + Table 4.5)
K1, A1, A2, A3, A4 = 0.25, 1.9, 0.05, 38.0, 1.9
RES = params_for().config.command.limits.resolution  # command signal resolution (0.001 N·m)
N_OUT = int(round(RAMP_OUT / PERIOD))  # cycles of a ramp out


def cut(c) -> None:
    """The command of this cycle is 0 and disabled, on the bus and in the record."""
    assert c.torque == 0.0 and c.enable is False
    assert c.record.guidance_torque_nm == 0.0 and c.record.enable is False


def assert_ramps_out(cycles, monotone: bool = True) -> None:
    """A ramp, not a cut: the gain falls by period/ramp_out_s per cycle, |torque| stays
    within gain·|clamped raw|, reaches 0 within ramp_out_s and stays 0, disabled at the
    end. With ``monotone`` (constant errors) |torque| never grows either."""
    mags = [abs(c.torque) for c in cycles]
    gains = [c.record.ramp_gain for c in cycles]
    assert mags[0] > 0.0, "the first cycle already cut the torque: a ramp was expected"
    step_down = PERIOD / RAMP_OUT
    for a, b in zip(gains, gains[1:]):
        assert b == pytest.approx(max(0.0, a - step_down), abs=1e-6)
    for c in cycles:
        r = c.record
        assert abs(c.torque) <= r.ramp_gain * min(abs(r.torque_raw_nm), MAX_T) + RES
    if monotone:
        assert all(b <= a + 1e-12 for a, b in zip(mags, mags[1:])), mags
    zero_at = next(i for i, m in enumerate(mags) if m == 0.0)
    assert zero_at <= N_OUT, f"0 reached after {zero_at} cycles, ramp_out_s allows {N_OUT}"
    assert all(m == 0.0 for m in mags[zero_at:])
    assert cycles[-1].enable is False


# ---------------------------------------------------------------------------
# nominal


@pytest.mark.parametrize("offset", [1.0, -1.0])
def test_nominal_ramp_in_active_and_sign(offset):
    rig = Rig()
    rig.vehicle.offset = offset  # + left of the centreline, on the 1000 m straight, 60 km/h
    assert rig.state.sup.state == State.STANDBY
    cs = rig.run_for(RAMP_IN + 0.5)
    states = [c.sup_state for c in cs]
    assert states[0] == State.RAMP_IN
    first_active = states.index(State.ACTIVE)
    # the gain climbs once per cycle, so ACTIVE is reached after ramp_in_s (±1 period)
    assert abs((first_active + 1) * PERIOD - RAMP_IN) <= PERIOD + 1e-9
    assert all(s == State.RAMP_IN for s in states[:first_active])
    assert all(s == State.ACTIVE for s in states[first_active:])
    torques = [c.torque for c in cs]
    # left of centre -> negative (rightward) torque, and vice versa
    assert all(math.copysign(1.0, t) == -math.copysign(1.0, offset) for t in torques if t != 0.0)
    assert all(c.enable for c in cs)
    assert max(abs(t) for t in torques) <= MAX_T
    prev = 0.0
    for c in cs:
        assert abs(c.torque) - abs(prev) <= RATE_UP * PERIOD + RES
        assert c.torque == c.outputs.torque == c.record.guidance_torque_nm
        prev = c.torque
    # steady: K1·a1·e_y with e_y = -offset (no yaw, no drift), quantised toward zero
    expected = K1 * A1 * -offset
    assert abs(cs[-1].torque - expected) <= RES + 1e-12
    assert abs(cs[-1].torque) <= abs(expected) + 1e-9  # quantised toward zero, never beyond
    # the ramp: the target is the gain times the raw torque
    mid = cs[first_active // 2]
    assert mid.record.torque_target_nm == pytest.approx(mid.record.ramp_gain * mid.record.torque_raw_nm)
    assert 0.3 < mid.record.ramp_gain < 0.7


def test_large_error_clamped_to_max_and_rate_limited():
    rig = Rig()
    c = rig.settle(0.2)
    assert c.torque == 0.0 and c.sup_state == State.ACTIVE  # on the centreline
    rig.vehicle.offset, rig.vehicle.yaw_rel = 0.5, 0.5  # left of centre, heading left
    cs = rig.run_for(1.5)
    assert all(c.record.torque_raw_nm < -MAX_T for c in cs)  # raw beyond the bound
    prev = 0.0
    for c in cs:
        assert c.torque <= 0.0
        assert abs(c.torque) <= MAX_T
        assert abs(c.torque) - abs(prev) <= RATE_UP * PERIOD + RES
        prev = c.torque
    assert cs[-1].torque == pytest.approx(-MAX_T, abs=RES)
    assert cs[-1].record.torque_target_nm == -MAX_T
    # 5 N·m at 5 N·m/s takes at least a second
    reached = next(i for i, c in enumerate(cs) if abs(c.torque) >= MAX_T - RES)
    assert (reached + 1) * PERIOD >= MAX_T / RATE_UP - PERIOD


@pytest.mark.parametrize("offset,yaw_rel", [(0.5, 0.1), (-0.5, -0.1), (0.5, -0.05)])
def test_record_terms_and_error_signs(offset, yaw_rel):
    rig = Rig()
    rig.vehicle.offset, rig.vehicle.yaw_rel = offset, yaw_rel
    c = rig.settle(0.3)
    r = c.record
    # straight, heading 0: near point offset = offset + v·t_near·sin(yaw); e_y is minus it
    assert r.e_y_m == pytest.approx(-(offset + V60 * T_NEAR * math.sin(yaw_rel)), abs=2e-3)
    # e_theta = tangent heading at the far point (0) minus movement direction
    assert r.e_theta_rad == pytest.approx(-yaw_rel, abs=2e-4)
    assert r.lateral_offset_m == pytest.approx(offset, abs=1e-3)
    assert r.term_lateral_nm == pytest.approx(K1 * A1 * r.e_y_m)
    assert r.term_heading_nm == pytest.approx(K1 * A3 * r.e_theta_rad)
    assert r.term_lateral_rate_nm == pytest.approx(K1 * A2 * r.de_y_mps)
    assert r.term_heading_rate_nm == pytest.approx(K1 * A4 * r.de_theta_radps)
    total = r.term_lateral_nm + r.term_lateral_rate_nm + r.term_heading_nm + r.term_heading_rate_nm
    assert total == pytest.approx(r.torque_raw_nm, abs=1e-12)
    assert math.copysign(1, c.torque) == math.copysign(1, r.torque_raw_nm)


def test_lateral_drift_gives_rate_term():
    rig = Rig()
    rig.settle(0.2)
    drift = 0.3  # m/s to the left
    for _ in range(60):
        rig.vehicle.offset += drift * PERIOD
        c = rig.run()
    r = c.record
    assert r.de_y_mps == pytest.approx(-drift, rel=0.05)  # centreline moves away to the right
    assert r.term_lateral_rate_nm == pytest.approx(K1 * A2 * r.de_y_mps)
    assert r.torque_raw_nm < 0.0


# ---------------------------------------------------------------------------
# stale inputs


def test_stale_steering_cuts_in_that_cycle_and_latches():
    rig, t0 = Rig.active()
    for k in (1, 2, 3):  # ages of 1..3 periods: still fresh enough
        c = rig.run(steering=False)
        assert c.sup_state == State.ACTIVE and c.torque == t0, k
    c = rig.run(steering=False)  # age 4 periods > 3
    assert c.record.steering_age_s == pytest.approx(4 * PERIOD)
    assert c.sup_state == State.FAULT and c.fault == Fault.STEERING_STALE
    cut(c)
    # frames come back: the fault stays latched
    for c in rig.run_for(1.0):
        assert c.fault == Fault.STEERING_STALE and c.sup_state == State.FAULT
        cut(c)


def test_stale_vehicle_cuts_in_that_cycle_and_latches():
    rig, t0 = Rig.active()
    for _ in range(3):
        c = rig.run(vehicle=False)
        assert c.sup_state == State.ACTIVE and c.torque == t0
        assert not c.record.new_vehicle_sample
    c = rig.run(vehicle=False)
    assert c.record.vehicle_age_s == pytest.approx(4 * PERIOD)
    assert c.fault == Fault.VEHICLE_STALE and c.sup_state == State.FAULT
    cut(c)
    for c in rig.run_for(1.0):
        assert c.fault == Fault.VEHICLE_STALE
        cut(c)


def test_first_steering_frame_after_stale_gap_resynchronises_counter():
    rig, _ = Rig.active()
    rig.run_n(10, steering=False)  # stale; the unit kept counting while its frames were lost
    rig.steer_counter = (rig.steer_counter + 10) % 16
    c = rig.run()
    assert c.record.rejected == 0
    assert c.record.steering_age_s == 0.0


# ---------------------------------------------------------------------------
# bad frames


def _bad_steering(rig: Rig, kind: str, **values) -> Frame:
    if kind == "crc":
        return rig.steering_frame(corrupt="crc", advance=False, **values)
    if kind == "dlc":
        return rig.steering_frame(corrupt="dlc", advance=False, **values)
    if kind == "repeated":
        return rig.steering_frame(counter=rig.steer_counter - 1, **values)
    if kind == "jump":
        return rig.steering_frame(counter=rig.steer_counter + 2, **values)
    raise ValueError(kind)


REASON = {"crc": "CRC", "dlc": "DLC", "repeated": "REPEATED", "jump": "COUNTER"}


@pytest.mark.parametrize("kind", ["crc", "dlc", "repeated", "jump"])
def test_bad_steering_frame_ignored_and_counted(kind):
    rig, t0 = Rig.active()
    rig.steer.driver_torque, rig.steer.wheel_angle = 0.5, 0.1
    c = rig.run()
    assert c.record.driver_torque_nm == pytest.approx(0.5) and c.record.rejected == 0
    before = rig.state.counts.rejected
    # the bad frame carries other values and a unit FAULT state: none of it may be used
    bad = _bad_steering(rig, kind, driver_torque=3.0, wheel_angle=-0.4, unit_state=3)
    c = rig.run([bad, *rig.vehicle_frames()])
    assert c.record.rejected == 1
    assert rig.state.counts.rejected == before + 1
    assert c.record.driver_torque_nm == pytest.approx(0.5)
    assert c.record.wheel_angle_rad == pytest.approx(0.1, abs=0.002)
    assert c.record.unit_state == 1
    assert c.sup_state == State.ACTIVE and c.fault == Fault.NONE
    assert c.torque == t0
    assert c.events_named("frame_rejected") == [{"message": rig.protocol.steering.name, "reason": REASON[kind]}]
    # a single bad frame does not fault, and the next good one is taken
    c = rig.run()
    assert c.record.rejected == 0 and c.fault == Fault.NONE
    assert c.record.steering_age_s == 0.0


@pytest.mark.parametrize("kind", ["crc", "dlc"])
def test_bad_vehicle_frame_ignored_and_counted(kind):
    rig, t0 = Rig.active(offset=1.0)
    c0 = rig.run()
    x0 = c0.record.x_m
    # pose frame damaged, carrying a position 1.5 m right of centre: must not be used
    frames = rig.vehicle_frames(corrupt={0: kind}, y=-1.5)
    c = rig.run([rig.steering_frame(), *frames])
    assert c.record.rejected == 1 and rig.state.counts.rejected == 1
    assert not c.record.new_vehicle_sample
    assert c.record.x_m == x0 and c.record.y_m == pytest.approx(1.0, abs=1e-3)
    assert c.record.e_y_m == c0.record.e_y_m
    assert c.torque == t0 < 0.0 and c.fault == Fault.NONE
    c = rig.run()
    assert c.record.new_vehicle_sample and c.record.rejected == 0


def test_bad_control_frame_ignored():
    rig, t0 = Rig.active(control=True)
    frames = rig.regular_frames(control=False)
    bad = rig.control_frame(enable_request=0, preset=0, corrupt="crc", advance=False)
    c = rig.run([*frames, bad])
    assert c.record.rejected == 1
    assert c.record.requested and c.record.preset == 1
    assert c.sup_state == State.ACTIVE and c.torque == t0


def test_out_of_range_value_in_default_dbc():
    """A raw value outside the DBC [min|max] is rejected; needs a signal with a narrower range."""
    p = params_for().protocol
    for codec in (p.steering, *p.vehicle, p.control):
        for f in codec.fields:
            lo = (-(f.mask + 1) // 2 if f.sign_bit else 0) * f.factor + f.offset
            hi = (f.mask // 2 if f.sign_bit else f.mask) * f.factor + f.offset
            if min(lo, hi) < f.minimum or max(lo, hi) > f.maximum:
                pytest.fail(f"{codec.name}.{f.name} has a narrow range: write the test against it")
    pytest.skip("every mapped signal of dbc/hgs_eps.dbc declares [min|max] = its full raw range, "
                "so no raw value is out of range (covered with a narrowed DBC below)")


def test_out_of_range_value_rejected_with_narrowed_dbc(tmp_path):
    src = (params_for().protocol.dbc_path)
    text = open(src).read()
    old = 'SG_ DriverTorque : 0|16@1- (0.005,0) [-163.84|163.835] "Nm" HGS'
    assert old in text
    dbc = tmp_path / "narrow.dbc"
    dbc.write_text(text.replace(old, 'SG_ DriverTorque : 0|16@1- (0.005,0) [-20|20] "Nm" HGS'))
    rig = Rig(overrides=[f"protocol.dbc={dbc}"])
    rig.vehicle.offset = 1.0
    rig.steer.driver_torque = 1.0
    c = rig.settle(0.2)
    t0 = c.torque
    bad = rig.steering_frame(driver_torque=25.0, advance=False)  # raw 5000 fits 16 bits, not [-20|20]
    c = rig.run([bad, *rig.vehicle_frames()])
    assert c.record.rejected == 1
    assert c.events_named("frame_rejected")[0]["reason"] == RejectReason.RANGE.name
    assert c.record.driver_torque_nm == pytest.approx(1.0)
    assert c.torque == t0 and c.fault == Fault.NONE


def test_steering_invalid_only_when_persistent():
    rig, t0 = Rig.active()
    pattern = "bgggbggg"  # 2 bad of the last 10: no fault
    for ch in pattern:
        if ch == "b":
            c = rig.run([rig.steering_frame(corrupt="crc", advance=False), *rig.vehicle_frames()])
        else:
            c = rig.run()
        assert c.fault == Fault.NONE and c.sup_state == State.ACTIVE
        assert c.torque == t0
    c = rig.run([rig.steering_frame(corrupt="crc", advance=False), *rig.vehicle_frames()])
    assert c.fault == Fault.STEERING_INVALID and c.sup_state == State.FAULT  # 3rd of the last 9
    cut(c)
    assert rig.state.counts.rejected == 3


def test_isolated_bad_frames_never_fault():
    rig, _ = Rig.active()
    for i in range(360):
        if i % 6 == 0:  # never more than 2 bad in any 10 frames
            c = rig.run([rig.steering_frame(corrupt="crc", advance=False), *rig.vehicle_frames()])
            assert c.record.rejected == 1
        else:
            c = rig.run()
        assert c.fault == Fault.NONE and c.sup_state == State.ACTIVE
    assert rig.state.counts.rejected == 60


def test_vehicle_invalid_only_when_persistent():
    rig, _ = Rig.active()
    for i, ch in enumerate("bgbgb"):
        frames = rig.vehicle_frames(corrupt={0: "crc"} if ch == "b" else None)
        c = rig.run([rig.steering_frame(), *frames])
        if i < 4:
            assert c.fault == Fault.NONE, i
    assert c.fault == Fault.VEHICLE_INVALID
    cut(c)


# ---------------------------------------------------------------------------
# vehicle-state pairing


def test_vehicle_frames_paired_by_sequence():
    rig, _ = Rig.active()
    c = rig.run()
    assert c.record.new_vehicle_sample
    x_prev = c.record.x_m
    # pose and motion of different instants: not combined
    rig.vehicle.station += 5.0
    c = rig.run([rig.steering_frame(), *rig.vehicle_frames(seqs=(7, 8))])
    assert not c.record.new_vehicle_sample
    assert c.record.x_m == x_prev
    assert c.record.vehicle_age_s == pytest.approx(PERIOD)
    # the matching motion frame arrives: now they pair
    motion = rig.vehicle_frames(seq=7)[1]
    c = rig.run([rig.steering_frame(), motion])
    assert c.record.new_vehicle_sample and c.record.vehicle_age_s == 0.0
    assert c.record.x_m != x_prev
    # equal sequence in one cycle: combined
    c = rig.run([rig.steering_frame(), *rig.vehicle_frames(seq=9)])
    assert c.record.new_vehicle_sample


def test_complete_instant_used_when_the_drain_ends_between_parts_of_the_next():
    """A cycle held up for 4 periods drains the frames of several instants; the drain
    ends after the pose of the newest one, before its motion frame. The newest complete
    instant it holds is a fresh sample: no VEHICLE_STALE (its motion follows next cycle)."""
    rig, t0 = Rig.active(overrides=("watchdog.deadline_misses_to_fault=120",
                                    "watchdog.deadline_miss_window_cycles=120"))
    backlog = []
    for _ in range(4):
        backlog += [rig.steering_frame(), *rig.vehicle_frames()]
        x_seen = rig.vehicle_xy()[0]
        rig.vehicle.station += rig.vehicle.speed * PERIOD
    x_next = rig.vehicle_xy()[0]
    newest = rig.vehicle_frames()  # pose, motion of the next instant
    c = rig.run([*backlog, rig.steering_frame(), newest[0]], missed=4)
    assert c.fault == Fault.NONE and c.sup_state == State.ACTIVE
    assert c.record.new_vehicle_sample and c.record.vehicle_age_s == 0.0
    assert c.record.x_m == pytest.approx(x_seen, abs=0.01)  # the last complete instant
    # its motion frame arrives in the next cycle: that instant is combined then
    c = rig.run([rig.steering_frame(), newest[1]])
    assert c.record.new_vehicle_sample and c.fault == Fault.NONE
    assert c.record.x_m == pytest.approx(x_next, abs=0.01) and abs(x_next - x_seen) > 0.1


def test_vehicle_frames_never_paired_go_stale():
    rig, _ = Rig.active()
    for k in range(4):
        c = rig.run([rig.steering_frame(), *rig.vehicle_frames(seqs=(2 * k % 16, (2 * k + 1) % 16))])
    assert c.fault == Fault.VEHICLE_STALE


# ---------------------------------------------------------------------------
# steering unit state


def test_unit_fault_cuts_at_once():
    rig, t0 = Rig.active()
    rig.steer.unit_state = 3
    c = rig.run()
    assert c.fault == Fault.STEERING_UNIT_FAULT and c.sup_state == State.FAULT
    assert c.record.unit_state == 3
    cut(c)


def test_unit_init_inhibits_with_ramp_out_and_resumes():
    rig, t0 = Rig.active()
    rig.steer.unit_state = 0
    cs = rig.run_n(N_OUT + 10)
    assert all(c.sup_state == State.INHIBITED and c.inhibit == Inhibit.UNIT_NOT_READY for c in cs)
    assert all(c.fault == Fault.NONE for c in cs)
    assert_ramps_out(cs)
    rig.steer.unit_state = 1
    c = rig.run()
    assert c.sup_state == State.RAMP_IN
    c = rig.activate()
    assert c.torque != 0.0


# ---------------------------------------------------------------------------
# lane change


def _into_next_lane(rig: Rig):
    rig.vehicle.offset = -(CFG_LANE_HALF + CFG.watchdog.lane_change_margin_m + 0.2)
    return rig.run_n(N_OUT + 5)


CFG_LANE_HALF = params_for().course.lane_width / 2.0


def test_lane_change_ramps_out_and_latches():
    rig, t0 = Rig.active(offset=-1.0)
    assert t0 > 0.0
    # just inside boundary + margin: no lane change
    rig.vehicle.offset = -(CFG_LANE_HALF + CFG.watchdog.lane_change_margin_m - 0.05)
    c = rig.run()
    assert c.sup_state == State.ACTIVE and not c.record.lane_change
    cs = _into_next_lane(rig)
    assert cs[0].record.lane_change
    assert all(c.sup_state == State.LANE_CHANGE and c.fault == Fault.NONE for c in cs)
    assert_ramps_out(cs, monotone=False)  # the error jumped: |torque| may rise while the gain falls
    # back in the ego lane: stays off (latched)
    rig.vehicle.offset = -1.0
    for c in rig.run_for(3.0):
        assert c.sup_state == State.LANE_CHANGE and not c.record.lane_change
        cut(c)


def test_lane_change_released_by_fault_reset_edge():
    rig, _ = Rig.active(offset=-1.0, control=True)
    _into_next_lane(rig)
    rig.control.fault_reset = 1  # reset while still out of the lane: no release
    c = rig.run()
    assert c.sup_state == State.LANE_CHANGE
    rig.vehicle.offset = -1.0
    for c in rig.run_for(0.5):  # reset held: no new edge
        assert c.sup_state == State.LANE_CHANGE
    rig.control.fault_reset = 0
    assert rig.run().sup_state == State.LANE_CHANGE
    rig.control.fault_reset = 1
    c = rig.run()
    assert c.sup_state == State.RAMP_IN
    c = rig.activate()
    assert c.torque > 0.0


def test_lane_change_released_by_enable_request_edge():
    rig, _ = Rig.active(offset=-1.0, control=True)
    _into_next_lane(rig)
    rig.vehicle.offset = -1.0
    rig.control.enable_request = 0
    for c in rig.run_for(0.3):
        assert c.sup_state == State.LANE_CHANGE
        cut(c)
    rig.control.enable_request = 1
    c = rig.run()
    assert c.sup_state == State.RAMP_IN
    assert rig.activate().torque > 0.0


def test_lane_change_rearm_after_configured_time():
    rig, _ = Rig.active(offset=-1.0, overrides=["watchdog.lane_change_rearm_s=2"])
    _into_next_lane(rig)
    rig.vehicle.offset = -1.0
    n = int(round(2.0 / PERIOD))
    cs = rig.run_n(n + 1)
    # the first in-lane cycle starts the timer; 2 s later guidance is re-armed
    assert all(c.sup_state == State.LANE_CHANGE for c in cs[:n])
    assert cs[n].sup_state == State.RAMP_IN
    assert rig.activate().torque > 0.0


def test_lane_change_rearm_timer_restarts_when_leaving_again():
    rig, _ = Rig.active(offset=-1.0, overrides=["watchdog.lane_change_rearm_s=2"])
    _into_next_lane(rig)
    rig.vehicle.offset = -1.0
    rig.run_for(1.5)
    _into_next_lane(rig)
    rig.vehicle.offset = -1.0
    cs = rig.run_for(1.9)
    assert all(c.sup_state == State.LANE_CHANGE for c in cs)


@pytest.mark.parametrize("signal", [1, 2, 3])
def test_turn_signal_is_a_lane_change(signal):
    rig, t0 = Rig.active()
    rig.vehicle.turn_signal = signal
    cs = rig.run_n(N_OUT + 5)
    assert cs[0].record.turn_signal == signal and cs[0].record.lane_change
    assert all(c.sup_state == State.LANE_CHANGE for c in cs)
    assert_ramps_out(cs)
    rig.vehicle.turn_signal = 0
    for c in rig.run_for(1.0):
        assert c.sup_state == State.LANE_CHANGE
        cut(c)


# ---------------------------------------------------------------------------
# inhibits that resume by themselves


def test_low_speed_inhibits_and_resumes():
    rig, t0 = Rig.active()
    rig.vehicle.speed = CFG.watchdog.min_speed_mps - 0.5
    cs = rig.run_n(N_OUT + 5)
    assert all(c.sup_state == State.INHIBITED and c.inhibit == Inhibit.LOW_SPEED for c in cs)
    assert_ramps_out(cs)
    rig.vehicle.speed = V60
    c = rig.run()
    assert c.sup_state == State.RAMP_IN and c.inhibit == Inhibit.NONE
    assert rig.activate().torque != 0.0


def test_far_from_centreline_is_off_course_in_record_and_ramps_out():
    rig, t0 = Rig.active()
    rig.vehicle.offset = CFG.lane_errors.max_course_offset_m + 5.0
    cs = rig.run_n(N_OUT + 5)
    assert all(c.inhibit == Inhibit.OFF_COURSE and c.fault == Fault.NONE for c in cs)
    assert_ramps_out(cs, monotone=False)


def test_far_from_centreline_inhibits_and_resumes_by_itself():
    rig, _ = Rig.active()
    rig.vehicle.offset = CFG.lane_errors.max_course_offset_m + 5.0
    cs = rig.run_n(N_OUT + 5)
    assert all(c.sup_state == State.INHIBITED for c in cs)
    rig.vehicle.offset = 1.0
    rig.run()
    assert rig.activate().torque < 0.0


def test_past_course_end_inhibits_off_course():
    rig = Rig()
    rig.vehicle.station = rig.course.length - 60.0
    c = rig.settle(0.1)
    t0 = c.torque
    assert c.sup_state == State.ACTIVE
    rig.vehicle.offset = 0.0
    cs = rig.run_for(4.0)  # drives over the end of the course
    i = next(k for k, c in enumerate(cs) if c.inhibit == Inhibit.OFF_COURSE)
    assert cs[i].record.course_status != CourseStatus.ON_COURSE
    rest = cs[i:]
    assert all(c.sup_state == State.INHIBITED and c.inhibit == Inhibit.OFF_COURSE for c in rest)
    assert any(c.record.course_status == CourseStatus.PAST_END for c in rest)
    assert all(not c.record.lane_change and c.fault == Fault.NONE for c in rest)
    assert all(c.torque == 0.0 and not c.enable for c in rest[N_OUT:])


def test_before_course_start_inhibits_then_resumes_by_itself():
    rig = Rig()
    rig.vehicle.station = -30.0
    rig.vehicle.offset = 1.0
    cs = rig.run_for(3.0)
    assert cs[0].inhibit == Inhibit.OFF_COURSE
    assert cs[0].record.course_status == CourseStatus.BEFORE_START
    assert cs[0].sup_state == State.INHIBITED and cs[0].torque == 0.0
    on = next(k for k, c in enumerate(cs) if c.inhibit == Inhibit.NONE)
    assert cs[on].record.station_m >= 0.0
    assert all(c.torque == 0.0 for c in cs[:on])
    assert cs[on].sup_state == State.RAMP_IN
    assert rig.activate().torque < 0.0


def test_vehicle_jump_along_course_is_tracked():
    rig = Rig()
    rig.vehicle.station = 100.0
    rig.settle(0.1)
    rig.vehicle.station, rig.vehicle.offset = 1700.0, 0.5  # on the straight after the curve
    cs = rig.run_for(0.5)
    assert cs[-1].record.station_m == pytest.approx(1700.0 + 0.5 * V60, abs=1.0)
    assert cs[-1].record.lateral_offset_m == pytest.approx(0.5, abs=1e-2)
    assert cs[-1].record.course_status == CourseStatus.ON_COURSE


# ---------------------------------------------------------------------------
# deadline misses


def test_three_misses_in_window_fault():
    rig, t0 = Rig.active()
    c = rig.run(missed=1)
    assert c.fault == Fault.NONE and c.record.missed == 1
    rig.run_n(40)
    assert rig.run(missed=1).fault == Fault.NONE
    rig.run_n(40)
    c = rig.run(missed=1)  # third miss within 120 cycles
    assert c.fault == Fault.DEADLINE_MISSED and c.sup_state == State.FAULT
    cut(c)


def test_two_misses_do_not_fault():
    rig, t0 = Rig.active()
    rig.run(missed=1)
    rig.run_n(30)
    rig.run(missed=1)
    for c in rig.run_for(2.0):
        assert c.fault == Fault.NONE and c.sup_state == State.ACTIVE


def test_misses_spread_beyond_window_do_not_fault():
    rig, _ = Rig.active()
    for _ in range(5):
        c = rig.run(missed=1)
        assert c.fault == Fault.NONE
        rig.run_n(CFG.watchdog.deadline_miss_window_cycles // 2 + 5)
    assert rig.state.counts.missed == 5


def test_burst_of_three_misses_faults_at_once():
    rig, _ = Rig.active()
    c = rig.run(missed=3)
    assert c.fault == Fault.DEADLINE_MISSED
    cut(c)


# ---------------------------------------------------------------------------
# every fault cuts torque and enable in the very cycle


def _stale(rig, **kw):
    rig.run_n(3, **kw)
    return rig.run(**kw)


def _bad_n(rig, n, make):
    for _ in range(n - 1):
        c = make()
        assert c.fault == Fault.NONE
    return make()


FAULT_CASES = {
    "error-frame": (Fault.BUS_ERROR, lambda r: r.run(extra=[r.error_frame()])),
    "bus-error-flag": (Fault.BUS_ERROR, lambda r: r.run(bus_error=True)),
    "tx-failed": (Fault.SEND_FAILED, lambda r: r.run(tx_failed=True)),
    "foreign-command": (Fault.FOREIGN_COMMAND, lambda r: r.run(extra=[r.command_frame(1.0)])),
    "unit-fault": (Fault.STEERING_UNIT_FAULT, lambda r: r.run([r.steering_frame(unit_state=3), *r.vehicle_frames()])),
    "deadline": (Fault.DEADLINE_MISSED, lambda r: r.run(missed=3)),
    "steering-stale": (Fault.STEERING_STALE, lambda r: _stale(r, steering=False)),
    "vehicle-stale": (Fault.VEHICLE_STALE, lambda r: _stale(r, vehicle=False)),
    "steering-invalid": (Fault.STEERING_INVALID, lambda r: _bad_n(r, 3, lambda: r.run(
        [r.steering_frame(corrupt="crc", advance=False), *r.vehicle_frames()]))),
    "vehicle-invalid": (Fault.VEHICLE_INVALID, lambda r: _bad_n(r, 2, lambda: r.run(
        [r.steering_frame(), *r.vehicle_frames(corrupt={0: "crc", 1: "crc"})]))),
    "control-invalid": (Fault.CONTROL_INVALID, lambda r: _bad_n(r, 3, lambda: r.run(
        [*r.regular_frames(control=False), r.control_frame(corrupt="crc", advance=False)]))),
}


@pytest.mark.parametrize("name", list(FAULT_CASES))
def test_every_fault_cuts_command_in_that_cycle(name):
    expected, inject = FAULT_CASES[name]
    rig, t0 = Rig.active(control=True)
    c = inject(rig)
    assert rig.cycles[-2].torque != 0.0  # the cycle before still commanded torque
    assert c.fault == expected and c.sup_state == State.FAULT
    cut(c)
    assert any(e[0] == "state_changed" and e[1]["fault"] == expected.name for e in c.outputs.events)
    # latched, also with clean inputs
    for c in rig.run_for(0.3):
        assert c.fault == expected
        cut(c)


def test_unknown_frames_counted_not_rejected():
    rig, t0 = Rig.active()
    c = rig.run(extra=[Frame(0x7F0, bytes(8)) for _ in range(40)])
    assert c.record.rejected == 0 and rig.state.counts.unknown == 40
    assert c.fault == Fault.NONE and c.torque == t0


# ---------------------------------------------------------------------------
# fault reset


def test_fault_reset_only_once_cause_is_gone():
    rig, _ = Rig.active(control=True)
    rig.steer.unit_state = 3
    c = rig.run()
    assert c.fault == Fault.STEERING_UNIT_FAULT
    rig.control.fault_reset = 1  # edge while the unit still reports FAULT
    c = rig.run()
    assert c.sup_state == State.FAULT
    rig.steer.unit_state = 1  # cause gone, but the reset is still held: no edge
    for c in rig.run_for(0.2):
        assert c.sup_state == State.FAULT
        cut(c)
    rig.control.fault_reset = 0
    assert rig.run().sup_state == State.FAULT
    rig.control.fault_reset = 1
    c = rig.run()
    assert c.sup_state == State.RAMP_IN and c.fault == Fault.NONE
    assert abs(c.torque) <= RATE_UP * PERIOD + RES  # ramps in again, no jump
    assert rig.activate().torque != 0.0


def test_operator_reset_input_clears_fault():
    rig, _ = Rig.active()
    c = rig.run(tx_failed=True)
    assert c.fault == Fault.SEND_FAILED
    c = rig.run(reset=True)
    assert c.sup_state == State.RAMP_IN and c.fault == Fault.NONE


def test_first_fault_code_kept_while_latched():
    rig, _ = Rig.active()
    c = rig.run([rig.steering_frame(unit_state=3), *rig.vehicle_frames()])
    assert c.fault == Fault.STEERING_UNIT_FAULT
    for kw in ({"bus_error": True}, {"tx_failed": True}, {"missed": 3}, {"steering": False}):
        c = rig.run(**kw)
        assert c.fault == Fault.STEERING_UNIT_FAULT, kw
        assert rig.decode_status(c.outputs.status)["fault_code"] == Fault.STEERING_UNIT_FAULT


# ---------------------------------------------------------------------------
# control frame


def test_enable_request_off_ramps_out_then_standby():
    rig, t0 = Rig.active(control=True)
    rig.control.enable_request = 0
    cs = rig.run_n(N_OUT + 5)
    assert all(not c.record.requested for c in cs)
    assert_ramps_out(cs)
    states = [c.sup_state for c in cs]
    k = states.index(State.STANDBY)
    assert all(s == State.RAMP_OUT for s in states[:k]) and all(s == State.STANDBY for s in states[k:])
    assert k <= N_OUT
    rig.control.enable_request = 1
    assert rig.run().sup_state == State.RAMP_IN


def test_preset_manual_gives_zero_torque():
    rig, t0 = Rig.active(control=True)
    rig.control.preset = 0
    cs = rig.run_for(1.0)
    assert cs[0].events_named("preset_changed") == [{"preset": "manual"}]
    assert all(c.record.preset == 0 and c.record.torque_raw_nm == 0.0 for c in cs)
    assert cs[-1].torque == 0.0


@pytest.mark.parametrize("index,factor", [(2, 2.0), (3, 4.0)])
def test_preset_scales_torque(index, factor):
    rig, t0 = Rig.active(offset=0.8, control=True)
    raw_normal = rig.cycles[-1].record.torque_raw_nm
    rig.control.preset = index
    cs = rig.run_for(1.0)
    assert cs[0].events_named("preset_changed")
    r = cs[-1].record
    assert r.preset == index
    assert r.torque_raw_nm == pytest.approx(factor * raw_normal, rel=1e-9)
    assert cs[-1].torque == pytest.approx(factor * t0, abs=factor * RES + RES)


# ---------------------------------------------------------------------------
# shutdown


def test_shutdown_ramps_out():
    rig, t0 = Rig.active()
    cs = rig.run_n(N_OUT + 5, shutdown=True)
    assert_ramps_out(cs)
    assert cs[0].sup_state == State.RAMP_OUT
    assert cs[-1].sup_state == State.STANDBY
    assert all(c.fault == Fault.NONE for c in cs)


# ---------------------------------------------------------------------------
# determinism


def _scenario(rig: Rig) -> list:
    rig.control = ControlValues()
    rig.vehicle.offset = 0.7
    rig.run_for(1.2)
    for _ in range(60):
        rig.vehicle.offset -= 0.5 * PERIOD
        rig.vehicle.yaw_rel = -0.02
        rig.run()
    rig.run([rig.steering_frame(corrupt="crc", advance=False), *rig.vehicle_frames()])
    rig.run(missed=1)
    rig.run(late=True)
    rig.vehicle.offset = -2.6
    rig.run_for(0.6)
    rig.vehicle.offset, rig.vehicle.yaw_rel = 0.2, 0.0
    rig.control.fault_reset = 1
    rig.run_for(0.5)
    rig.run(tx_failed=True)
    rig.run_for(0.2)
    return rig.cycles


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (a == b) or (math.isnan(a) and math.isnan(b))
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def test_determinism_same_inputs_same_outputs():
    a = _scenario(Rig())
    b = _scenario(Rig())
    assert len(a) == len(b) > 300
    states = {c.sup_state for c in a}
    assert {State.RAMP_IN, State.ACTIVE, State.LANE_CHANGE, State.FAULT} <= states
    for ca, cb in zip(a, b):
        assert ca.outputs.command == cb.outputs.command
        assert ca.outputs.status == cb.outputs.status
        assert ca.outputs.events == cb.outputs.events
        assert _same(tuple(ca.record), tuple(cb.record)), ca.record.cycle
    # replaying the recorded inputs through a fresh state gives the same frames again
    rig = Rig()
    for ca in a:
        t = ca.inputs.cycle * PERIOD
        rig.state, out, rec = step_mod.step(rig.params, rig.state, ca.inputs, t)
        assert out.command == ca.outputs.command
        assert _same(tuple(rec), tuple(ca.record))


# ---------------------------------------------------------------------------
# the independent output checker


@pure_python_only
def test_output_checker_in_path_over_bound(monkeypatch):
    rig, _ = Rig.active(control=True)
    calls = []

    def bad_limit(prev, raw, gain, dt, lim, **_kw):
        calls.append(raw)
        return Limited(target=50.0, exact=50.0, command=50.0)

    monkeypatch.setattr(command_mod, "limit", bad_limit)
    c = rig.run()
    assert calls, "the step did not call hgs_runtime.core.command.limit"
    cut(c)
    assert c.record.violation == Violation.OVER_BOUND
    assert c.fault == Fault.OUTPUT_CHECK and c.sup_state == State.FAULT
    ev = c.events_named("output_check_failed")
    assert len(ev) == 1 and ev[0]["violation"] == "OVER_BOUND" and ev[0]["torque_nm"] > MAX_T
    assert rig.state.command.violations == 1
    monkeypatch.undo()
    for c in rig.run_for(0.3):  # latched with the real limiter back
        assert c.fault == Fault.OUTPUT_CHECK
        cut(c)
    rig.control.fault_reset = 1
    assert rig.run().sup_state == State.RAMP_IN


@pure_python_only
def test_output_checker_in_path_rate(monkeypatch):
    rig, t0 = Rig.active()

    def jump_limit(prev, raw, gain, dt, lim, **_kw):
        v = prev - 1.0  # 1 N·m in one cycle: far above 5 N·m/s
        return Limited(target=v, exact=v, command=v)

    monkeypatch.setattr(command_mod, "limit", jump_limit)
    c = rig.run()
    cut(c)
    assert c.record.violation == Violation.RATE and c.fault == Fault.OUTPUT_CHECK
    assert c.events_named("output_check_failed")[0]["violation"] == "RATE"


# ---------------------------------------------------------------------------
# status frame


def test_status_frame_reports_cycle():
    rig = Rig()
    rig.vehicle.offset, rig.vehicle.yaw_rel = 0.6, 0.03
    cs = rig.run_for(1.5)
    cs.append(rig.run(missed=1))
    cs.append(rig.run(late=True))
    cs.append(rig.run(tx_failed=True))
    counters = []
    for c in cs:
        assert c.outputs.status is not None  # status_every = 1
        s = rig.decode_status(c.outputs.status)
        assert s["state"] == c.record.state
        assert s["fault_code"] == c.record.fault
        assert s["e_y"] == pytest.approx(c.record.e_y_m, abs=0.0006)
        assert s["e_theta"] == pytest.approx(c.record.e_theta_rad, abs=0.00006)
        counters.append(s["counter"])
    assert {State(c.record.state) for c in cs} >= {State.RAMP_IN, State.ACTIVE, State.FAULT}
    last = rig.decode_status(cs[-1].outputs.status)
    assert last["fault_code"] == Fault.SEND_FAILED and last["state"] == State.FAULT
    assert last["missed_cycles"] == 1 and last["late_cycles"] == 1
    assert cs[-5].record.e_y_m < 0.0 and rig.decode_status(cs[-5].outputs.status)["e_y"] < 0.0
    assert all((b - a) % 16 == 1 for a, b in zip(counters, counters[1:]))


def test_can_messages_step_exactly_like_frames():
    """The live loop hands the step python-can Messages (bytearray data), the replay and the
    lock-step Frames: the same frames give the same commands and records."""
    import can

    def as_message(f: Frame) -> can.Message:
        return can.Message(arbitration_id=f.arbitration_id, data=bytearray(f.data), dlc=f.dlc,
                           is_extended_id=f.is_extended_id, is_error_frame=f.is_error_frame)

    def outputs(c):
        o = c.outputs
        return o.command, o.status, o.torque, o.enable, o.events

    a, b = Rig(), Rig()
    a.vehicle.offset = 0.8
    for k in range(200):
        frames = a.regular_frames()
        if k == 50:
            frames.append(a.steering_frame(corrupt="crc"))  # a rejected one, too
        ca = a.run(frames)
        cb = b.run([as_message(f) for f in frames])
        assert outputs(ca) == outputs(cb)
        assert ca.record == cb.record
    assert a.cycles[-1].record.state == State.ACTIVE
    assert a.state.counts.rejected == b.state.counts.rejected == 1
