"""The drain (hgs_runtime/core/feeds.py, its module text; docs/design.md "Where each rule lives":
"counter judgement, bad-frame history, vehicle instants, unknown and foreign ids" and "the 32-bit
sequence rule"): the sequence and counter rules, the network feed's datagrams, a steering unit of
several messages, the sample layouts, and the feeds' rules of docs/safety.md through the step
(a frozen sequence, the id type, foreign frames)."""

from __future__ import annotations

import math

import pytest

from hgs_runtime.core.feeds import (ControlSample, CounterTrack, Drained, Feed, FeedConfig, FeedTables, counter_step_ok,
                               drain, initial_feeds, sequence_step, track_counter, track_sequence,
                               RESYNC_RUN, RESYNC_STEP)
from hgs_runtime.core.frames import Frame
from hgs_runtime.core.supervisor import Fault, State
from hgs_runtime.protocol import RejectReason
from hgs_runtime.protocol.datagrams import encode_control, encode_vehicle

from stepkit import ControlValues, Rig
from udpkit import UdpRig, record_frame

OK, REPEATED, REVERSED, CRC, COUNTER = (RejectReason.NONE, RejectReason.REPEATED, RejectReason.REVERSED,
                                        RejectReason.CRC, RejectReason.COUNTER)
P = 1.0 / 120.0


# -- the 32-bit sequence rule -----------------------------------------------------------------

def test_sequence_step_ahead_repeated_and_older():
    assert sequence_step(10, 11) == (OK, False)
    assert sequence_step(10, 12) == (OK, True)  # skipped one: a jump, accepted
    assert sequence_step(10, 10) == (REPEATED, False)
    assert sequence_step(10, 9) == (REVERSED, False)
    assert sequence_step(0xFFFFFFFF, 0) == (OK, False)  # wraps
    assert sequence_step(0, (1 << 31) - 1) == (OK, True)  # just under half the space ahead: ahead
    assert sequence_step(0, 1 << 31) == (REVERSED, False)  # half the space: older


def test_track_sequence_takes_the_newest_number_and_keeps_it_on_a_rejection():
    d = Drained()
    reason, track = track_sequence(OK, 7, CounterTrack(), 1.0, 0.025, d)  # the first: any number
    assert reason is OK and (track.last, track.lost, track.seen) == (7, 0, 1.0)
    reason, after = track_sequence(OK, 9, track, 1.01, 0.025, d)
    assert reason is OK and (after.last, after.seen) == (9, 1.01) and d.jumps == 1
    reason, after = track_sequence(OK, 6, track, 1.01, 0.025, d)
    assert reason is REVERSED and (after.last, after.lost, after.seen) == (7, 0, 1.01)  # still fresh
    reason, after = track_sequence(OK, 8, track, 1.025, 0.025, d)  # exactly the gap: judged
    assert reason is OK and d.jumps == 1
    reason, after = track_sequence(OK, 3, track, 1.0251, 0.025, d)  # longer: any number taken
    assert reason is OK and after.last == 3 and d.jumps == 1
    reason, after = track_sequence(CRC, 8, track, 1.01, 0.025, d)  # a rejected record stays rejected
    assert reason is CRC and (after.last, after.seen) == (7, 1.01)
    assert track_sequence(CRC, -1, track, 1.01, 0.025, d) == (CRC, track)  # its number is not trusted


def _sequences(numbers, gap=0.0):
    """Each number judged in turn, 1/120 s apart (``gap`` s before the first), fresh throughout."""
    d, track, reasons, t = Drained(), CounterTrack(), [], 1.0
    for n in numbers:
        reason, track = track_sequence(OK, n, track, t, 0.025, d)
        reasons.append(reason)
        t += 1 / 120
    return reasons, track, d


def test_a_far_ahead_number_does_not_poison_the_stream_for_good():
    """One datagram with sequence 2**30, then the real sender's 11, 12, ...: the real stream is
    rejected RESYNC_RUN - 1 times, then taken again (counted as a jump) and stays taken."""
    real = list(range(11, 41))
    reasons, track, d = _sequences([10, 1 << 30, *real])
    assert reasons[:2] == [OK, OK]
    assert reasons[2:2 + RESYNC_RUN - 1] == [REVERSED] * (RESYNC_RUN - 1)
    assert set(reasons[2 + RESYNC_RUN - 1:]) == {OK} and track.last == 40
    assert d.jumps == 2  # the far-ahead number and the resynchronisation


