"""The step's phases, each on its own: the drain, the host request, the watchdog, the command.

The whole-step tests (test_step.py) drive these through ``step()``; here each phase is called
with a state made for the case, so a rule is seen where it lives.
"""

from __future__ import annotations

import math

import pytest

from hgs_runtime.core.command import CommandState, command, encode_command, read_back
from hgs_runtime.core.feeds import (ControlSample, CounterTrack, Drained, Feed, SteeringSample, VehicleSample, drain,
                               initial_feeds, track_counter)
from hgs_runtime.core.frames import EXTENDED_KEY_BIT, Frame, frame_key, make_frame
from hgs_runtime.core.host import read_host
from hgs_runtime.core.lane import NO_LANE_ERRORS
from hgs_runtime.core.limits import Limited
from hgs_runtime.protocol import RejectReason
from hgs_runtime.core.supervisor import Fault, Inhibit, Mode, State, Supervision
from hgs_runtime.core.watchdog import find_fault, find_inhibit, recent_misses

from stepkit import Rig, params_for

P = params_for()
CFG, TABLES = P.config, P.tables
T = P.period


def _drain(frames, feeds=None, t=1.0):
    events: list = []
    feeds, drained = drain(CFG.feeds, TABLES.feeds, feeds or initial_feeds(TABLES.feeds), frames, t, events)
    return feeds, drained, events


# ---------------------------------------------------------------------------
# frames


def test_frame_key_tells_the_id_types_apart():
    assert frame_key(0x110, False) == 0x110
    assert frame_key(0x110, True) == 0x110 | EXTENDED_KEY_BIT != 0x110
    assert frame_key(0x1FFFFFFF, True) != frame_key(0x1FFFFFFF, False)


def test_make_frame_is_the_frame_by_name():
    f = make_frame(0x123, b"\x01\x02", 2, True, 1.5, False)
    assert f == Frame(arbitration_id=0x123, data=b"\x01\x02", dlc=2, is_extended_id=True, timestamp=1.5, is_rx=False)
    assert f.is_error_frame is False and type(f) is Frame


# ---------------------------------------------------------------------------
# drain


def test_drain_routes_unknown_error_foreign_and_status_frames():
    rig = Rig()
    sc = rig.protocol.steering
    st = rig.protocol.status
    frames = [
        Frame(0x7F0, bytes(8)),  # an unmapped id
        Frame(sc.frame_id, rig.steering_frame().data, 8, True),  # the steering id as a 29-bit id: not ours
        rig.error_frame(),
        rig.command_frame(),  # our own command id, received: a foreign controller
        Frame(st.frame_id, bytes(st.length), st.length, st.is_extended),  # another runtime's status
    ]
    feeds, drained, events = _drain(frames)
    assert drained.unknown == 2 and drained.bus_error and drained.foreign
    assert drained.rejected == 0 and feeds.steering.sample is None and not events


def test_drain_takes_the_newest_valid_steering_sample():
    rig = Rig()
    a = rig.steering_frame(driver_torque=1.0, wheel_angle=0.1)
    b = rig.steering_frame(driver_torque=-2.0, wheel_angle=-0.2)
    feeds, drained, _ = _drain([a, b], t=2.0)
    s = feeds.steering.sample
    assert isinstance(s, SteeringSample) and s.driver_torque == pytest.approx(-2.0) \
        and s.wheel_angle == pytest.approx(-0.2, abs=0.002) and s.unit_state == 1
    assert feeds.steering.t == 2.0 and feeds.steering.history == 0 and drained.rejected == 0


def test_drain_rejects_a_bad_frame_counts_it_and_reports_it_once_after_a_clean_history():
    rig = Rig()
    good = rig.steering_frame()
    bad1 = rig.steering_frame(corrupt="crc", advance=False)
    bad2 = rig.steering_frame(corrupt="crc", advance=False)
    feeds, drained, events = _drain([good, bad1, bad2])
    assert drained.rejected == 2
    assert feeds.steering.history == 0b11  # newest in bit 0
    assert events == [("frame_rejected", {"message": rig.protocol.steering.name, "reason": "CRC"})]


def test_drain_rejects_a_repeated_counter_by_name():
    rig = Rig()
    first = rig.steering_frame(counter=4)
    again = rig.steering_frame(counter=4)
    feeds, drained, events = _drain([first, again])
    assert drained.rejected == 1 and events[0][1]["reason"] == "REPEATED"


