"""Rules of the safety and supervisor tables (docs/safety.md) that mutation testing found
untested (tools/mutation). Each test names the rule it holds, as docs/safety.md words it."""

from __future__ import annotations

import pytest

from hgs_runtime.core.checker import Envelope, Violation, check_command
from hgs_runtime.core.feeds import CounterTrack, counter_step_ok, track_counter
from hgs_runtime.core.guidance import Gains
from hgs_runtime.core.host import HostConfig, gains_in_force, read_host
from hgs_runtime.core.feeds import ControlSample, Feed
from hgs_runtime.core.limits import Limits, limit, quantise, rate_limit
from hgs_runtime.protocol import RejectReason
from hgs_runtime.core.step import Frame
from hgs_runtime.core.supervisor import Fault, Inhibit, State
from hgs_runtime.core.watchdog import recent_misses

from cankit import decode_command
from stepkit import ControlValues, Rig

DT = 1.0 / 120.0
LIM = Limits(max_torque=5.0, rate_up=5.0, rate_down=20.0, ramp_in_s=1.0, ramp_out_s=0.5, resolution=0.001)
ENV = Envelope(max_torque=5.0, rate_up=5.0, rate_down=20.0, min_ramp_in_s=1.0, min_ramp_out_s=0.5, resolution=0.001)
OK, REPEATED, COUNTER, CRC = RejectReason.NONE, RejectReason.REPEATED, RejectReason.COUNTER, RejectReason.CRC


# -- "steering-unit or vehicle-state frames older than 3 periods": a feed that never speaks -----

@pytest.mark.parametrize("silent", ["steering", "vehicle"])
def test_a_feed_that_never_speaks_grants_no_guidance(silent):
    rig = Rig()
    rig.control = ControlValues(enable_request=1)
    cycles = rig.run_for(1.0, steering=silent != "steering", vehicle=silent != "vehicle")
    assert all(c.record.inhibit == Inhibit.WAITING_FOR_INPUTS for c in cycles)
    assert all(c.torque == 0.0 and not c.enable for c in cycles)
    assert all(c.sup_state in (State.STANDBY, State.INHIBITED) for c in cycles)


# -- "enable request, control timeout, fault reset, preset choice" (host.py) ---------------------

def _host_cfg() -> HostConfig:
    own = Gains(k1=0.3, a1=1.0, a2=0.0, a3=0.0, a4=0.0)
    presets = tuple(Gains(k1=0.1 * (i + 1), a1=1.0, a2=0.0, a3=0.0, a4=0.0) for i in range(4))
    return HostConfig(enable_on_start=True, control_timeout=1.0, gains=own, preset_gains=presets,
                      preset_names=("manual", "hg-normal", "hg-strong", "automated"))


def test_preset_minus_one_runs_the_configs_own_gains_not_the_last_preset():
    cfg = _host_cfg()
    assert gains_in_force(cfg, -1) is cfg.gains and gains_in_force(cfg, 0) is cfg.preset_gains[0]
    assert read_host(cfg, Feed(), -1, False, 0.0, []).gains is cfg.gains


@pytest.mark.parametrize("index", [4, 5, 15])
def test_a_preset_index_past_the_list_keeps_the_preset_in_force(index):
    cfg = _host_cfg()
    control = Feed(sample=ControlSample(enable_request=True, fault_reset=False, preset=index), t=0.0)
    events: list = []
    req = read_host(cfg, control, 2, False, 0.0, events)
    assert req.preset == 2 and req.gains is cfg.preset_gains[2] and events == []


def test_preset_index_3_is_the_last_one_taken():
    cfg = _host_cfg()
    control = Feed(sample=ControlSample(enable_request=True, fault_reset=False, preset=3), t=0.0)
    events: list = []
    assert read_host(cfg, control, 0, False, 0.0, events).preset == 3
    assert events == [("preset_changed", {"preset": "automated"})]


def test_a_control_frame_with_preset_15_does_not_stop_the_step():
    rig = Rig()
    rig.control = ControlValues(enable_request=1, preset=15)
    c = rig.run_for(0.2)[-1]
    assert c.record.preset == rig.params.config.initial_preset