def test_a_restarted_sender_is_taken_after_a_run_and_a_gap_of_more_than_a_step_breaks_the_run():
    reasons, track, _ = _sequences([500, 501, *range(1, 1 + RESYNC_RUN)])
    assert reasons[-1] is OK and reasons[-2] is REVERSED and track.last == RESYNC_RUN
    # older numbers that do not follow one another (a step above RESYNC_STEP) never make a run
    scattered = [1 + i * (RESYNC_STEP + 1) for i in range(3 * RESYNC_RUN)]
    reasons, track, _ = _sequences([10 ** 6, *scattered])
    assert set(reasons[1:]) == {REVERSED} and track.last == 10 ** 6


def test_the_run_counts_from_zero_steps_up_to_resync_step_and_leaves_a_fresh_stream():
    """A sender restarted at 0 is taken at its RESYNC_RUN-th datagram exactly; steps of exactly
    RESYNC_STEP still make a run; the stream taken is fresh and clean (an older number right
    after it is refused again)."""
    reasons, track, _ = _sequences([5000, *range(RESYNC_RUN)])
    assert reasons[1:] == [REVERSED] * (RESYNC_RUN - 1) + [OK]
    assert (track.last, track.lost, track.run, track.run_last) == (RESYNC_RUN - 1, 0, 0, -1)
    assert track.seen == pytest.approx(1.0 + RESYNC_RUN / 120)
    reasons, track, _ = _sequences([5000, *range(0, RESYNC_RUN * RESYNC_STEP, RESYNC_STEP), 2])
    assert reasons[RESYNC_RUN] is OK and track.last == (RESYNC_RUN - 1) * RESYNC_STEP
    assert reasons[-1] is REVERSED  # 2 is older than the stream just taken, which is fresh


def test_interleaved_senders_and_replayed_datagrams_never_take_over():
    """A second sender (or a replay of an older recording) interleaved with the live one: every
    accepted datagram of the live stream breaks the other's run, so it is refused throughout."""
    live = range(1000, 1000 + 4 * RESYNC_RUN)
    old = range(1, 1 + 4 * RESYNC_RUN)
    reasons, track, _ = _sequences([n for pair in zip(live, old) for n in pair])
    assert reasons[0::2] == [OK] * len(live) and reasons[1::2] == [REVERSED] * len(old)
    assert track.last == live[-1]
    # past datagrams sent again while the live sender is silent look like a restarted sender (the
    # sequence number is no authentication): taken after a run, as a restart would be
    reasons, _, _ = _sequences([*range(1000, 1010), *range(1000, 1010)])
    assert reasons[10:10 + RESYNC_RUN - 1] == [REVERSED] * (RESYNC_RUN - 1) and reasons[10 + RESYNC_RUN - 1] is OK


# -- the counter rule -------------------------------------------------------------------------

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



# -- the network feed at the drain ---------------------------------------------------------------

def _udp():
    rig = UdpRig()
    cfg = rig.params.config.feeds
    return cfg, FeedTables(rig.protocol, cfg)  # built here: its layouts are what the test holds


def _vehicle_frame(seq: int, crc_ok: bool = True, **kw) -> Frame:
    values = dict(sim_time=1.0, x=12.5, y=-3.25, yaw=0.5, speed=20.0, yaw_rate=0.125, sideslip=0.0625,
                  turn_signal=2)
    values.update(kw)
    data = encode_vehicle(sequence=seq, **values)
    if not crc_ok:
        data = data[:-1] + bytes([data[-1] ^ 0xFF])
    return record_frame(data)


def _control_frame(seq: int, crc_ok: bool = True, **kw) -> Frame:
    values = dict(enable_request=True, fault_reset=False, preset=2, mark=0)
    values.update(kw)
    data = encode_control(sequence=seq, **values)
    if not crc_ok:
        data = data[:-1] + bytes([data[-1] ^ 0xFF])
    return record_frame(data, control=True)


