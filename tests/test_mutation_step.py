"""Rules of the control step (hgs_runtime/core/step.py) that mutation testing found untested
(tools/mutation step): the step's own tables, counts, status frame and outputs, and the
lifecycle phase of a unit that has one, driven in lock-step with the emulated unit. Each test
names the rule it holds, from the tables of docs/safety.md where one applies."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

import hgs_runtime.core.command as command_mod
from hgs_runtime.core.command import encode_extras
from hgs_runtime._accel import pure_python_only
from hgs_runtime.core.checker import Violation
from hgs_runtime.configuration.settings import config_dir, load_config
from hgs_runtime.core.guidance import guidance_terms
from hgs_runtime.core.host import gains_in_force
from hgs_runtime.core.lifecycle import LifecycleFault, LifecycleMode
from hgs_runtime.protocol import RejectReason
from hgs_runtime.configuration.params import build_params
from hgs_runtime.sim.node import build_node
from hgs_runtime.core.step import Counts, CycleInputs, CycleOutputs, StepState, initial_state, step
from hgs_runtime.core.supervisor import Fault, Inhibit, State

from stepkit import ControlValues, Rig, SteeringValues
from udpkit import UdpRig

SENSO_OFF, SENSO_SWITCHING, SENSO_ON = 0x10, 0x12, 0x14  # the SensoDrive profile's mode requests


# -- counts ------------------------------------------------------------------------------------

def test_a_trials_counts_start_at_zero():
    """A new trial counts nothing it has not seen: no late, missed, rejected or unknown frame, no
    sequence jump, and its first status frame carries counter 0."""
    rig = Rig()
    c = rig.run()
    counts = c.state.counts
    assert (counts.late, counts.missed, counts.rejected, counts.unknown, counts.jumps) == (0, 0, 0, 0, 0)
    assert counts.by_reason == ()
    assert rig.decode_status(c.outputs.status)["counter"] == 0 and counts.status_counter == 1


def test_rejected_frames_are_counted_by_reason():
    """Rule "malformed frames are counted and ignored": each rejected frame adds one to the count
    of its reason, and only to that one."""
    rig = Rig()
    rig.run()
    rig.run(extra=[rig.steering_frame(corrupt="crc", advance=False)])
    rig.run(extra=[rig.steering_frame(corrupt="crc", advance=False)])
    rig.run(extra=[rig.steering_frame(corrupt="dlc", advance=False)])
    by_reason = rig.state.counts.by_reason
    expected = {RejectReason.CRC: 2, RejectReason.DLC: 1}
    assert {RejectReason(i): n for i, n in enumerate(by_reason) if n} == expected
    assert all(n == 0 for i, n in enumerate(by_reason) if RejectReason(i) not in expected)
    assert rig.state.counts.rejected == 3


def test_the_cycle_inputs_default_to_an_ordinary_cycle():
    """A cycle given only its index and frames (as the lock-step simulator gives them) is on time:
    no cycle missed before it, so no miss is counted and DEADLINE_MISSED never comes."""
    rig = Rig()
    for k in range(6):
        inputs = CycleInputs(k, tuple(rig.regular_frames()))
        rig.state, out, rec = step(rig.params, rig.state, inputs, k * rig.period)
        assert rec.missed == 0 and not rec.late and not rec.bus_error and not rec.shutdown
    assert rig.state.counts.missed == 0 and rig.state.counts.late == 0
    assert Fault(rec.fault) == Fault.NONE


# -- the status frame ----------------------------------------------------------------------------

def test_the_status_counter_counts_every_status_frame_modulo_its_range():
    """The status frame's rolling counter (HGS_Status.Counter, 4 bits) steps by one each frame
    and wraps at 16."""
    rig = Rig()
    counters = [rig.decode_status(c.outputs.status)["counter"] for c in rig.run_n(20)]
    assert counters == [k % 16 for k in range(20)]


def _status_params(tmp_path: Path, status: dict, messages: dict):
    """The default config with the status message mapped as given."""
    raw = yaml.safe_load((config_dir() / "default.yaml").read_text())
    raw["protocol"]["dbc"] = str(config_dir().parent / "dbc" / "hgs_eps.dbc")
    raw["unit"] = str(config_dir() / "units" / "reference.yaml")
    raw["protocol"]["signals"]["status"] = status
    raw["protocol"]["messages"].update(messages)
    path = tmp_path / "status.yaml"
    path.write_text(yaml.safe_dump(raw))
    return build_params(load_config(path))


def test_a_status_of_one_signal_without_a_counter(tmp_path):
    """A status message mapped with the state alone and no counter: the frame carries the
    supervisor state, and with no counter to step none is kept."""
    params = _status_params(tmp_path, {"state": "HGS_Status.State"}, {"HGS_Status": {}})
    codec = params.protocol.status
    assert codec.logical == ("state",) and codec.counter is None
    rig = Rig(params=params)
    rig.control = ControlValues(enable_request=1)
    rig.vehicle.offset = 0.5
    cycles = rig.run_for(1.5)
    for c in cycles:
        reason, values, _, _ = codec.check(c.outputs.status, codec.length)
        assert reason == RejectReason.NONE and values == (float(c.record.state),)
        assert c.state.counts.status_counter == 0
    assert len({c.record.state for c in cycles}) > 1  # the state changed meanwhile


def test_a_status_of_two_signals_in_the_codecs_order(tmp_path):
    """The status frame writes each mapped signal from its own value (here the fault code and
    the lateral error, in the message's order, not the status list's)."""
    params = _status_params(tmp_path, {"e_y": "HGS_Status.LaneErrorY", "fault_code": "HGS_Status.FaultCode"},
                            {"HGS_Status": {"counter": "Counter"}})
    codec = params.protocol.status
    rig = Rig(params=params)
    rig.vehicle.offset = 0.3
    c = rig.run_n(3)[-1]
    values = dict(zip(codec.logical, codec.check(c.outputs.status, codec.length)[1]))
    assert values["e_y"] == pytest.approx(c.record.e_y_m, abs=0.001) and abs(values["e_y"]) > 0.2
    assert values["fault_code"] == c.record.fault


# -- outputs ------------------------------------------------------------------------------------

def test_the_outputs_name_the_rejected_frames_and_the_enable():
    """The outputs carry the drain's rejections as (message, reason) and the command's enable as
    a bool (True while guidance is given, False otherwise)."""
    rig = Rig()
    rig.vehicle.offset = 0.5
    rig.control = ControlValues(enable_request=0)
    assert rig.run().outputs.enable is False
    c = rig.run(extra=[rig.steering_frame(corrupt="crc", advance=False)])
    assert c.outputs.rejections == ((rig.protocol.steering.name, "CRC"),)
    assert rig.run().outputs.rejections == ()
    rig.control = ControlValues(enable_request=1)
    c = rig.settle(0.3)
    assert c.outputs.enable is True and c.torque != 0.0


def test_outputs_of_a_unit_without_a_lifecycle_say_it_is_off():
    """A unit without a lifecycle is always switched off after a shutdown (CycleOutputs.unit_off,
    True unless the lifecycle phase says otherwise)."""
    out = CycleOutputs(command=bytes(8), status=None, torque=0.0, enable=False, events=())
    assert out.unit_off is True and out.extra == () and out.rejections == ()
    rig = Rig()
    assert rig.run().outputs.unit_off is True


def test_the_udp_vehicle_feed_is_routed_by_the_steps_tables():
    """vehicle_feed: udp: the vehicle records (on their reserved identifier) are the vehicle
    feed, so the first cycle already has a vehicle sample."""
    rig = UdpRig()
    c = rig.run()
    assert c.record.new_vehicle_sample and c.state.counts.unknown == 0


# -- the lifecycle phase (a unit with a lifecycle: sensodrive) ------------------------------------

SHUTDOWN_AT = 250
FAULT_AT = 150


def _lockstep(cycles: int, shutdown_at: int | None = None, tx_failed_at: int | None = None,
              release_at: int | None = None, deaf_until: int = 0, reset_at: int | None = None):
    """The step and the emulated SensoDrive unit over the bus in lock-step (as
    hgs_runtime.sim.lockstep runs them): (outputs, records, states, mode requests sent). With
    ``release_at`` the host sends control frames, the enable request withdrawn from that cycle;
    with ``reset_at``, a fault reset from that cycle on. Before ``deaf_until`` the unit gets no
    mode request."""
    cfg = load_config(overrides=["unit=sensodrive", "sim.start_offset_m=0.4"])
    params = build_params(cfg)
    node = build_node(cfg, params)
    host = Rig(params=params)
    cmd, mode_msg = params.protocol.command, params.protocol.command_extra[0]
    state = initial_state(params)
    outs, recs, states, modes = [], [], [], []
    for k in range(cycles):
        t = k * params.period
        frames = node.frames(t)
        if release_at is not None or reset_at is not None:
            released = release_at is not None and k >= release_at
            frames.append(host.control_frame(enable_request=0 if released else 1,
                                             fault_reset=1 if reset_at is not None and k >= reset_at else 0))
        inputs = CycleInputs(k, frames, shutdown=shutdown_at is not None and k >= shutdown_at,
                             tx_failed=1 if k == tx_failed_at else 0)
        state, out, rec = step(params, state, inputs, t)
        node.receive(cmd.frame_id, out.command, cmd.length, t)
        if k >= deaf_until:
            node.receive(mode_msg.frame_id, out.extra[0], mode_msg.length, t, mode_msg.is_extended)
        node.advance(params.period)
        reason, values, _, _ = mode_msg.check(out.extra[0], mode_msg.length)
        assert reason == RejectReason.NONE
        outs.append(out)
        recs.append(rec)
        states.append(state)
        modes.append(int(values[mode_msg.logical.index("mode_request")]))
    return outs, recs, states, modes


@pytest.fixture(scope="module")
def senso_run():
    return _lockstep(420, shutdown_at=SHUTDOWN_AT)


def _runs(values):
    out: list = []
    for v in values:
        if out and out[-1][0] == v:
            out[-1][1] += 1
        else:
            out.append([v, 1])
    return [v for v, _ in out]


def test_a_lifecycle_unit_is_switched_on_and_off_through_its_mode_requests(senso_run):
    """Lifecycle: the unit is switched on by its switch-on sequence (0x10, 0x12, 0x14, in the
    mode-request message sent after the torque's every cycle), and after a shutdown has ramped
    the torque out, by its switch-off sequence (0x12, then the idle 0x10, kept)."""
    outs, _, states, modes = senso_run
    assert all(len(o.extra) == 1 for o in outs)
    assert _runs(modes) == [SENSO_OFF, SENSO_SWITCHING, SENSO_ON, SENSO_SWITCHING, SENSO_OFF]
    assert modes[-30:] == [SENSO_OFF] * 30
    assert all(s.unit is not None for s in states)


def test_a_lifecycle_units_frame_is_enabled_exactly_while_its_on_request_is_sent(senso_run):
    """Rule "Enable" of a lifecycle unit: the command reads back enabled exactly in the cycles
    whose mode request is the last switch-on request (0x14); a torque is given only then."""
    outs, _, _, modes = senso_run
    assert [o.enable for o in outs] == [m == SENSO_ON for m in modes]
    assert any(o.torque != 0.0 for o in outs)
    assert all(o.torque == 0.0 for o, m in zip(outs, modes) if m != SENSO_ON)


def test_a_lifecycle_unit_is_switched_off_only_after_the_shutdown_ramped_out(senso_run):
    """Shutdown with a lifecycle: the unit stays on while the ramp-out still sends a torque, is
    switched off once the torque is 0 and the ramp gain 0, and only then reports unit_off."""
    outs, recs, _, modes = senso_run
    first_off = next(k for k in range(SHUTDOWN_AT, len(modes)) if modes[k] != SENSO_ON)
    assert any(outs[k].torque != 0.0 for k in range(SHUTDOWN_AT, first_off))
    assert outs[first_off - 1].torque == 0.0 and recs[first_off - 1].ramp_gain == 0.0
    done = next(k for k, o in enumerate(outs) if o.unit_off is True)
    assert done > first_off and all(o.unit_off is False for o in outs[:done])
    assert all(o.unit_off is True for o in outs[done:])
    assert sum(1 for o in outs for e in o.events if e[0] == "unit_off") == 1


def test_a_lifecycle_unit_reports_its_state_while_the_steering_feed_is_fresh(senso_run):
    """Lifecycle: the unit's state feedback (SENSO_State) is taken from a fresh steering feed; the
    state the record shows is the one the unit reports (0x14 while on)."""
    _, recs, _, modes = senso_run
    on = [k for k, m in enumerate(modes) if m == SENSO_ON]
    assert recs[on[-1]].unit_state == SENSO_ON
    assert recs[0].unit_state == SENSO_OFF


def test_a_fault_cycle_of_a_lifecycle_unit_is_disabled_and_switches_the_unit_off():
    """Rule ENABLED_WHEN_OFF with a lifecycle: the unit is never wanted on in a fault cycle, so
    its frame leaves disabled (no on request) and the unit is switched off."""
    outs, recs, _, modes = _lockstep(FAULT_AT + 20, tx_failed_at=FAULT_AT)
    assert modes[FAULT_AT - 1] == SENSO_ON and outs[FAULT_AT - 1].enable
    assert Fault(recs[FAULT_AT].fault) != Fault.NONE
    assert all(m != SENSO_ON and not o.enable for m, o in zip(modes[FAULT_AT:], outs[FAULT_AT:]))


# -- the report phase: counts, status, events, the cycle record ------------------------------------

def _with_counts(rig: Rig, **counts) -> None:
    """The rig's state with its running counts replaced (a long trial's, say)."""
    s = rig.state
    rig.state = StepState(feeds=s.feeds, preset=s.preset, lane=s.lane, sup=s.sup, command=s.command,
                          misses=s.misses, counts=Counts(status_counter=s.counts.status_counter, **counts), unit=s.unit)


def test_late_and_missed_cycles_are_counted_and_reported_modulo_256():
    """The status frame reports the late and missed cycles of the trial (HGS_Status.LateCycles,
    MissedCycles: 8 bits, so modulo 256); the counts themselves keep counting."""
    rig = Rig()
    rig.run_n(3)
    rig.run(late=True)
    c = rig.run(missed=2)
    assert (c.state.counts.late, c.state.counts.missed) == (1, 2)
    _with_counts(rig, late=299, missed=509)
    c = rig.run(late=True, missed=1)
    assert (c.state.counts.late, c.state.counts.missed) == (300, 510)
    status = rig.decode_status(c.outputs.status)
    assert (status["late_cycles"], status["missed_cycles"]) == (300 % 256, 510 % 256)
    c = rig.run()
    assert (c.state.counts.late, c.state.counts.missed) == (300, 510)


def test_the_status_frame_is_sent_every_status_every_cycles():
    """live.status_every = 3: the status frame goes out in the cycles whose index is a multiple of
    3 and in no other; its counter steps once per frame sent."""
    rig = Rig(overrides=["live.status_every=3"])
    cycles = rig.run_n(10)
    assert [c.outputs.status is not None for c in cycles] == [k % 3 == 0 for k in range(10)]
    assert [rig.decode_status(c.outputs.status)["counter"] for c in cycles if c.outputs.status] == [0, 1, 2, 3]


def test_a_state_change_is_logged_once_with_its_names():
    """The report phase logs a state_changed event in the cycle the supervisor state (or its
    fault) changes, naming the state before and after, the fault and the inhibit, and in no
    other cycle."""
    rig = Rig()
    rig.vehicle.offset = 0.3
    cycles = rig.run_for(0.3)
    changes = [(k, e) for k, c in enumerate(cycles) for e in c.events_named("state_changed")]
    assert changes == [(0, {"from": "STANDBY", "to": "RAMP_IN", "fault": "NONE", "inhibit": "NONE"})]
    rig.activate()
    c = rig.run(tx_failed=1)
    assert c.events_named("state_changed") == [{"from": "ACTIVE", "to": "FAULT", "fault": "SEND_FAILED",
                                                "inhibit": c.inhibit.name}]
    assert rig.run().events_named("state_changed") == []


def test_the_cycle_record_holds_each_input_and_decision_by_name():
    """The cycle record (cycles.csv) holds each input of the cycle as the frames gave it, the lane
    errors and guidance terms, and the decisions, each under its own name."""
    rig = Rig()
    rig.steer = SteeringValues(driver_torque=1.25, wheel_angle=0.1, wheel_rate=-0.2, motor_torque=0.5, unit_state=1)
    rig.vehicle.offset, rig.vehicle.yaw_rel, rig.vehicle.yaw_rate = 0.4, 0.02, 0.05
    rig.control = ControlValues(enable_request=1, preset=2)
    rig.settle(0.2)
    x, y, yaw = rig.vehicle_xy()
    k, t = rig.cycle, rig.t
    c = rig.run(extra=[rig.steering_frame(corrupt="crc", advance=False)])
    r = c.record
    assert (r.cycle, r.t_s, r.frames, r.rejected) == (k, t, len(c.inputs.frames), 1)
    assert r.driver_torque_nm == pytest.approx(1.25, abs=0.01) and r.wheel_angle_rad == pytest.approx(0.1, abs=1e-3)
    assert r.wheel_rate_radps == pytest.approx(-0.2, abs=1e-2) and r.motor_torque_nm == pytest.approx(0.5, abs=0.01)
    assert r.unit_state == 1 and r.steering_age_s == 0.0 and r.vehicle_age_s == 0.0
    assert (r.x_m, r.y_m, r.yaw_rad) == (pytest.approx(x, abs=0.01), pytest.approx(y, abs=0.01),
                                         pytest.approx(yaw, abs=1e-3))
    assert r.speed_mps == pytest.approx(rig.vehicle.speed, abs=0.01) and r.yaw_rate_radps == pytest.approx(0.05, abs=1e-3)
    assert r.turn_signal == 0 and r.new_vehicle_sample is True
    assert r.station_m == pytest.approx(rig.vehicle.station - rig.vehicle.speed * rig.period, abs=0.05)
    assert r.lateral_offset_m == pytest.approx(0.4, abs=0.01) and r.course_status == 0
    lane = c.state.lane
    assert (r.e_y_m, r.e_theta_rad) == (lane.errors.e_y, lane.errors.e_theta)
    assert (r.de_y_mps, r.de_theta_radps) == (lane.d_y.derivative, lane.d_theta.derivative)
    gains = gains_in_force(rig.params.config.host, 2)
    terms = guidance_terms(gains, r.e_y_m, r.de_y_mps, r.e_theta_rad, r.de_theta_radps)
    assert (r.term_lateral_nm, r.term_lateral_rate_nm, r.term_heading_nm, r.term_heading_rate_nm) == (
        terms.lateral, terms.lateral_rate, terms.heading, terms.heading_rate)
    assert r.torque_raw_nm == terms.total != 0.0
    assert r.ramp_gain == 1.0 and r.guidance_torque_nm == c.torque and r.enable is True
    assert r.torque_target_nm == pytest.approx(c.torque, abs=0.01) and r.violation == 0
    assert (r.state, r.fault, r.inhibit) == (State.ACTIVE, Fault.NONE, Inhibit.NONE)
    assert r.lane_change is False and r.requested is True and r.preset == 2
    assert (r.missed, r.late, r.shutdown, r.bus_error) == (0, False, False, False)
    assert rig.run(extra=[Rig.error_frame()]).record.bus_error is True  # from the drain, the shell reported none


def test_a_cycle_without_samples_records_nan_inputs():
    """Before a feed has spoken, its inputs are recorded as NaN (the unit state as -1, the turn
    signal as 0), not as zeros that look measured."""
    rig = Rig()
    r = rig.run(frames=[]).record
    assert all(math.isnan(v) for v in (r.driver_torque_nm, r.wheel_angle_rad, r.wheel_rate_radps, r.motor_torque_nm,
                                       r.x_m, r.y_m, r.yaw_rad, r.speed_mps, r.yaw_rate_radps))
    assert r.unit_state == -1 and r.turn_signal == 0 and r.frames == 0


def test_the_rate_limit_spans_the_time_since_the_last_command_sent():
    """Rule "rate limit": the torque may change by the rate times the time since the command
    before; after missed cycles that is (missed + 1) periods, not one."""
    rig = Rig()
    rig.settle(0.3)
    rig.vehicle.offset = 1.5  # a raw torque far past the bound: the torque climbs at 5 N·m/s
    cycles = rig.run_n(4)
    step_1 = cycles[-1].torque - cycles[-2].torque
    assert abs(step_1) == pytest.approx(5.0 * rig.period, abs=0.002)
    before = cycles[-1].torque
    c = rig.run(missed=2)
    assert abs(c.torque - before) == pytest.approx(3 * 5.0 * rig.period, abs=0.003)


@pure_python_only
def test_a_unit_without_a_lifecycle_is_never_engaged_in_standby(monkeypatch):
    """Rule ENABLED_WHEN_OFF, a unit without a lifecycle: no mode request keeps it engaged, so in
    standby (guidance not requested) a frame that reads back enabled, even with 0 N·m, is refused
    and faults the step."""
    rig = Rig()
    rig.control = ControlValues(enable_request=0)
    assert rig.run().sup_state == State.STANDBY
    monkeypatch.setattr(command_mod, "read_back", lambda layout, payload, extras=(): (0.0, True))
    c = rig.run()
    assert c.record.violation == Violation.ENABLED_WHEN_OFF and c.fault == Fault.OUTPUT_CHECK


def test_a_lifecycle_unit_withdrawn_stays_on_until_the_torque_has_ramped_out():
    """Lifecycle: the unit is wanted on while guidance is requested or a torque is still being
    sent; the enable request withdrawn, it stays on through the ramp-out and is switched off
    once the torque is 0."""
    release = 200
    outs, recs, _, modes = _lockstep(release + 160, release_at=release)
    assert modes[release - 1] == SENSO_ON and outs[release - 1].torque != 0.0 and not recs[release].requested
    first_off = next(k for k in range(release, len(modes)) if modes[k] != SENSO_ON)
    assert first_off > release + 1 and any(outs[k].torque != 0.0 for k in range(release, first_off))
    assert outs[first_off - 1].torque == 0.0
    assert modes[-1] == SENSO_OFF


def test_a_mode_request_without_a_lifecycle_is_0(tmp_path):
    """A command layout with a mode request but a unit without a lifecycle: no request is ever
    made, so the frame carries mode request 0 (and never reads back enabled)."""
    from test_phase_paths import MODE_SIG, TORQUE_CMD_ENABLE, _params

    params = _params(tmp_path, lambda dbc: dbc.replace(TORQUE_CMD_ENABLE, TORQUE_CMD_ENABLE + MODE_SIG, 1),
                     {"torque_request": "HGS_TorqueCommand.TorqueRequest",
                      "mode_request": "HGS_TorqueCommand.ModeRequest"},
                     {"HGS_TorqueCommand": {"counter": "Counter", "crc": "CRC"}})
    assert params.config.lifecycle is None
    cmd = params.protocol.command
    step_rig = Rig(params=params)
    step_rig.vehicle.offset = 0.5
    for c in step_rig.run_n(5):
        reason, values, _, _ = cmd.check(c.command, cmd.length)
        assert reason == RejectReason.NONE and values[cmd.logical.index("mode_request")] == 0.0
        assert c.outputs.enable is False


SLIP_MSG = ('\nBO_ 514 SIM_VehicleSlip: 8 SIM\n SG_ Sideslip : 0|16@1- (0.0001,0) [-3.2768|3.2767] "rad" HGS\n'
            ' SG_ Seq : 52|4@1+ (1,0) [0|15] "" HGS\n SG_ CRC : 56|8@1+ (1,0) [0|255] "" HGS\n')


def _sideslip_params(tmp_path: Path):
    """The default config with the simulator's sideslip in a vehicle message of its own, and the
    movement direction yaw + sideslip."""
    raw = yaml.safe_load((config_dir() / "default.yaml").read_text())
    dbc = (config_dir().parent / "dbc" / "hgs_eps.dbc").read_text()
    marker = "\nBO_ 784 HGS_Status"
    assert marker in dbc
    (tmp_path / "slip.dbc").write_text(dbc.replace(marker, SLIP_MSG + marker, 1))
    raw["protocol"]["dbc"] = str(tmp_path / "slip.dbc")
    raw["unit"] = str(config_dir() / "units" / "reference.yaml")
    raw["protocol"]["signals"]["vehicle"]["sideslip"] = "SIM_VehicleSlip.Sideslip"
    raw["protocol"]["messages"]["SIM_VehicleSlip"] = {"sequence": "Seq", "crc": "CRC"}
    raw["lane_errors"]["movement_direction"] = "yaw+sideslip"
    path = tmp_path / "slip.yaml"
    path.write_text(yaml.safe_dump(raw))
    return build_params(load_config(path))


def test_the_movement_direction_takes_the_sideslip_when_the_simulator_sends_it(tmp_path):
    """lane_errors.movement_direction = yaw+sideslip with the sideslip mapped: the heading error
    is judged against yaw + sideslip, so a sideslip of 0.05 rad changes e_theta by -0.05 rad."""
    params = _sideslip_params(tmp_path)
    assert params.tables.sideslip_mapped
    errors = []
    for slip in (0.0, 0.05):
        rig = Rig(params=params)
        rig.vehicle.sideslip = slip
        errors.append(rig.run_n(3)[-1].record.e_theta_rad)
    assert errors[1] - errors[0] == pytest.approx(-0.05, abs=1e-3)


def test_a_latched_lifecycle_fault_is_cleared_by_the_hosts_fault_reset():
    """Lifecycle: a unit that does not answer its switch-on requests times out into a latched
    fault; the host's fault reset (the control frame's edge) reaches the lifecycle, which then
    switches the unit on again."""
    outs, recs, states, modes = _lockstep(260, deaf_until=100, reset_at=130)
    assert states[129].unit.mode == LifecycleMode.FAULT and states[129].unit.fault == LifecycleFault.TIMEOUT
    assert modes[129] == SENSO_OFF and not outs[129].enable
    assert states[-1].unit.mode == LifecycleMode.ON and modes[-1] == SENSO_ON and outs[-1].enable


def test_the_final_frame_of_a_lifecycle_unit_carries_its_idle_request():
    """The live shell's final frame (zero, disabled, no request: hgs_runtime.live.loop) is encoded with
    the step's command table, which holds the lifecycle's idle request: SensoDrive's 0x10."""
    params = build_params(load_config(overrides=["unit=sensodrive"]))
    layout, mode_msg = params.tables.command, params.protocol.command_extra[0]
    (payload,) = encode_extras(layout, False, 0)
    reason, values, _, _ = mode_msg.check(payload, mode_msg.length)
    assert reason == RejectReason.NONE and values[mode_msg.logical.index("mode_request")] == SENSO_OFF
    assert layout.mode_on == SENSO_ON


def test_a_protocol_without_a_status_message_sends_no_status_frame(tmp_path):
    """The status message is optional: a protocol that maps none has no status frame to send."""
    raw = yaml.safe_load((config_dir() / "default.yaml").read_text())
    raw["protocol"]["dbc"] = str(config_dir().parent / "dbc" / "hgs_eps.dbc")
    raw["unit"] = str(config_dir() / "units" / "reference.yaml")
    del raw["protocol"]["signals"]["status"]
    del raw["protocol"]["messages"]["HGS_Status"]
    path = tmp_path / "no-status.yaml"
    path.write_text(yaml.safe_dump(raw))
    params = build_params(load_config(path))
    assert params.protocol.status is None and params.tables.status is None
    assert all(c.outputs.status is None for c in Rig(params=params).run_n(3))