def test_the_control_timeout_is_judged_strictly_after_the_last_sample():
    cfg = _host_cfg()
    control = Feed(sample=ControlSample(enable_request=True, fault_reset=False, preset=None), t=0.0)
    assert read_host(cfg, control, 0, False, 1.0, []).requested  # exactly the timeout: still requested
    assert not read_host(cfg, control, 0, False, 1.0 + 1e-9, []).requested


# -- "3 missed deadlines within 120 cycles": the window's edge -------------------------------

def test_a_missed_cycle_counts_for_exactly_the_window():
    assert recent_misses((), 10, 2, 120) == (8, 9)
    assert recent_misses((5,), 124, 0, 120) == (5,)  # 5 > 124 - 120: still inside
    assert recent_misses((5,), 125, 0, 120) == ()  # 5 is 120 cycles back: out
    assert recent_misses((5, 6, 200), 126, 0, 120) == (200,)


@pytest.mark.parametrize("third_after, faults", [(118, True), (119, False)])
def test_deadline_missed_on_the_third_miss_in_the_window(third_after, faults):
    """The window is the cycle and the 119 before it: a first miss at index a still counts
    when the third one is missed at a + 118 (judged in cycle a + 119), not at a + 119."""
    rig = Rig()
    rig.control = ControlValues(enable_request=1)
    rig.activate()
    a = rig.run(missed=1).inputs.cycle - 1  # the index skipped
    c = rig.run(missed=1)
    assert c.fault is Fault.NONE
    while rig.cycle < a + third_after:
        rig.run()
    c = rig.run(missed=1)
    assert c.inputs.cycle == a + third_after + 1
    assert (c.fault is Fault.DEADLINE_MISSED) is faults
    assert (c.torque == 0.0 and not c.enable) if faults else c.sup_state is State.ACTIVE


# -- feeds: sequence, id type, foreign frames, counters --------------------------------------

def test_a_simulator_frozen_at_sequence_0_goes_stale():
    """Rule "vehicle-state frames older than 3 periods": a repeated instant is not fresh."""
    rig = Rig()
    rig.control = ControlValues(enable_request=1)
    rig.settle(0.2)
    cycles = [rig.run(frames=[rig.steering_frame(), *rig.vehicle_frames(seq=0), rig.control_frame()])
              for _ in range(6)]
    assert sum(c.record.new_vehicle_sample for c in cycles) <= 1
    assert cycles[-1].fault is Fault.VEHICLE_STALE and cycles[-1].torque == 0.0


def test_a_29_bit_frame_with_a_mapped_11_bit_id_is_unknown():
    """Rule "unknown and foreign ids": a frame's id is looked up with its id type."""
    rig = Rig()
    rig.settle(0.2)
    good = rig.steering_frame()
    as_29 = Frame(good.arbitration_id, good.data, good.dlc, True)
    before = rig.state.counts.unknown
    cycles = [rig.run(frames=[Frame(as_29.arbitration_id, rig.steering_frame().data, 8, True),
                              *rig.vehicle_frames()]) for _ in range(5)]
    assert rig.state.counts.unknown == before + 5
    assert cycles[-1].fault is Fault.STEERING_STALE


def test_a_foreign_status_frame_does_not_hide_a_foreign_command_after_it():
    """Rule "a frame with our own command ID from another node": every frame of the drain is seen."""
    rig = Rig()
    rig.settle(0.2)
    status_id = rig.protocol.status.frame_id
    c = rig.run(extra=[Frame(status_id, bytes(8), 8, False), rig.command_frame(1.0)])
    assert c.fault is Fault.FOREIGN_COMMAND and c.torque == 0.0 and not c.enable


def test_a_foreign_status_frame_alone_is_ignored():
    rig = Rig()
    rig.settle(0.2)
    c = rig.run(extra=[Frame(rig.protocol.status.frame_id, bytes(8), 8, False)])
    assert c.fault is Fault.NONE and c.sup_state is State.ACTIVE