def test_a_vehicle_datagram_is_the_vehicle_sample():
    cfg, tables = _udp()
    assert tables.sideslip_mapped  # the record carries the sideslip
    events: list = []
    feeds, d = drain(cfg, tables, initial_feeds(tables), [_vehicle_frame(5)], 2.0, events)
    v = feeds.vehicle.sample
    assert (v.x, v.y, v.yaw, v.speed, v.yaw_rate, v.sideslip, v.turn_signal, v.sequence) == (
        12.5, -3.25, 0.5, 20.0, 0.125, 0.0625, 2, 5)
    assert feeds.vehicle.t == 2.0 and feeds.vehicle.history == 0 and d.new_vehicle_sample
    assert (feeds.vehicle.stream.last, feeds.vehicle.stream.seen) == (5, 2.0)
    assert (d.rejected, d.unknown, d.jumps, events) == (0, 0, 0, [])


def test_a_rejected_vehicle_datagram_keeps_the_sample_counts_and_reports_once():
    cfg, tables = _udp()
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [_vehicle_frame(5)], 2.0, [])
    events: list = []
    after, d = drain(cfg, tables, feeds, [_vehicle_frame(5, x=1.0), _vehicle_frame(4)], 2.01, events)
    assert after.vehicle.sample is feeds.vehicle.sample and after.vehicle.t == 2.0 and not d.new_vehicle_sample
    assert after.vehicle.history == 0b11 and d.rejected == 2
    assert d.rejections == [("UDP_VehicleState", "REPEATED"), ("UDP_VehicleState", "REVERSED")]
    assert events == [("frame_rejected", {"message": "UDP_VehicleState", "reason": "REPEATED"})]
    after, d = drain(cfg, tables, after, [_vehicle_frame(8)], 2.02, events)  # a jump: taken, counted
    assert after.vehicle.sample.sequence == 8 and d.jumps == 1 and after.vehicle.history == 0b110


def test_can_vehicle_frames_are_not_routed_with_the_network_feed():
    cfg, tables = _udp()
    rig = Rig()
    feeds, d = drain(cfg, tables, initial_feeds(tables), rig.vehicle_frames(), 2.0, [])
    assert d.unknown == len(rig.protocol.vehicle) and feeds.vehicle.sample is None


def test_a_control_datagram_is_the_hosts_sample_and_a_new_mark_is_an_event():
    cfg, tables = _udp()
    events: list = []
    feeds, d = drain(cfg, tables, initial_feeds(tables), [_control_frame(1, mark=7)], 2.0, events)
    c = feeds.control.sample
    assert (c.enable_request, c.fault_reset, c.preset, c.mark) == (True, False, 2, 7)
    assert feeds.control.t == 2.0 and feeds.control.history == 0 and feeds.control.track.last == 1
    assert events == [("trial_mark", {"mark": 7})]
    events = []
    feeds, _ = drain(cfg, tables, feeds, [_control_frame(2, mark=7, enable_request=False, fault_reset=True,
                                                         preset=None)], 2.01, events)
    c = feeds.control.sample
    assert (c.enable_request, c.fault_reset, c.preset, c.mark) == (False, True, None, 7) and events == []
    feeds, _ = drain(cfg, tables, feeds, [_control_frame(3, mark=9)], 2.02, events)
    assert events == [("trial_mark", {"mark": 9})]
    events = []
    feeds, _ = drain(cfg, tables, feeds, [_control_frame(4, mark=0)], 2.03, events)
    assert feeds.control.sample.mark == 0 and events == []  # mark 0: none


def test_a_rejected_control_datagram_keeps_the_hosts_sample_and_is_not_reported_one_by_one():
    cfg, tables = _udp()
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [_control_frame(1)], 2.0, [])
    events: list = []
    after, d = drain(cfg, tables, feeds, [_control_frame(1, mark=5), _control_frame(2, crc_ok=False)], 2.5, events)
    assert after.control.sample is feeds.control.sample and after.control.t == 2.0
    assert after.control.history == 0b11 and after.control.track.last == 1 and after.control.track.seen == 2.5
    assert d.rejections == [("UDP_Control", "REPEATED"), ("UDP_Control", "CRC")] and events == []


def test_the_control_datagrams_resynchronise_after_the_control_timeout():
    cfg, tables = _udp()
    assert cfg.control_resync == 1.0
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [_control_frame(10)], 2.0, [])
    _, d = drain(cfg, tables, feeds, [_control_frame(3)], 3.0, [])
    assert d.rejections == [("UDP_Control", "REVERSED")]
    after, d = drain(cfg, tables, feeds, [_control_frame(3)], 3.001, [])
    assert d.rejected == 0 and after.control.track.last == 3


