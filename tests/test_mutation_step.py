"""Rules of the control step (hgs_runtime/step.py) that mutation testing found untested
(tools/mutation step): the step's own tables, counts, status frame and outputs, and the
lifecycle phase of a unit that has one, driven in lock-step with the emulated unit. Each test
names the rule it holds, from the README's tables where one applies."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hgs_runtime.config import config_dir, load_config
from hgs_runtime.protocol import RejectReason
from hgs_runtime.runtime import build_params
from hgs_runtime.sim.node import build_node
from hgs_runtime.step import CycleInputs, CycleOutputs, initial_state, step
from hgs_runtime.supervisor import Fault

from stepkit import ControlValues, Rig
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


def _lockstep(cycles: int, shutdown_at: int | None = None, tx_failed_at: int | None = None):
    """The step and the emulated SensoDrive unit over the bus in lock-step (as
    hgs_runtime.sim.lockstep runs them): (outputs, records, states, mode requests sent)."""
    cfg = load_config(overrides=["unit=sensodrive", "sim.start_offset_m=0.4"])
    params = build_params(cfg)
    node = build_node(cfg, params)
    cmd, mode_msg = params.protocol.command, params.protocol.command_extra[0]
    state = initial_state(params)
    outs, recs, states, modes = [], [], [], []
    for k in range(cycles):
        t = k * params.period
        inputs = CycleInputs(k, node.frames(t), shutdown=shutdown_at is not None and k >= shutdown_at,
                             tx_failed=1 if k == tx_failed_at else 0)
        state, out, rec = step(params, state, inputs, t)
        node.receive(cmd.frame_id, out.command, cmd.length, t)
        for j, x in enumerate(out.extra):
            node.receive(mode_msg.frame_id, x, mode_msg.length, t, mode_msg.is_extended)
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