def test_counter_step_rule():
    """Rule "counter +1 modulo 2^n, up to max_counter_step; a repeated value rejects"."""
    assert counter_step_ok(-1, 7, 16, 1) is OK  # no previous value
    assert counter_step_ok(3, 4, 16, 1) is OK
    assert counter_step_ok(15, 0, 16, 1) is OK  # wraps
    assert counter_step_ok(4, 4, 16, 1) is REPEATED
    assert counter_step_ok(3, 5, 16, 1) is COUNTER
    assert counter_step_ok(3, 5, 16, 2) is OK
    assert counter_step_ok(3, 6, 16, 2) is COUNTER
    assert counter_step_ok(3, 3, 0, 1) is OK  # no modulus: no counter


def test_each_unreadable_frame_allows_one_more_counter_step():
    track = CounterTrack(last=3, lost=0, seen=0.0)
    for _ in range(2):
        reason, track = track_counter(CRC, -1, track, 0.01, 0.025, 16, 1)
        assert reason is CRC
    assert (track.last, track.lost, track.seen) == (3, 2, 0.0)
    assert track_counter(OK, 6, track, 0.02, 0.025, 16, 1)[0] is OK  # 1 + 2 lost
    assert track_counter(OK, 7, track, 0.02, 0.025, 16, 1)[0] is COUNTER
    reason, after = track_counter(OK, 6, track, 0.02, 0.025, 16, 1)
    assert (after.last, after.lost, after.seen) == (6, 0, 0.02)


def test_the_counter_resynchronises_after_a_gap_longer_than_the_staleness_limit():
    track = CounterTrack(last=3, lost=0, seen=0.0)
    assert track_counter(OK, 9, track, 0.025, 0.025, 16, 1)[0] is COUNTER  # exactly the limit: judged
    assert track_counter(OK, 9, track, 0.0251, 0.025, 16, 1)[0] is OK  # longer: resynchronised
    assert track_counter(OK, 3, track, 0.01, 0.025, 16, 1)[0] is REPEATED
    assert track_counter(CRC, 4, track, 0.01, 0.025, 16, 1)[0] is CRC  # a rejected frame stays rejected
    first = track_counter(OK, 9, CounterTrack(), 0.0, 0.025, 16, 1)
    assert first[0] is OK and first[1].last == 9


def test_the_command_counter_runs_on_and_a_failed_send_gives_its_counter_to_the_next():
    """Rule "command counter after a failed send" (command.py)."""
    rig = Rig()
    counters = [decode_command(rig.run().command)[2] for _ in range(20)]
    assert counters == [i % 16 for i in range(20)]
    c = rig.run(tx_failed=1)  # command 19 (counter 3) never reached the bus: this one takes its counter
    assert decode_command(c.command)[2] == 3
    assert decode_command(rig.run().command)[2] == 4


# -- "clamp, ramp gain, rate limit, rounding" (limits.py) and the output check ----------------

@pytest.mark.parametrize("resolution, bound", [(0.003, 5.0), (0.001, 5.0), (0.007, 1.0), (0.1, 0.7), (0.3, 0.9)])
def test_rounding_never_steps_past_the_bound(resolution, bound):
    """Rule "rounded to the command signal's resolution (never past the bound)"."""
    for value in (bound, bound + resolution / 3, bound + 10 * resolution, -bound, -bound - resolution / 3):
        q = quantise(value, resolution, bound)
        assert abs(q) <= bound and abs(q) > bound - resolution - 1e-12, (value, q)
        assert (q > 0) == (value > 0)


def test_rounding_takes_the_largest_step_count_within_the_bound():
    # int(1.7 / 0.1) is 17 but 17 · 0.1 > 1.7 in floats: 16 steps
    assert quantise(2.0, 0.1, 1.7) == 16 * 0.1 and quantise(-2.0, 0.1, 1.7) == -16 * 0.1
    # int(4.3 / 0.1) is 42 but 43 · 0.1 <= 4.3 in floats: 43 steps
    assert quantise(5.0, 0.1, 4.3) == 43 * 0.1 and quantise(-5.0, 0.1, 4.3) == -43 * 0.1
    assert quantise(5.0, 0.001, 5.0) == 5.0
    assert quantise(0.0004, 0.001, 5.0) == 0.0 and quantise(0.0006, 0.001, 5.0) == 0.001
    assert quantise(1.23456, 0.0, 5.0) == 1.23456  # no resolution: unchanged