# -- a steering unit of several messages (honda-lkas: STEER_STATUS, STEERING_SENSORS) ---------------

def _honda(slack: tuple = (0.0, 0.0)):
    rig = Rig(overrides=["unit=honda-lkas"])
    base = rig.params.config.feeds
    cfg = FeedConfig(stale_after=base.stale_after, pair_window=base.pair_window, invalid_window=10,
                     max_counter_step=1, steering_slack=slack)
    return rig, cfg, FeedTables(rig.protocol, cfg)


def _part_frame(rig: Rig, i: int, values: list, counter: int, crc_ok: bool = True) -> Frame:
    m = rig.protocol.steering_parts[i]
    payload = m.encode(values, counter)
    if not crc_ok:
        payload = payload[:-1] + bytes([payload[-1] ^ 0x0F])
        assert m.check(payload, m.length)[0] is not OK
    return Frame(m.frame_id, payload, m.length, m.is_extended)


def test_several_steering_messages_make_one_sample_once_each_has_sent():
    rig, cfg, tables = _honda()
    feeds = initial_feeds(tables)
    assert len(feeds.steering_parts) == 2
    status = _part_frame(rig, 0, [1.0, 0], 1)  # driver_torque, unit_state
    sensors = _part_frame(rig, 1, [0.25, -0.5], 1)  # wheel_angle, wheel_rate
    feeds, _ = drain(cfg, tables, feeds, [status], 2.0, [])
    assert feeds.steering.sample is None and feeds.steering.t is None  # STEERING_SENSORS not yet
    assert feeds.steering_parts[0].t == 2.0 and feeds.steering_parts[1].t is None
    feeds, _ = drain(cfg, tables, feeds, [sensors], 2.01, [])
    s = feeds.steering.sample
    assert s.driver_torque == pytest.approx(1.0) and s.unit_state == 0
    assert s.wheel_angle == pytest.approx(0.25, abs=0.01) and s.wheel_rate == pytest.approx(-0.5, abs=0.01)
    assert math.isnan(s.motor_torque)  # not mapped
    assert feeds.steering.t == 2.0  # dated by the oldest message
    kept, _ = drain(cfg, tables, feeds, [], 2.02, [])
    assert kept.steering_parts is feeds.steering_parts and kept.steering is feeds.steering


def test_each_steering_message_is_judged_on_its_own():
    rig, cfg, tables = _honda()
    feeds, _ = drain(cfg, tables, initial_feeds(tables),
                     [_part_frame(rig, 0, [1.0, 0], 1), _part_frame(rig, 1, [0.25, 0.0], 1)], 2.0, [])
    events: list = []
    bad = _part_frame(rig, 1, [0.5, 0.0], 2, crc_ok=False)
    after, d = drain(cfg, tables, feeds, [_part_frame(rig, 0, [2.0, 0], 2), bad], 2.01, events)
    assert after.steering_parts[0].history == 0 and after.steering_parts[1].history == 1
    assert after.steering_parts[1].t == 2.0 and after.steering.sample.driver_torque == pytest.approx(2.0)
    assert after.steering.sample.wheel_angle == pytest.approx(0.25, abs=0.01)  # its last valid value
    assert d.rejected == 1 and events == [("frame_rejected", {"message": "STEERING_SENSORS", "reason": "CRC"})]
    after, d = drain(cfg, tables, after, [_part_frame(rig, 1, [0.5, 0.0], 1)], 2.02, events)  # its last readable counter again
    assert d.rejections == [("STEERING_SENSORS", "REPEATED")] and len(events) == 1  # history not clean: once
    after, d = drain(cfg, tables, after, [_part_frame(rig, 0, [2.0, 0], 0)], 2.02, [])  # 2 -> 0: a step of 2
    assert d.rejections == [("STEER_STATUS", "COUNTER")]