def test_track_counter_allows_a_step_per_unreadable_frame_between():
    track = CounterTrack(last=3, lost=0, seen=0.0)
    _, track = track_counter(RejectReason.CRC, -1, track, 0.01, 0.03, 16, 1)  # unreadable
    assert track.last == 3 and track.lost == 1
    reason, track = track_counter(RejectReason.NONE, 5, track, 0.02, 0.03, 16, 1)
    assert reason is RejectReason.NONE and track.last == 5 and track.lost == 0


def test_a_vehicle_instant_needs_every_part_with_one_new_sequence_value():
    rig = Rig()
    whole = rig.vehicle_frames(seq=3)
    feeds, drained, _ = _drain(whole[:1])
    assert feeds.vehicle.sample is None and not drained.new_vehicle_sample
    feeds, drained, _ = _drain(whole[1:], feeds)
    assert drained.new_vehicle_sample and isinstance(feeds.vehicle.sample, VehicleSample)
    assert feeds.vehicle.sample.sequence == 3
    # the same instant again is not fresh
    feeds, drained, _ = _drain(rig.vehicle_frames(seq=3), feeds, t=1.0 + T)
    assert not drained.new_vehicle_sample
    # parts of two instants do not combine
    mixed = rig.vehicle_frames(seqs=[4, 5])
    feeds, drained, _ = _drain(mixed, feeds, t=1.0 + 2 * T)
    assert not drained.new_vehicle_sample and feeds.vehicle.sample.sequence == 3


def test_a_control_frame_becomes_the_hosts_sample():
    rig = Rig()
    feeds, _, _ = _drain([rig.control_frame(enable_request=1, preset=2, fault_reset=1)])
    c = feeds.control.sample
    assert isinstance(c, ControlSample) and (c.enable_request, c.preset, c.fault_reset) == (True, 2, True)


# ---------------------------------------------------------------------------
# host


def _control(t, **values):
    sample = ControlSample(**{"enable_request": True, "fault_reset": False, "preset": 1, **values})
    return Feed(sample=sample, t=t)


def test_without_a_control_frame_the_config_decides():
    req = read_host(CFG.host, Feed(), preset=-1, operator_reset=False, t=1.0, events=[])
    assert req.requested is CFG.host.enable_on_start and not req.reset
    assert req.preset == -1 and req.gains == CFG.host.gains


def test_a_silent_host_withdraws_its_request():
    timeout = CFG.host.control_timeout
    assert read_host(CFG.host, _control(0.0), 1, False, timeout, []).requested
    assert not read_host(CFG.host, _control(0.0), 1, False, timeout + T, []).requested


def test_a_preset_index_outside_the_list_keeps_the_preset_in_force():
    events: list = []
    n = len(CFG.host.preset_gains)
    for bad in (n, n + 5, -1):
        req = read_host(CFG.host, _control(1.0, preset=bad), 2, False, 1.0, events)
        assert req.preset == 2 and req.gains == CFG.host.preset_gains[2]
    assert not events
    req = read_host(CFG.host, _control(1.0, preset=0), 2, False, 1.0, events)
    assert req.preset == 0 and events == [("preset_changed", {"preset": CFG.host.preset_names[0]})]


def test_the_operators_reset_counts_like_the_hosts():
    assert read_host(CFG.host, _control(1.0), 1, True, 1.0, []).reset
    assert read_host(CFG.host, _control(1.0, fault_reset=True), 1, False, 1.0, []).reset


# ---------------------------------------------------------------------------
# watchdog


def _feeds_with(steering_t=1.0, vehicle_t=1.0, steering_history=0, unit_state=1):
    rig = Rig()
    feeds, _, _ = _drain([rig.steering_frame(unit_state=unit_state), *rig.vehicle_frames()], t=1.0)
    st = feeds.steering
    steering = Feed(sample=st.sample, t=steering_t, track=st.track, history=steering_history)
    v = feeds.vehicle
    vehicle = type(v)(parts=v.parts, tracks=v.tracks, sample=v.sample, t=vehicle_t, history=v.history)
    return type(feeds)(steering=steering, vehicle=vehicle, control=feeds.control)


def test_faults_by_priority():
    wd = CFG.watchdog
    stale = 1.0 + wd.stale_after + 1e-6
    feeds = _feeds_with(steering_t=1.0, vehicle_t=1.0, steering_history=0b111)
    drained = Drained()
    assert find_fault(wd, feeds, drained, False, 0, (), 1.0) is Fault.STEERING_INVALID
    assert find_fault(wd, feeds, drained, False, 0, (), stale) is Fault.STEERING_STALE
    drained.foreign = True
    assert find_fault(wd, feeds, drained, False, 0, (), stale) is Fault.FOREIGN_COMMAND
    assert find_fault(wd, feeds, drained, False, 1, (), stale) is Fault.SEND_FAILED
    assert find_fault(wd, feeds, drained, True, 1, (), stale) is Fault.BUS_ERROR


