"""Supervisor rules (docs/safety.md, "Supervisor states and faults") that mutation testing of
supervisor.py found untested (tools/mutation). Each test names the rule it holds."""

from __future__ import annotations

from hgs_runtime.core.supervisor import (Fault, Inhibit, Mode, Ramps, State, Supervision, SupervisorInputs, faulted,
                                    supervise)

DT = 1.0 / 120.0
RAMPS = Ramps(ramp_in_s=1.0, ramp_out_s=0.5, rearm_s=None)


def inputs(*, fault=Fault.NONE, requested=True, reset=False, lane_change=False):
    return SupervisorInputs(fault=fault, requested=requested, reset=reset, lane_change=lane_change,
                            inhibit=Inhibit.NONE, shutdown=False)


def test_a_fault_reset_held_from_the_first_cycle_is_an_edge():
    """Faults latch until a fault-reset edge: before any cycle the reset counts as released, so a
    reset already pressed in the first cycle is an edge (the initial supervision's memory)."""
    sv = Supervision(mode=Mode.FAULT, fault=Fault.STEERING_STALE, state=State.FAULT)
    after = supervise(sv, inputs(reset=True), 0.0, DT, RAMPS)
    assert after.mode is Mode.NORMAL and after.fault is Fault.NONE


def test_an_enable_request_in_the_first_cycle_is_a_new_request():
    """A lane change stays latched until a fault reset or a *new* enable request: before any
    cycle guidance counts as not requested, so a request in the first cycle is new."""
    sv = Supervision(mode=Mode.LANE_CHANGE, state=State.LANE_CHANGE)
    after = supervise(sv, inputs(requested=True), 0.0, DT, RAMPS)
    assert after.mode is Mode.NORMAL


def test_the_output_check_fault_keeps_the_reset_held_through_it():
    """Faults latch until a fault-reset *edge*: a reset button already held when the output check
    faulted is no edge in the next cycle (faulted() keeps the edge memory)."""
    sv = Supervision(mode=Mode.NORMAL, gain=1.0, requested_prev=True, reset_prev=True, state=State.ACTIVE)
    f = faulted(sv, Fault.OUTPUT_CHECK)
    assert f.mode is Mode.FAULT and f.state is State.FAULT and f.fault is Fault.OUTPUT_CHECK
    held = supervise(f, inputs(reset=True), 0.0, DT, RAMPS)
    assert held.mode is Mode.FAULT and held.fault is Fault.OUTPUT_CHECK
    released = supervise(held, inputs(reset=False), DT, DT, RAMPS)
    pressed = supervise(released, inputs(reset=True), 2 * DT, DT, RAMPS)
    assert pressed.mode is Mode.NORMAL  # a real edge clears it


def test_after_an_output_check_fault_and_a_reset_guidance_ramps_in_from_zero():
    """Faults cut the torque to 0 at once: the output check's fault sets the ramp gain to 0, so a
    reset edge in the very next cycle ramps in again from 0 (one step of dt / ramp_in_s), never
    back to the gain held before the fault."""
    sv = Supervision(mode=Mode.NORMAL, gain=1.0, requested_prev=True, state=State.ACTIVE)
    f = faulted(sv, Fault.OUTPUT_CHECK)
    assert f.gain == 0.0
    after = supervise(f, inputs(reset=True), 0.0, DT, RAMPS)
    assert after.mode is Mode.NORMAL and after.state is State.RAMP_IN
    assert 0.0 < after.gain <= DT / RAMPS.ramp_in_s + 1e-9


def test_the_lane_change_re_arms_exactly_at_rearm_s_back_in_the_lane():
    """LANE_CHANGE is latched until ... that long back in the lane (watchdog.lane_change_rearm_s):
    the re-arm time is inclusive — at exactly rearm_s (in float time) the latch is released."""
    rearm = 1.0
    ramps = Ramps(ramp_in_s=1.0, ramp_out_s=0.5, rearm_s=rearm)
    sv = Supervision(mode=Mode.LANE_CHANGE, requested_prev=True, in_lane_since=0.0, state=State.LANE_CHANGE)
    t = rearm - 1e-9  # the same float as the rule's rearm_s - 1e-9 tolerance
    assert supervise(sv, inputs(), t, DT, ramps).mode is Mode.NORMAL
    before = supervise(sv, inputs(), t - 1e-6, DT, ramps)
    assert before.mode is Mode.LANE_CHANGE and before.in_lane_since == 0.0