def test_a_slower_steering_message_is_held_to_its_own_staleness_limit():
    """Each message's limit is ``stale_after`` plus its slack: the combined feed is dated by the
    oldest of the messages' times, each plus its slack, and its counter gap grows by the slack."""
    rig, cfg, tables = _honda(slack=(0.0, 0.5))
    feeds, _ = drain(cfg, tables, initial_feeds(tables),
                     [_part_frame(rig, 0, [1.0, 0], 1), _part_frame(rig, 1, [0.25, 0.0], 1)], 2.0, [])
    assert feeds.steering.t == 2.0  # min(2.0 + 0, 2.0 + 0.5)
    later, _ = drain(cfg, tables, feeds, [_part_frame(rig, 0, [1.0, 0], 2)], 2.25, [])
    assert later.steering.t == 2.25  # the status' 2.25 before the sensors' 2.0 + 0.5
    later, _ = drain(cfg, tables, feeds, [_part_frame(rig, 0, [1.0, 0], 2)], 2.75, [])
    assert later.steering.t == 2.5  # now the sensors' 2.0 + 0.5
    # a sensors frame 0.4 s after its last one, counter +3: inside its own gap (0.025 + 0.5), judged
    _, d = drain(cfg, tables, feeds, [_part_frame(rig, 1, [0.25, 0.0], 0)], 2.4, [])
    assert d.rejections == [("STEERING_SENSORS", "COUNTER")]


def test_the_steering_slack_of_a_message_without_one_is_zero():
    rig, cfg, tables = _honda(slack=())
    feeds, _ = drain(cfg, tables, initial_feeds(tables),
                     [_part_frame(rig, 0, [1.0, 0], 1), _part_frame(rig, 1, [0.25, 0.0], 1)], 2.0, [])
    assert feeds.steering.t == 2.0
    _, d = drain(cfg, tables, feeds, [_part_frame(rig, 1, [0.25, 0.0], 0)], 2.4, [])
    assert d.rejected == 0  # 0.4 s > 0.025 s: resynchronised


# -- one steering message, the control frame, the vehicle instant ---------------------------------

def test_the_steering_sample_holds_every_signal_of_its_message():
    rig = Rig()
    cfg = rig.params.config.feeds
    tables = FeedTables(rig.protocol, cfg)
    frame = rig.steering_frame(driver_torque=1.5, wheel_angle=-0.25, wheel_rate=0.5, motor_torque=-2.0, unit_state=2)
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [frame], 2.0, [])
    s = feeds.steering.sample
    assert s.driver_torque == pytest.approx(1.5) and s.wheel_angle == pytest.approx(-0.25, abs=1e-3)
    assert s.wheel_rate == pytest.approx(0.5, abs=0.02) and s.motor_torque == pytest.approx(-2.0, abs=0.01)
    assert s.unit_state == 2 and feeds.steering.t == 2.0 and feeds.steering.track.last == 0
    assert feeds.steering_parts == ()


def test_the_control_frame_is_the_hosts_sample():
    rig = Rig()
    cfg = rig.params.config.feeds
    tables = FeedTables(rig.protocol, cfg)
    frame = rig.control_frame(enable_request=0, preset=3, fault_reset=1)
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [frame], 2.0, [])
    c: ControlSample = feeds.control.sample
    assert (c.enable_request, c.fault_reset, c.preset, c.mark) == (False, True, 3, 0)
    assert feeds.control.t == 2.0 and feeds.control.history == 0


def drained_vehicle_instant(rig):
    """The feeds after one vehicle instant of ``rig``'s protocol (sequence 3 at x 12.5 m, y -3.25 m,
    yaw 0.5 rad, 20 m/s, yaw rate 0.125 rad/s, turn signal 1) drained at t = 2 s, and the drain."""
    cfg = rig.params.config.feeds
    tables = FeedTables(rig.protocol, cfg)
    frames = rig.vehicle_frames(seq=3, x=12.5, y=-3.25, yaw=0.5, speed=20.0, yaw_rate=0.125, turn_signal=1)
    return drain(cfg, tables, initial_feeds(tables), frames, 2.0, [])


def test_the_vehicle_instant_holds_every_signal_of_its_parts():
    feeds, d = drained_vehicle_instant(Rig())
    v = feeds.vehicle.sample
    assert (v.x, v.y) == (pytest.approx(12.5), pytest.approx(-3.25))
    assert v.yaw == pytest.approx(0.5, abs=1e-3) and v.speed == pytest.approx(20.0, abs=0.01)
    assert v.yaw_rate == pytest.approx(0.125, abs=1e-3) and v.turn_signal == 1 and v.sequence == 3
    assert v.sideslip == 0.0  # not mapped
    assert feeds.vehicle.t == 2.0 and d.new_vehicle_sample
    assert all(p.t is None for p in feeds.vehicle.parts)  # used in the instant