@pytest.mark.parametrize("prev", [1.0, -1.0])
def test_sign_reversal_from_exactly_one_nm_goes_through_zero(prev):
    """Rule "rate limit (decay ≤ 20 N·m/s, growth ≤ 5 N·m/s)" across a sign reversal."""
    out = rate_limit(prev, -0.95 * prev, DT, LIM)
    assert out == pytest.approx(prev - 20.0 * DT * prev)  # first toward zero, at the decay rate
    assert check_command(-0.95 * prev, True, prev, DT, ENV) is Violation.RATE
    assert check_command(prev - 20.0 * DT * prev, True, prev, DT, ENV) is Violation.OK


def test_sign_reversal_that_reaches_zero_within_the_cycle_grows_with_the_time_left():
    small = 20.0 * DT / 2  # reaches zero in half a cycle
    out = rate_limit(small, -1.0, DT, LIM)
    assert out == pytest.approx(-5.0 * DT / 2)
    assert rate_limit(-small, 1.0, DT, LIM) == pytest.approx(5.0 * DT / 2)
    assert check_command(-5.0 * DT / 2, True, small, DT, ENV) is Violation.OK
    assert check_command(-5.0 * DT, True, small, DT, ENV) is Violation.RATE


def test_a_withdrawn_target_decays_at_the_decay_rate():
    """Rule "rate limit (decay ≤ 20 N·m/s, a cut to 0 always allowed)": the limiter itself ramps down."""
    assert rate_limit(1.0, 0.0, DT, LIM) == pytest.approx(1.0 - 20.0 * DT)
    assert rate_limit(-1.0, 0.0, DT, LIM) == pytest.approx(-1.0 + 20.0 * DT)
    assert rate_limit(0.1, 0.0, DT, LIM) == 0.0
    assert rate_limit(0.0, 0.0, DT, LIM) == 0.0


def test_a_target_within_reach_is_taken_exactly():
    """Rule "rate limit": a target reachable within the cycle is the result itself (no float drift
    from prev + step), up to and including a step of exactly the rate."""
    up = Limits(max_torque=5.0, rate_up=1.0, rate_down=1.0, ramp_in_s=1.0, ramp_out_s=0.5, resolution=0.001)
    assert 0.03 + (0.29 - 0.03) != 0.29  # (why these values: the float sum differs)
    assert rate_limit(0.03, 0.29, 0.29 - 0.03, up) == 0.29
    assert 0.03 - (0.03 - 0.01) != 0.01
    assert rate_limit(0.03, 0.01, 0.03 - 0.01, up) == 0.01


def test_a_fading_command_follows_a_smaller_target_of_the_same_sign():
    """Rule "ramp gain (out in 0.5 s on disable)": while fading, a smaller target of the same
    sign is followed, not dropped to 0."""
    out = limit(0.5, 0.8, 0.5, DT, LIM, fading=True)
    assert out.target == pytest.approx(0.4) and out.exact == pytest.approx(0.4)
    assert limit(0.5, -0.8, 0.5, DT, LIM, fading=True).target == 0.0  # reversing: withdrawn
    assert limit(0.5, 2.0, 0.5, DT, LIM, fading=True).target == 0.5  # growing: held


def test_the_checker_bound_admits_exactly_its_tolerance():
    """Rule "output check (bound)": |T| up to the envelope's bound plus 1e-9 passes, beyond it does not."""
    at = 5.0 + 1e-9
    assert check_command(at, True, at, DT, ENV) is Violation.OK
    assert check_command(-at, True, -at, DT, ENV) is Violation.OK
    assert check_command(5.0 + 3e-9, True, 5.0 + 3e-9, DT, ENV) is Violation.OVER_BOUND
