"""Supervisor state machine (hgs_runtime.core.supervisor)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgs_runtime.core.supervisor import Fault, Inhibit, Mode, Ramps, State, Supervision, SupervisorInputs, supervise

DT = 1.0 / 120.0
RAMP_IN = 1.0
RAMP_OUT = 0.5


def inputs(fault=Fault.NONE, requested=True, reset=False, lane_change=False, inhibit=Inhibit.NONE, shutdown=False):
    return SupervisorInputs(fault=fault, requested=requested, reset=reset, lane_change=lane_change, inhibit=inhibit,
                            shutdown=shutdown)


class Run:
    """Drives the pure supervisor cycle by cycle, keeping time."""

    def __init__(self, dt=DT, ramp_in=RAMP_IN, ramp_out=RAMP_OUT, rearm=None):
        self.sv = Supervision()
        self.k = 0
        self.dt, self.ramp_in, self.ramp_out, self.rearm = dt, ramp_in, ramp_out, rearm
        self.history: list[Supervision] = []

    @property
    def t(self):
        return self.k * self.dt

    def step(self, n=1, **kw):
        for _ in range(n):
            self.k += 1
            self.sv = supervise(self.sv, inputs(**kw), self.t, self.dt,
                                Ramps(ramp_in_s=self.ramp_in, ramp_out_s=self.ramp_out, rearm_s=self.rearm))
            self.history.append(self.sv)
        return self.sv

    def until(self, pred, limit=10_000, **kw):
        """Step until pred(sv); return the number of cycles it took."""
        for i in range(1, limit + 1):
            if pred(self.step(**kw)):
                return i
        raise AssertionError("condition never reached")

    def active(self):
        self.until(lambda s: s.state == State.ACTIVE)
        return self


# ---------------------------------------------------------------------------
# normal ramps


def test_initial_state():
    sv = Supervision()
    assert sv.state == State.STANDBY and sv.gain == 0.0 and sv.mode == Mode.NORMAL and sv.fault == Fault.NONE


def test_standby_without_request():
    r = Run()
    for _ in range(50):
        s = r.step(requested=False)
        assert s.state == State.STANDBY and s.gain == 0.0


def test_ramp_in_is_linear_and_monotone():
    r = Run()
    s = r.step()
    assert s.state == State.RAMP_IN
    assert s.gain == pytest.approx(DT / RAMP_IN)
    r.until(lambda s: s.state == State.ACTIVE)
    gains = [h.gain for h in r.history]
    assert all(b > a for a, b in zip(gains, gains[1:]))
    assert all(h.state == State.RAMP_IN for h in r.history[:-1])
    assert r.history[-1].gain == 1.0
    # half way after half the ramp time
    assert r.history[int(0.5 * RAMP_IN / DT) - 1].gain == pytest.approx(0.5, abs=1e-6)
    # and it stays ACTIVE
    for _ in range(100):
        assert r.step().state == State.ACTIVE and r.sv.gain == 1.0


@pytest.mark.parametrize(
    "ramp_s, dt",
    [
        (0.5, 1 / 120),
        (0.1, 1 / 120),
        (1.0, 1 / 100),
        # 120 float steps of 1/120 sum to 0.9999999999999999: must still take 120 cycles
        (1.0, 1 / 120),
        (2.0, 1 / 120),
        (0.25, 1 / 120),
        (3.0, 1 / 120),
    ],
)
def test_ramp_in_takes_ramp_in_s_over_dt_cycles(ramp_s, dt):
    r = Run(dt=dt, ramp_in=ramp_s)
    n = r.until(lambda s: s.gain >= 1.0)
    assert n == round(ramp_s / dt)
    assert r.sv.state == State.ACTIVE


@pytest.mark.parametrize(
    "ramp_s, dt",
    [
        (0.5, 1 / 120),
        (0.1, 1 / 120),
        (1.0, 1 / 100),
        (0.25, 1 / 120),
        (1.0, 1 / 120),
        (2.0, 1 / 120),
    ],
)
def test_request_withdrawn_ramps_out_within_ramp_out_s(ramp_s, dt):
    r = Run(dt=dt, ramp_in=0.2, ramp_out=ramp_s).active()
    s = r.step(requested=False)
    assert s.state == State.RAMP_OUT
    assert s.gain == pytest.approx(1.0 - dt / ramp_s)
    n = 1 + r.until(lambda s: s.gain == 0.0, requested=False)
    assert n * dt <= ramp_s + 1e-9
    assert r.sv.state == State.STANDBY
    assert all(h.state == State.RAMP_OUT for h in r.history[-n:-1])


def test_ramp_out_known_default_cycles():
    r = Run().active()
    n = r.until(lambda s: s.state == State.STANDBY, requested=False)
    assert n == 60  # 0.5 s at 120 Hz


def test_withdraw_mid_ramp_in_and_request_again_has_no_jump():
    r = Run()
    r.step(30)
    g = r.sv.gain
    assert g == pytest.approx(30 * DT)
    s = r.step(requested=False)
    assert s.state == State.RAMP_OUT and s.gain == pytest.approx(g - DT / RAMP_OUT)
    s = r.step(requested=True)
    assert s.state == State.RAMP_IN and s.gain == pytest.approx(g - DT / RAMP_OUT + DT / RAMP_IN)


def test_zero_ramp_times_switch_at_once():
    r = Run(ramp_in=0.0, ramp_out=0.0)
    s = r.step()
    assert s.state == State.ACTIVE and s.gain == 1.0
    s = r.step(requested=False)
    assert s.state == State.STANDBY and s.gain == 0.0


# ---------------------------------------------------------------------------
# faults


def test_fault_cuts_at_once_and_latches():
    r = Run().active()
    s = r.step(fault=Fault.STEERING_STALE)
    assert s.state == State.FAULT and s.gain == 0.0 and s.fault == Fault.STEERING_STALE and s.mode == Mode.FAULT
    # condition gone, no reset: still latched
    for _ in range(200):
        s = r.step()
        assert s.state == State.FAULT and s.gain == 0.0 and s.fault == Fault.STEERING_STALE
    # reset edge with no fault left: back to normal, ramping in again from 0
    s = r.step(reset=True)
    assert s.mode == Mode.NORMAL and s.fault == Fault.NONE
    assert s.state == State.RAMP_IN and s.gain == pytest.approx(DT / RAMP_IN)


def test_fault_in_standby():
    r = Run()
    s = r.step(requested=False, fault=Fault.BUS_ERROR)
    assert s.state == State.FAULT and s.fault == Fault.BUS_ERROR
    s = r.step(requested=False, reset=True)
    assert s.state == State.STANDBY and s.fault == Fault.NONE


def test_reset_while_condition_persists_does_not_clear():
    r = Run().active()
    r.step(fault=Fault.VEHICLE_STALE)
    for _ in range(3):
        s = r.step(fault=Fault.VEHICLE_STALE, reset=True)
        assert s.state == State.FAULT
        s = r.step(fault=Fault.VEHICLE_STALE, reset=False)
        assert s.state == State.FAULT
    # the condition clears in the same cycle as a reset edge: cleared
    s = r.step(reset=True)
    assert s.state == State.RAMP_IN and s.fault == Fault.NONE


def test_reset_needs_an_edge():
    r = Run().active()
    r.step(fault=Fault.DEADLINE_MISSED, reset=True)  # reset held from the start
    s = r.step(reset=True)  # condition gone, reset still held: no edge
    assert s.state == State.FAULT
    s = r.step(reset=True)
    assert s.state == State.FAULT
    r.step(reset=False)
    s = r.step(reset=True)  # new edge
    assert s.state == State.RAMP_IN


def test_first_fault_code_is_kept():
    r = Run().active()
    r.step(fault=Fault.VEHICLE_STALE)
    s = r.step(fault=Fault.STEERING_INVALID)
    assert s.fault == Fault.VEHICLE_STALE
    s = r.step(fault=Fault.OUTPUT_CHECK, reset=True)  # reset refused while a fault remains
    assert s.state == State.FAULT and s.fault == Fault.VEHICLE_STALE
    s = r.step()
    assert s.fault == Fault.VEHICLE_STALE
    s = r.step(reset=True)
    assert s.fault == Fault.NONE
    # a later fault is reported with its own code
    s = r.step(fault=Fault.SEND_FAILED)
    assert s.fault == Fault.SEND_FAILED


@pytest.mark.parametrize("fault", [f for f in Fault if f != Fault.NONE])
def test_every_fault_code_latches(fault):
    r = Run().active()
    s = r.step(fault=fault)
    assert s.state == State.FAULT and s.fault == fault and s.gain == 0.0


def test_fault_overrides_lane_change_inhibit_and_shutdown():
    r = Run().active()
    s = r.step(fault=Fault.FOREIGN_COMMAND, lane_change=True, inhibit=Inhibit.LOW_SPEED, shutdown=True)
    assert s.state == State.FAULT and s.gain == 0.0


# ---------------------------------------------------------------------------
# lane change


def test_lane_change_ramps_out_and_latches():
    r = Run().active()
    s = r.step(lane_change=True)
    assert s.state == State.LANE_CHANGE and s.mode == Mode.LANE_CHANGE
    assert s.gain == pytest.approx(1.0 - DT / RAMP_OUT)  # a ramp, not a cut
    n = 1 + r.until(lambda s: s.gain == 0.0, lane_change=True)
    assert n * DT <= RAMP_OUT + 1e-9
    # back in lane: stays off (no re-arm configured) for as long as you like
    for _ in range(1200):
        s = r.step()
        assert s.state == State.LANE_CHANGE and s.gain == 0.0


def test_lane_change_cleared_by_reset_edge():
    r = Run().active()
    r.step(60, lane_change=True)
    r.step(10)
    assert r.sv.state == State.LANE_CHANGE
    s = r.step(reset=True)
    assert s.mode == Mode.NORMAL and s.state == State.RAMP_IN


def test_lane_change_cleared_by_new_request_edge():
    r = Run().active()
    r.step(60, lane_change=True)
    r.step(10)
    s = r.step(requested=False)
    assert s.state == State.LANE_CHANGE
    s = r.step(requested=True)
    assert s.mode == Mode.NORMAL and s.state == State.RAMP_IN


def test_lane_change_reset_while_still_out_of_lane_does_nothing():
    r = Run().active()
    r.step(10, lane_change=True)
    s = r.step(lane_change=True, reset=True)
    assert s.state == State.LANE_CHANGE
    r.step(lane_change=True, requested=False)
    s = r.step(lane_change=True, requested=True)
    assert s.state == State.LANE_CHANGE
    # the edges were used up while out of lane
    s = r.step(10)
    assert s.state == State.LANE_CHANGE


def test_lane_change_rearms_after_rearm_s_in_lane():
    rearm = 1.0
    r = Run(rearm=rearm).active()
    r.step(60, lane_change=True)
    r.step()  # first cycle back in lane
    t_back = r.t
    n = r.until(lambda s: s.mode == Mode.NORMAL)
    t_rearm = r.t
    assert t_rearm - t_back == pytest.approx(rearm, abs=DT + 1e-9)
    assert t_rearm - t_back >= rearm - 1e-6
    assert all(h.state == State.LANE_CHANGE for h in r.history[-n - 1:-1])
    assert r.sv.state == State.RAMP_IN


def test_lane_change_rearm_timer_restarts_when_leaving_lane_again():
    r = Run(rearm=1.0).active()
    r.step(10, lane_change=True)
    r.step(100)  # 0.83 s in lane
    r.step(lane_change=True)  # out again
    r.step(100)  # another 0.83 s: not enough since the restart
    assert r.sv.state == State.LANE_CHANGE
    r.step(25)
    assert r.sv.mode == Mode.NORMAL


# ---------------------------------------------------------------------------
# inhibit and shutdown


@pytest.mark.parametrize("why", [Inhibit.WAITING_FOR_INPUTS, Inhibit.UNIT_NOT_READY, Inhibit.LOW_SPEED,
                                 Inhibit.OFF_COURSE])
def test_inhibit_ramps_out_and_resumes_by_itself(why):
    r = Run().active()
    s = r.step(inhibit=why)
    assert s.state == State.INHIBITED and s.gain == pytest.approx(1.0 - DT / RAMP_OUT)
    n = 1 + r.until(lambda s: s.gain == 0.0, inhibit=why)
    assert n * DT <= RAMP_OUT + 1e-9
    for _ in range(100):
        s = r.step(inhibit=why)
        assert s.state == State.INHIBITED and s.gain == 0.0 and s.mode == Mode.NORMAL
    s = r.step()  # condition gone, no reset or edge needed
    assert s.state == State.RAMP_IN
    r.until(lambda s: s.state == State.ACTIVE)


def test_inhibit_from_the_start_without_request():
    r = Run()
    s = r.step(requested=False, inhibit=Inhibit.WAITING_FOR_INPUTS)
    assert s.state == State.INHIBITED and s.gain == 0.0


def test_short_inhibit_resumes_from_current_gain():
    r = Run().active()
    r.step(6, inhibit=Inhibit.UNIT_NOT_READY)
    g = r.sv.gain
    assert g == pytest.approx(1 - 6 * DT / RAMP_OUT)
    s = r.step()
    assert s.state == State.RAMP_IN and s.gain == pytest.approx(g + DT / RAMP_IN)


def test_shutdown_ramps_out_to_standby():
    r = Run().active()
    s = r.step(shutdown=True)
    assert s.state == State.RAMP_OUT and s.gain == pytest.approx(1.0 - DT / RAMP_OUT)
    n = 1 + r.until(lambda s: s.state == State.STANDBY, shutdown=True)
    assert n * DT <= RAMP_OUT + 1e-9
    assert r.sv.gain == 0.0
    for _ in range(20):
        s = r.step(shutdown=True)  # still requested, but shutting down
        assert s.state == State.STANDBY and s.gain == 0.0


def test_shutdown_beats_inhibit():
    r = Run().active()
    s = r.step(shutdown=True, inhibit=Inhibit.LOW_SPEED)
    assert s.state == State.RAMP_OUT


# ---------------------------------------------------------------------------
# invariants over random input sequences


cycle_st = st.tuples(
    st.sampled_from([Fault.NONE] * 6 + [Fault.STEERING_STALE, Fault.BUS_ERROR]),
    st.booleans(),
    st.booleans(),
    st.sampled_from([False] * 5 + [True]),
    st.sampled_from([Inhibit.NONE] * 4 + [Inhibit.LOW_SPEED, Inhibit.OFF_COURSE]),
    st.sampled_from([False] * 8 + [True]),
)


@settings(max_examples=120, deadline=None)
@given(st.lists(cycle_st, min_size=1, max_size=150), st.floats(0.0, 2.0), st.floats(0.0, 2.0),
       st.one_of(st.none(), st.floats(0.1, 2.0)))
def test_supervisor_invariants(cycles, ramp_in, ramp_out, rearm):
    sv = Supervision()
    up = DT / ramp_in if ramp_in > 0 else 1.0
    down = DT / ramp_out if ramp_out > 0 else 1.0
    for k, c in enumerate(cycles, start=1):
        inp = inputs(*c)
        prev = sv
        sv = supervise(sv, inp, k * DT, DT, Ramps(ramp_in_s=ramp_in, ramp_out_s=ramp_out, rearm_s=rearm))
        assert 0.0 <= sv.gain <= 1.0 and not math.isnan(sv.gain)
        assert (sv.state == State.FAULT) == (sv.mode == Mode.FAULT) == (sv.fault != Fault.NONE)
        if inp.fault != Fault.NONE:
            assert sv.state == State.FAULT and sv.gain == 0.0
        if sv.state == State.FAULT:
            assert sv.gain == 0.0
        else:
            # no jumps: the gain moves by at most one ramp step per cycle
            assert sv.gain - prev.gain <= up + 1e-8
            assert prev.gain - sv.gain <= down + 1e-8
        if sv.state == State.ACTIVE:
            assert sv.gain == 1.0
        if sv.state == State.STANDBY:
            assert sv.gain == 0.0
        if sv.gain > prev.gain:
            assert sv.state in (State.RAMP_IN, State.ACTIVE) and inp.requested
        if sv.state in (State.RAMP_IN, State.ACTIVE):
            assert inp.requested and not inp.shutdown and not inp.lane_change and inp.inhibit == Inhibit.NONE
        if inp.lane_change and sv.mode != Mode.FAULT:
            assert sv.state == State.LANE_CHANGE
        if prev.mode == Mode.FAULT and sv.mode != Mode.FAULT:
            assert inp.reset and not prev.reset_prev and inp.fault == Fault.NONE