def test_deadline_misses_within_the_window_fault():
    wd = CFG.watchdog
    feeds = _feeds_with()
    misses = recent_misses((), 500, wd.misses_to_fault, wd.miss_window)
    assert len(misses) == wd.misses_to_fault
    assert find_fault(wd, feeds, Drained(), False, 0, misses, 1.0) is Fault.DEADLINE_MISSED
    later = recent_misses(misses, 500 + wd.miss_window, 0, wd.miss_window)
    assert later == () and find_fault(wd, feeds, Drained(), False, 0, later, 1.0) is Fault.NONE


def test_inhibits_and_the_lane_change():
    wd = CFG.watchdog
    feeds = _feeds_with()
    steering, vehicle = feeds.steering.sample, feeds.vehicle.sample
    half = TABLES.lane_half_width
    assert find_inhibit(wd, None, vehicle, NO_LANE_ERRORS, half) == (Inhibit.WAITING_FOR_INPUTS, False)
    assert find_inhibit(wd, steering, vehicle, NO_LANE_ERRORS, half) == (Inhibit.NONE, False)
    errors = type(NO_LANE_ERRORS)(e_y=0.0, e_theta=0.0, station=10.0, lateral_offset=half + wd.lane_change_margin + 0.01,
                                  path_heading=0.0, curvature=0.0, status=NO_LANE_ERRORS.status,
                                  hints=NO_LANE_ERRORS.hints)
    assert find_inhibit(wd, steering, vehicle, errors, half) == (Inhibit.NONE, True)
    not_ready = _feeds_with(unit_state=0).steering.sample
    assert find_inhibit(wd, not_ready, vehicle, NO_LANE_ERRORS, half)[0] is Inhibit.UNIT_NOT_READY


# ---------------------------------------------------------------------------
# command


def _active():
    return Supervision(mode=Mode.NORMAL, gain=1.0, requested_prev=True, state=State.ACTIVE)


def test_in_a_fault_the_command_is_zero_and_disabled_at_once():
    sv = Supervision(mode=Mode.FAULT, fault=Fault.BUS_ERROR, state=State.FAULT)
    state = CommandState(sent=2.0, exact=2.0, sent_t=0.0, counter=3)
    new, cmd = command(CFG.command, TABLES.command, state, 4.0, sv, _active(), 0, T, T, [])
    assert cmd.torque == 0.0 and not cmd.enable and read_back(TABLES.command, cmd.payload) == (0.0, False)
    assert new.counter == 4 and new.sent == 0.0


def test_a_command_the_checker_refuses_goes_out_as_zero_and_latches_the_fault(monkeypatch):
    import hgs_runtime.core.command as command_mod

    if not command_mod.__file__.endswith(".py"):
        pytest.skip("patches the limiter: pure Python only")
    monkeypatch.setattr(command_mod, "limit", lambda *a, **k: Limited(target=9.0, exact=9.0, command=9.0))
    events: list = []
    new, cmd = command(CFG.command, TABLES.command, CommandState(), 1.0, _active(), _active(), 0, T, T, events)
    assert cmd.torque == 0.0 and not cmd.enable and cmd.violation.name == "OVER_BOUND"
    assert cmd.supervision.fault is Fault.OUTPUT_CHECK and cmd.supervision.state is State.FAULT
    assert new.violations == 1 and events[0][0] == "output_check_failed"


def test_a_command_that_never_went_out_gives_its_counter_to_the_next():
    state = CommandState(sent=0.0, exact=0.0, sent_t=0.0, counter=5)
    _, cmd = command(CFG.command, TABLES.command, state, 0.0, _active(), _active(), 1, T, T, [])
    judged = TABLES.command.check(cmd.payload, len(cmd.payload))
    assert judged[2] == 4  # the lost frame's counter


def test_encode_and_read_back_agree():
    layout = TABLES.command
    for torque, enable in ((0.0, False), (1.234, True), (-4.999, True)):
        got = read_back(layout, encode_command(layout, torque, enable, 7))
        assert got[1] == enable and math.isclose(got[0], torque, abs_tol=CFG.command.limits.resolution)