def _reference(pair_window: float = 0.25):
    rig = Rig()
    base = rig.params.config.feeds
    cfg = FeedConfig(stale_after=base.stale_after, pair_window=pair_window, invalid_window=10, max_counter_step=1)
    return rig, cfg, FeedTables(rig.protocol, cfg)


def test_the_parts_of_an_instant_arrive_within_the_pair_window():
    """"Taken when every part carries the same, new sequence value and arrived within pair_window"."""
    rig, cfg, tables = _reference(pair_window=0.25)
    pose, motion = rig.vehicle_frames(seq=3)
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [pose], 2.0, [])
    on_edge, d = drain(cfg, tables, feeds, [motion], 2.25, [])  # exactly the window: one instant
    assert d.new_vehicle_sample and on_edge.vehicle.sample.sequence == 3 and on_edge.vehicle.t == 2.25
    late, d = drain(cfg, tables, feeds, [motion], 2.375, [])  # longer: not
    assert not d.new_vehicle_sample and late.vehicle.sample is None
    assert late.vehicle.parts[0].t == 2.0 and late.vehicle.parts[1].t == 2.375  # both kept for the next


def test_a_rejected_part_is_not_taken_into_the_instant():
    rig, cfg, tables = _reference()
    frames = rig.vehicle_frames(seq=3, corrupt={1: "crc"})
    events: list = []
    feeds, d = drain(cfg, tables, initial_feeds(tables), frames, 2.0, events)
    assert not d.new_vehicle_sample and feeds.vehicle.parts[1].t is None and feeds.vehicle.history == 0b01
    assert d.rejections == [("SIM_VehicleMotion", "CRC")]
    assert events == [("frame_rejected", {"message": "SIM_VehicleMotion", "reason": "CRC"})]
    feeds, d = drain(cfg, tables, feeds, rig.vehicle_frames(seq=3)[1:], 2.01, events)  # the part again, whole
    assert d.new_vehicle_sample and feeds.vehicle.history == 0b010 and len(events) == 1


def test_the_drain_counts_unknown_error_and_foreign_frames_and_keeps_every_feed_it_did_not_see():
    rig, cfg, tables = _reference()
    start = initial_feeds(tables)
    frames = [Frame(0x7FF, bytes(8), 8, False), Frame(0, bytes(8), 8, False, True), rig.command_frame(1.0),
              Frame(0x123, bytes(8), 8, False), Frame(rig.protocol.status.frame_id, bytes(8), 8, False)]
    feeds, d = drain(cfg, tables, start, frames, 2.0, [])
    assert (d.unknown, d.bus_error, d.foreign, d.rejected, d.new_vehicle_sample) == (2, True, True, 0, False)
    assert feeds.vehicle is start.vehicle and feeds.steering is start.steering and feeds.control is start.control
    assert Drained().rejections == [] and Drained().jumps == 0


def test_a_drain_that_saw_nothing_reports_nothing():
    d = Drained()
    assert (d.rejected, d.unknown, d.jumps, d.rejections) == (0, 0, 0, [])
    assert d.foreign is False and d.bus_error is False and d.new_vehicle_sample is False


def test_without_a_network_feed_configured_every_feed_comes_as_can_frames():
    from hgs_runtime.core.feeds import FEED_CONTROL, FEED_VEHICLE
    rig = Rig()
    plain = FeedConfig(stale_after=0.025, pair_window=0.017, invalid_window=10, max_counter_step=1)
    assert (plain.udp_vehicle, plain.udp_control, plain.control_resync, plain.steering_slack) == (
        False, False, math.inf, ())
    for cfg in (None, plain):
        tables = FeedTables(rig.protocol, cfg)
        feeds = sorted(r.feed for r in tables.routes.values())
        assert feeds.count(FEED_VEHICLE) == len(rig.protocol.vehicle) and feeds.count(FEED_CONTROL) == 1
        assert len(tables.routes) == len(rig.protocol.by_id()) and not tables.sideslip_mapped


def test_the_bad_frame_history_holds_the_last_invalid_window_frames():
    rig, cfg, tables = _reference()
    feeds = initial_feeds(tables)
    for k in range(12):
        feeds, _ = drain(cfg, tables, feeds, [rig.steering_frame(corrupt="crc")], 2.0 + k * P, [])
    assert feeds.steering.history == (1 << 10) - 1  # invalid_window 10: ten bits, all bad
    feeds, _ = drain(cfg, tables, feeds, [rig.steering_frame()], 2.2, [])
    assert feeds.steering.history == (1 << 10) - 2  # the newest in bit 0


def test_a_rejected_control_frame_is_counted_but_not_reported_one_by_one():
    """Control rejections count towards CONTROL_INVALID; they are not ``frame_rejected`` events."""
    rig, cfg, tables = _reference()
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [rig.control_frame(preset=2)], 2.0, [])
    events: list = []
    after, d = drain(cfg, tables, feeds, [rig.control_frame(corrupt="crc", preset=3)], 2.01, events)
    assert d.rejections == [("HGS_Control", "CRC")] and events == []
    assert after.control.sample is feeds.control.sample and after.control.t == 2.0 and after.control.history == 1


def test_a_vehicle_state_mapped_in_another_order_and_without_its_optional_signals():
    """The vehicle layout follows the mapping (here yaw and speed in the first message); a
    signal not mapped reads 0.0 (yaw rate, sideslip) or 0 (turn signal: off)."""
    rig = Rig(overrides=["protocol.signals.vehicle={yaw: SIM_VehicleMotion.Yaw, speed: SIM_VehicleMotion.Speed, "
                         "x: SIM_VehiclePose.PosX, y: SIM_VehiclePose.PosY}"])
    assert [m.logical for m in rig.protocol.vehicle] == [("yaw", "speed"), ("x", "y")]
    feeds, _ = drained_vehicle_instant(rig)
    v = feeds.vehicle.sample
    assert (v.x, v.y) == (pytest.approx(12.5), pytest.approx(-3.25))
    assert v.yaw == pytest.approx(0.5, abs=1e-3) and v.speed == pytest.approx(20.0, abs=0.01)
    assert (v.yaw_rate, v.sideslip, v.turn_signal, v.sequence) == (0.0, 0.0, 0, 3)


def test_a_control_datagrams_preset_0_is_a_choice_and_none_is_none():
    cfg, tables = _udp()
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [_control_frame(1, preset=0)], 2.0, [])
    assert feeds.control.sample.preset == 0
    feeds, _ = drain(cfg, tables, feeds, [_control_frame(2, preset=None)], 2.01, [])
    assert feeds.control.sample.preset is None


def test_sequence_number_0_is_a_number_like_any_other():
    d = Drained()
    reason, track = track_sequence(OK, 0, CounterTrack(), 1.0, 0.025, d)
    assert reason is OK and track.last == 0
    assert track_sequence(OK, 0, track, 1.01, 0.025, d)[0] is REPEATED
    reason, after = track_sequence(OK, 1, track, 1.01, 0.025, d)
    assert reason is OK and after.last == 1 and d.jumps == 0


def test_every_jump_of_a_drain_is_counted():
    cfg, tables = _udp()
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [_vehicle_frame(1), _control_frame(1)], 2.0, [])
    _, d = drain(cfg, tables, feeds, [_vehicle_frame(3), _vehicle_frame(6), _control_frame(5)], 2.01, [])
    assert d.jumps == 3 and d.rejected == 0


def test_a_valid_frame_after_a_rejected_one_shifts_a_clean_bit_into_the_history():
    cfg, tables = _udp()
    feeds, _ = drain(cfg, tables, initial_feeds(tables), [_control_frame(1)], 2.0, [])
    feeds, _ = drain(cfg, tables, feeds, [_control_frame(1), _control_frame(2)], 2.01, [])
    assert feeds.control.history == 0b10
    rig, cfg, tables = _honda()
    feeds, _ = drain(cfg, tables, initial_feeds(tables),
                     [_part_frame(rig, 0, [1.0, 0], 1), _part_frame(rig, 1, [0.25, 0.0], 1),
                      _part_frame(rig, 1, [0.25, 0.0], 1), _part_frame(rig, 1, [0.25, 0.0], 2)], 2.0, [])
    assert feeds.steering_parts[1].history == 0b010 and feeds.steering_parts[0].history == 0


def test_each_route_is_named_by_its_message():
    rig = Rig()
    tables = FeedTables(rig.protocol, None)
    assert sorted(r.name for r in tables.routes.values()) == sorted(m.name for m in rig.protocol.by_id().values())


# -- the feeds through the step: a frozen sequence, the id type, foreign frames ----------------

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
