"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The drain: frames → feed samples.

The first phase of the step. Each cycle's received frames are routed by id to the feed
they belong to (steering unit, vehicle state, experiment-host control), judged (DLC,
CRC, range by the message's codec; the rolling counter here) and the newest valid
sample of each feed is kept. Rules, each written once below:

* **Routing**: a frame whose id (with its id type) is not mapped is *unknown* and
  counted; an error frame is a bus error; a frame with the runtime's own command id is
  a *foreign* controller's; another runtime's status frame is ignored.
* **Counter** (:func:`track_counter`): a readable frame is judged against the last
  readable one of its stream, allowing one more step for every unreadable frame in
  between; a repeated counter (a frozen sender) is rejected; after a gap longer than the
  staleness limit the stream resynchronises. The control stream never goes stale.
* **Bad-frame history**: per feed, a bit per judged frame (1 = rejected) over the last
  ``invalid_window`` frames; the watchdog counts it. A rejection after a clean history
  is reported as a ``frame_rejected`` event (steering and vehicle feeds).
* **Steering messages**: the steering signals may come in several messages (a profile's
  torque in one, angle in another); each is judged on its own (counter, history, its own
  staleness limit: ``stale_after`` plus its ``steering_slack`` for a message slower than the
  loop), and the steering sample is made of every message's newest valid values once each has
  sent one. The combined feed's time is the oldest message's, less its slack, so the
  watchdog's one staleness rule holds every message to its own limit.
* **Vehicle instant**: the vehicle state may span several messages; it is taken when
  every part carries the same, new sequence value and arrived within ``pair_window``
  (a simulator repeating the same frames is not fresh: it goes stale). It is combined
  as soon as an instant is complete, so a drain that ends between the parts of the next
  instant still yields the complete one it holds.
* **Network feed** (``vehicle_feed: udp``, ``udp.control_port``): a datagram reaches the
  drain as a frame on a reserved identifier (:mod:`hgs_runtime.protocol.datagrams`), judged by its
  record's checks (size, magic, version, CRC-32, finite values, range) and by its 32-bit
  sequence number (:func:`track_sequence`): a repeated or older number is rejected, a
  jump is accepted and counted; after a silence longer than the resynchronisation gap
  (the staleness limit; the control timeout for control) any number is taken, and so is a
  consistent stream that restarted below the newest accepted number: ``RESYNC_RUN`` older
  datagrams in a row, each 1 to ``RESYNC_STEP`` ahead of the one before, with no accepted
  one between them (a sender restarted, or one far-ahead number was taken; two interleaved
  senders never resynchronise, since the accepted one breaks the other's run). The
  CAN messages of a feed taken over by the network are not routed (counted unknown).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Final

from .frames import frame_fields, frame_key
from ..protocol import MessageCodec, Protocol, RejectReason
from ..protocol.datagrams import CONTROL_NAME, UDP_CONTROL_ID, UDP_VEHICLE_ID, VEHICLE_NAME, check_control, check_vehicle

OK: Final = RejectReason.NONE
R_REPEATED: Final = RejectReason.REPEATED
R_COUNTER: Final = RejectReason.COUNTER
R_REVERSED: Final = RejectReason.REVERSED
SEQUENCE_MODULUS: Final = 1 << 32
RESYNC_RUN: Final = 8  # older datagrams in a row that make a consistent stream (67 ms at 120 Hz)
RESYNC_STEP: Final = 16  # the largest step within such a run
INF: Final = math.inf
NAN: Final = math.nan

# the feed a mapped message belongs to (its protocol group)
FEED_STEERING: Final = 0
FEED_VEHICLE: Final = 1
FEED_COMMAND: Final = 2  # the runtime's own command id, received: a foreign controller
FEED_STATUS: Final = 3
FEED_CONTROL: Final = 4
FEED_UDP_VEHICLE: Final = 5  # the vehicle-state datagram (protocol.datagrams)
FEED_UDP_CONTROL: Final = 6  # the control datagram
FEED_OF_GROUP: Final = {"steering": FEED_STEERING, "vehicle": FEED_VEHICLE, "command": FEED_COMMAND,
                        "status": FEED_STATUS, "control": FEED_CONTROL}


# ---------------------------------------------------------------------------
# configuration and tables


class FeedConfig:
    """The drain's tunables (from the config's watchdog section and the rate)."""

    def __init__(self, *, stale_after: float, pair_window: float, invalid_window: int,
                 max_counter_step: int, steering_slack: tuple = (), udp_vehicle: bool = False,
                 udp_control: bool = False, control_resync: float = INF) -> None:
        self.stale_after: Final = stale_after  # s; also the counter's resynchronisation gap
        self.pair_window: Final = pair_window  # s; the parts of one vehicle instant arrive within this
        self.history_mask: Final = (1 << invalid_window) - 1
        self.max_counter_step: Final = max_counter_step
        self.udp_vehicle: Final = udp_vehicle  # the vehicle state comes as datagrams, not CAN frames
        self.udp_control: Final = udp_control  # the host's control likewise
        self.control_resync: Final = control_resync  # s; the control datagrams' resynchronisation gap
        self.steering_slack: Final = steering_slack  # s per steering message beyond stale_after (several only)


class Route:
    """Where a mapped message's frames go, and how they are judged."""

    def __init__(self, *, name: str, feed: int, check: Callable[..., tuple], part: int = -1,
                 modulus: int = -1) -> None:
        self.name: Final = name  # the message name, for events
        self.feed: Final = feed  # FEED_*
        self.part: Final = part  # index among the vehicle messages (-1: not a vehicle message)
        self.check: Final = check  # the codec's check: (reason, values, counter, sequence)
        self.modulus: Final = modulus  # counter modulus; -1: the message has no counter


class SteeringLayout:
    """Where each steering signal sits in the steering message's values (-1: not mapped)."""

    def __init__(self, logical: tuple[str, ...]) -> None:
        self.driver_torque: Final = _index(logical, "driver_torque")
        self.wheel_angle: Final = _index(logical, "wheel_angle")
        self.wheel_rate: Final = _index(logical, "wheel_rate")
        self.motor_torque: Final = _index(logical, "motor_torque")
        self.unit_state: Final = _index(logical, "unit_state")


class ControlLayout:
    """Where each control signal sits in the control message's values (-1: not mapped)."""

    def __init__(self, logical: tuple[str, ...]) -> None:
        self.enable_request: Final = _index(logical, "enable_request")
        self.preset: Final = _index(logical, "preset")
        self.fault_reset: Final = _index(logical, "fault_reset")


def _index(logical: tuple[str, ...], name: str) -> int:
    return logical.index(name) if name in logical else -1


class FeedTables:
    """What the drain derives from the protocol and the feeds' sources: routes by frame key
    and sample layouts."""

    def __init__(self, protocol: Protocol, cfg: FeedConfig | None = None) -> None:
        udp_vehicle = cfg is not None and cfg.udp_vehicle
        udp_control = cfg is not None and cfg.udp_control
        steering = protocol.steering_parts or (protocol.steering,)
        part_of = {m.name: i for i, m in enumerate(protocol.vehicle)}
        part_of.update({m.name: i for i, m in enumerate(steering)})
        routes: dict[int, Route] = {}
        for codec in protocol.by_id().values():
            if (udp_vehicle and codec.group == "vehicle") or (udp_control and codec.group == "control"):
                continue  # that feed comes over the network
            routes[frame_key(codec.frame_id, codec.is_extended)] = Route(
                name=codec.name, feed=FEED_OF_GROUP[codec.group], part=part_of.get(codec.name, -1),
                check=codec.check, modulus=codec.modulus if codec.counter is not None else -1)
        if udp_vehicle:
            routes[frame_key(UDP_VEHICLE_ID, True)] = Route(name=VEHICLE_NAME, feed=FEED_UDP_VEHICLE,
                                                            check=check_vehicle)  # no part, no counter
        if udp_control:
            routes[frame_key(UDP_CONTROL_ID, True)] = Route(name=CONTROL_NAME, feed=FEED_UDP_CONTROL,
                                                            check=check_control)
        self.routes: Final = routes
        names: tuple[str, ...] = ()
        for m in steering:
            names += m.logical
        self.steering: Final = SteeringLayout(names)  # over the steering messages' values, concatenated
        self.steering_parts: Final = len(steering)
        self.control: Final = ControlLayout(protocol.control.logical if protocol.control is not None else ())
        self.vehicle: Final = VehicleLayout(protocol.vehicle)
        self.vehicle_parts: Final = len(protocol.vehicle)
        self.sideslip_mapped: Final = udp_vehicle or self.vehicle.sideslip >= 0


class VehicleLayout:
    """Where each vehicle signal sits in the vehicle messages' values, concatenated in
    message order (-1: not mapped; such a value reads 0.0)."""

    def __init__(self, parts: tuple[MessageCodec, ...] | list[MessageCodec]) -> None:
        names: tuple[str, ...] = ()
        for m in parts:
            names += m.logical
        self.x: Final = _index(names, "x")
        self.y: Final = _index(names, "y")
        self.yaw: Final = _index(names, "yaw")
        self.speed: Final = _index(names, "speed")
        self.yaw_rate: Final = _index(names, "yaw_rate")
        self.sideslip: Final = _index(names, "sideslip")
        self.turn_signal: Final = _index(names, "turn_signal")


# ---------------------------------------------------------------------------
# samples and state


class SteeringSample:
    """The steering unit's newest valid values, SI (NaN / -1: not mapped)."""

    def __init__(self, *, driver_torque: float, wheel_angle: float, wheel_rate: float, motor_torque: float,
                 unit_state: int) -> None:
        self.driver_torque: Final = driver_torque  # N·m, + steers left
        self.wheel_angle: Final = wheel_angle  # rad, + left
        self.wheel_rate: Final = wheel_rate  # rad/s
        self.motor_torque: Final = motor_torque  # N·m
        self.unit_state: Final = unit_state  # the unit's state value (-1: not mapped)


class VehicleSample:
    """One complete vehicle-state instant from the simulator, SI (0.0: not mapped)."""

    def __init__(self, *, x: float, y: float, yaw: float, speed: float, yaw_rate: float, sideslip: float,
                 turn_signal: int, sequence: int) -> None:
        self.x: Final = x  # m
        self.y: Final = y  # m, + left
        self.yaw: Final = yaw  # rad, + left
        self.speed: Final = speed  # m/s
        self.yaw_rate: Final = yaw_rate  # rad/s
        self.sideslip: Final = sideslip  # rad
        self.turn_signal: Final = turn_signal  # the simulator's turn-signal state (0: off)
        self.sequence: Final = sequence  # the parts' common sequence value (-1: none)


class ControlSample:
    """The experiment host's newest valid request (None: not mapped)."""

    def __init__(self, *, enable_request: bool | None, fault_reset: bool | None, preset: int | None,
                 mark: int = 0) -> None:
        self.enable_request: Final = enable_request
        self.fault_reset: Final = fault_reset
        self.preset: Final = preset  # index into the config's control.presets
        self.mark: Final = mark  # the host's trial mark (control datagrams; 0: none)


class CounterTrack:
    """A stream's counter tracking: the last readable counter (-1: none yet), the frames
    unreadable since, and when a frame of the stream was last seen (None: never)."""

    def __init__(self, *, last: int = -1, lost: int = 0, seen: float | None = None, run: int = 0,
                 run_last: int = -1) -> None:
        self.last: Final = last
        self.lost: Final = lost
        self.seen: Final = seen
        self.run: Final = run  # a sequence stream's older datagrams in a row, consistent among themselves
        self.run_last: Final = run_last  # the newest of them (-1: no run)


class Feed:
    """One feed's state: its newest valid sample, when it came, its counter and history."""

    def __init__(self, *, sample: Any = None, t: float | None = None, track: CounterTrack = CounterTrack(),
                 history: int = 0) -> None:
        self.sample: Final = sample  # SteeringSample / ControlSample, None before the first
        self.t: Final = t  # s, when the sample was taken
        self.track: Final = track
        self.history: Final = history  # bad-frame bits, newest in bit 0


class VehiclePart:
    """One vehicle message's newest valid values (``t`` None once used in an instant)."""

    def __init__(self, *, sequence: int = -1, values: tuple = (), t: float | None = None) -> None:
        self.sequence: Final = sequence
        self.values: Final = values
        self.t: Final = t


class VehicleFeed:
    """The vehicle feed: its newest complete instant and the parts of the next one."""

    def __init__(self, *, parts: tuple, tracks: tuple, sample: VehicleSample | None = None,
                 t: float | None = None, history: int = 0, stream: CounterTrack = CounterTrack()) -> None:
        self.parts: Final = parts  # one VehiclePart per vehicle message
        self.tracks: Final = tracks  # one CounterTrack per vehicle message
        self.sample: Final = sample
        self.t: Final = t  # s, when the last instant was complete
        self.history: Final = history
        self.stream: Final = stream  # the datagrams' sequence tracking (network feed)


class Feeds:
    """The drain's state: the three input feeds (and, with several steering messages, one
    feed per message: ``steering`` is then their combination)."""

    def __init__(self, *, steering: Feed, vehicle: VehicleFeed, control: Feed, steering_parts: tuple = ()) -> None:
        self.steering: Final = steering
        self.vehicle: Final = vehicle
        self.control: Final = control
        self.steering_parts: Final = steering_parts  # Feed per steering message (sample: its values), or ()


def initial_feeds(tables: FeedTables) -> Feeds:
    n = tables.vehicle_parts
    m = tables.steering_parts
    return Feeds(steering=Feed(), control=Feed(),
                 vehicle=VehicleFeed(parts=tuple([VehiclePart() for _ in range(n)]),
                                     tracks=tuple([CounterTrack() for _ in range(n)])),
                 steering_parts=tuple([Feed() for _ in range(m)]) if m > 1 else ())


class Drained:
    """What one drain saw besides the samples (counts of this cycle)."""

    def __init__(self) -> None:
        self.rejected = 0  # mapped input frames that failed a check
        self.unknown = 0  # frames of ids that are not mapped
        self.foreign = False  # a frame with the runtime's own command id
        self.bus_error = False  # an error frame
        self.new_vehicle_sample = False
        self.rejections: list = []  # (message, reason name) of each rejected frame or datagram
        self.jumps = 0  # datagram sequence numbers that skipped ahead (accepted)


# ---------------------------------------------------------------------------
# the rules


def counter_step_ok(previous: int, current: int, modulus: int, max_step: int) -> RejectReason:
    """Judge a rolling counter against the previous accepted value (-1: none yet)."""
    if previous < 0 or modulus == 0:
        return OK
    step = (current - previous) % modulus
    if step == 0:
        return R_REPEATED
    if step > max_step:
        return R_COUNTER
    return OK


def track_counter(reason: RejectReason, counter: int, track: CounterTrack, t: float, resync_after: float,
                  modulus: int, max_step: int) -> tuple[RejectReason, CounterTrack]:
    """Judge a frame's rolling counter (``counter`` -1: the frame was unreadable) and
    update its stream's tracking (see the module text)."""
    if counter < 0:  # unreadable: its counter is unknown
        return reason, CounterTrack(last=track.last, lost=track.lost + 1, seen=track.seen)
    seen = track.seen
    if reason is OK and track.last >= 0 and seen is not None and t - seen <= resync_after:
        reason = counter_step_ok(track.last, counter, modulus, max_step + track.lost)
    return reason, CounterTrack(last=counter, lost=0, seen=t)


def sequence_step(previous: int, current: int) -> tuple[RejectReason, bool]:
    """Judge a 32-bit sequence number against the newest accepted one: the reason, and
    whether it skipped ahead (a jump: accepted, counted). Half the number space ahead
    counts as ahead, the other half as older (reversed)."""
    step = (current - previous) % SEQUENCE_MODULUS
    if step == 0:
        return R_REPEATED, False
    if step >= SEQUENCE_MODULUS // 2:
        return R_REVERSED, False
    return OK, step > 1


def track_sequence(reason: RejectReason, sequence: int, track: CounterTrack, t: float, resync_after: float,
                   drained: Drained) -> tuple[RejectReason, CounterTrack]:
    """Judge a datagram's sequence number (``sequence`` -1: the record failed its checks,
    its number is not trusted) and update the stream's tracking: ``last`` the newest
    accepted number, ``seen`` when a readable datagram last came (a frozen sender keeps
    it fresh, so it never resynchronises)."""
    if sequence < 0:
        return reason, track
    seen = track.seen
    if reason is OK and track.last >= 0 and seen is not None and t - seen <= resync_after:
        reason, jump = sequence_step(track.last, sequence)
        if reason is R_REVERSED:
            return older_sequence(sequence, track, t, drained)
        if jump:
            drained.jumps += 1
    if reason is OK:
        return reason, CounterTrack(last=sequence, lost=0, seen=t)
    return reason, CounterTrack(last=track.last, lost=0, seen=t)


def older_sequence(sequence: int, track: CounterTrack, t: float,
                   drained: Drained) -> tuple[RejectReason, CounterTrack]:
    """A datagram older than the newest accepted one: rejected, unless it makes the run of such
    datagrams ``RESYNC_RUN`` long, each 1 to ``RESYNC_STEP`` ahead of the one before (the
    stream restarted: it is taken, as a jump)."""
    step = (sequence - track.run_last) % SEQUENCE_MODULUS
    run = track.run + 1 if track.run_last >= 0 and 1 <= step <= RESYNC_STEP else 1
    if run >= RESYNC_RUN:
        drained.jumps += 1
        return OK, CounterTrack(last=sequence, lost=0, seen=t)
    return R_REVERSED, CounterTrack(last=track.last, lost=0, seen=t, run=run, run_last=sequence)


def _history(history: int, ok: bool, mask: int) -> int:
    return ((history << 1) | (0 if ok else 1)) & mask


def _steering_value(values: tuple, index: int) -> float:
    """A steering signal's value (NaN: not mapped, index -1)."""
    return float(values[index]) if index >= 0 else NAN


def _vehicle_value(values: tuple, index: int) -> float:
    """A vehicle signal's value (0.0: not mapped, index -1)."""
    return float(values[index]) if index >= 0 else 0.0


def _state_value(values: tuple, index: int, absent: int) -> int:
    """A state signal's value (``absent``: not mapped, index -1)."""
    return int(values[index]) if index >= 0 else absent


def _steering_sample(layout: SteeringLayout, values: tuple) -> SteeringSample:
    i = layout
    return SteeringSample(
        driver_torque=_steering_value(values, i.driver_torque), wheel_angle=_steering_value(values, i.wheel_angle),
        wheel_rate=_steering_value(values, i.wheel_rate), motor_torque=_steering_value(values, i.motor_torque),
        unit_state=_state_value(values, i.unit_state, -1))


def _control_sample(layout: ControlLayout, values: tuple) -> ControlSample:
    i = layout
    return ControlSample(enable_request=bool(values[i.enable_request]) if i.enable_request >= 0 else None,
                         fault_reset=bool(values[i.fault_reset]) if i.fault_reset >= 0 else None,
                         preset=int(values[i.preset]) if i.preset >= 0 else None)


def _judge(cfg: FeedConfig, feed: Feed, route: Route, judged: tuple, t: float,
           resync_after: float) -> tuple[RejectReason, CounterTrack, int]:
    """A steering or control frame judged: its reason, the stream's counter track and the
    feed's bad-frame history after it."""
    reason: RejectReason = judged[0]
    track = feed.track
    if route.modulus >= 0:
        reason, track = track_counter(reason, judged[2], track, t, resync_after, route.modulus,
                                      cfg.max_counter_step)
    return reason, track, _history(feed.history, reason is OK, cfg.history_mask)


def _complete_instant(parts: list, t: float, window: float) -> bool:
    """Every part of one instant: the same sequence, each unused and received within ``window``."""
    first: VehiclePart = parts[0]
    for p in parts:
        part: VehiclePart = p
        part_t = part.t
        if part.sequence != first.sequence or part_t is None or t - part_t > window:
            return False
    return True


def _combine(layout: VehicleLayout, parts: list) -> VehicleSample:
    values: tuple = ()
    for p in parts:
        part: VehiclePart = p
        values += part.values
    i = layout
    first: VehiclePart = parts[0]
    return VehicleSample(
        x=_vehicle_value(values, i.x), y=_vehicle_value(values, i.y), yaw=_vehicle_value(values, i.yaw),
        speed=_vehicle_value(values, i.speed), yaw_rate=_vehicle_value(values, i.yaw_rate),
        sideslip=_vehicle_value(values, i.sideslip), turn_signal=_state_value(values, i.turn_signal, 0),
        sequence=first.sequence)


class _VehicleWork:
    """The vehicle feed while one drain takes its frames in: a working copy (the drain's input
    state is never changed), made into a :class:`VehicleFeed` once at the drain's end."""

    def __init__(self, feed: VehicleFeed) -> None:
        self.parts: list = list(feed.parts)
        self.tracks: list = list(feed.tracks)
        self.sample = feed.sample
        self.t = feed.t
        self.history = feed.history
        self.stream = feed.stream

    def feed(self) -> VehicleFeed:
        return VehicleFeed(parts=tuple(self.parts), tracks=tuple(self.tracks), sample=self.sample, t=self.t,
                           history=self.history, stream=self.stream)


def _take_vehicle(cfg: FeedConfig, tables: FeedTables, work: _VehicleWork, route: Route, judged: tuple,
                  t: float, drained: Drained) -> RejectReason:
    """A vehicle-state frame judged and taken into the working copy: its reason."""
    reason: RejectReason = judged[0]
    i = route.part
    if route.modulus >= 0:
        reason, work.tracks[i] = track_counter(reason, judged[2], work.tracks[i], t, cfg.stale_after,
                                               route.modulus, cfg.max_counter_step)
    work.history = _history(work.history, reason is OK, cfg.history_mask)
    if reason is not OK:
        return reason
    parts = work.parts
    parts[i] = VehiclePart(sequence=judged[3], values=judged[1], t=t)
    if _complete_instant(parts, t, cfg.pair_window):
        first: VehiclePart = parts[0]
        sample = work.sample
        if first.sequence < 0 or sample is None or first.sequence != sample.sequence:
            work.sample, work.t = _combine(tables.vehicle, parts), t
            drained.new_vehicle_sample = True
            work.parts = [_used(p) for p in parts]
    return reason


def _take_datagram(cfg: FeedConfig, work: _VehicleWork, judged: tuple, t: float, drained: Drained) -> RejectReason:
    """A vehicle-state datagram judged and taken into the working copy: its reason."""
    reason, work.stream = track_sequence(judged[0], judged[3], work.stream, t, cfg.stale_after, drained)
    work.history = _history(work.history, reason is OK, cfg.history_mask)
    if reason is OK:
        v: tuple = judged[1]
        work.sample = VehicleSample(x=v[0], y=v[1], yaw=v[2], speed=v[3], yaw_rate=v[4], sideslip=v[5],
                                    turn_signal=v[6], sequence=judged[3])
        work.t = t
        drained.new_vehicle_sample = True
    return reason


def _take_control_datagram(cfg: FeedConfig, control: Feed, judged: tuple, t: float, drained: Drained,
                           events: list) -> tuple[RejectReason, Feed]:
    """A control datagram judged: its reason and the control feed after it (a new trial
    mark is a ``trial_mark`` event)."""
    reason, track = track_sequence(judged[0], judged[3], control.track, t, cfg.control_resync, drained)
    history = _history(control.history, reason is OK, cfg.history_mask)
    if reason is not OK:
        return reason, Feed(sample=control.sample, t=control.t, track=track, history=history)
    v: tuple = judged[1]
    mark: int = v[3]
    before = control.sample
    if mark != 0 and (before is None or before.mark != mark):
        events.append(("trial_mark", {"mark": mark}))
    sample = ControlSample(enable_request=v[0], fault_reset=v[1], preset=v[2] if v[2] >= 0 else None, mark=mark)
    return reason, Feed(sample=sample, t=t, track=track, history=history)


def _rejected(drained: Drained, message: str, reason: RejectReason) -> None:
    """The one counting rule of a rejection: counted, and named by its message and reason."""
    drained.rejected += 1
    drained.rejections.append((message, reason.name))


def _used(part: VehiclePart) -> VehiclePart:
    return VehiclePart(sequence=part.sequence, values=part.values, t=None)


def _take_steering_part(cfg: FeedConfig, parts: list, route: Route, judged: tuple, t: float) -> RejectReason:
    """A frame of one of several steering messages judged and taken into ``parts``: its reason."""
    i = route.part
    part: Feed = parts[i]
    slack: float = cfg.steering_slack[i] if i < len(cfg.steering_slack) else 0.0
    reason, track, history = _judge(cfg, part, route, judged, t, cfg.stale_after + slack)
    if reason is OK:
        parts[i] = Feed(sample=judged[1], t=t, track=track, history=history)
    else:
        parts[i] = Feed(sample=part.sample, t=part.t, track=track, history=history)
    return reason


def _combined_steering(cfg: FeedConfig, layout: SteeringLayout, parts: list) -> Feed:
    """The steering feed of several messages: the sample of every message's newest values
    (None until each has sent one), dated by the oldest, less its slack (see the module text)."""
    values: tuple = ()
    oldest = INF
    for i in range(len(parts)):
        part: Feed = parts[i]
        pt = part.t
        if pt is None or part.sample is None:
            return Feed()
        slack: float = cfg.steering_slack[i] if i < len(cfg.steering_slack) else 0.0
        oldest = min(oldest, pt + slack)
        values += part.sample
    return Feed(sample=_steering_sample(layout, values), t=oldest)


def _take_steering(cfg: FeedConfig, tables: FeedTables, steering: Feed, route: Route, judged: tuple,
                   t: float) -> tuple[RejectReason, Feed]:
    """A frame of the one steering message judged: its reason and the steering feed after it."""
    reason, track, history = _judge(cfg, steering, route, judged, t, cfg.stale_after)
    if reason is OK:
        return reason, Feed(sample=_steering_sample(tables.steering, judged[1]), t=t, track=track, history=history)
    return reason, Feed(sample=steering.sample, t=steering.t, track=track, history=history)


def _take_control(cfg: FeedConfig, tables: FeedTables, control: Feed, route: Route, judged: tuple,
                  t: float) -> tuple[RejectReason, Feed]:
    """A control frame judged: its reason and the control feed after it."""
    reason, track, history = _judge(cfg, control, route, judged, t, INF)  # the host's stream never goes stale
    if reason is OK:
        return reason, Feed(sample=_control_sample(tables.control, judged[1]), t=t, track=track, history=history)
    return reason, Feed(sample=control.sample, t=control.t, track=track, history=history)


def _feeds_after(cfg: FeedConfig, tables: FeedTables, feeds: Feeds, steering: Feed, parts: list | None,
                 vehicle: _VehicleWork | None, control: Feed) -> Feeds:
    """The feeds after a drain (``parts``, ``vehicle``: None when no frame of theirs came)."""
    vehicle_feed = vehicle.feed() if vehicle is not None else feeds.vehicle
    if parts is not None:
        return Feeds(steering=_combined_steering(cfg, tables.steering, parts), control=control, vehicle=vehicle_feed,
                     steering_parts=tuple(parts))
    return Feeds(steering=steering, vehicle=vehicle_feed, control=control, steering_parts=feeds.steering_parts)


def drain(cfg: FeedConfig, tables: FeedTables, feeds: Feeds, frames: Any, t: float,
          events: list) -> tuple[Feeds, Drained]:
    """Take a cycle's received frames (oldest first) into the feeds."""
    steering, control = feeds.steering, feeds.control
    vehicle: _VehicleWork | None = None  # made on the first vehicle frame
    parts: list | None = None  # the steering messages' feeds, when there are several (made on the first)
    drained = Drained()
    routes = tables.routes
    for f in frames:
        fid, data, dlc, ext, err = frame_fields(f)
        if err:
            drained.bus_error = True
            continue
        route = routes.get(frame_key(fid, ext))
        if route is None:
            drained.unknown += 1
            continue
        feed = route.feed
        if feed == FEED_COMMAND:
            drained.foreign = True
            continue
        if feed == FEED_STATUS:
            continue  # another runtime's status frame: its command frames are what matter
        judged = route.check(data, dlc)
        if feed == FEED_STEERING and tables.steering_parts > 1:
            if parts is None:
                parts = list(feeds.steering_parts)
            part: Feed = parts[route.part]
            clean = part.history == 0
            reason = _take_steering_part(cfg, parts, route, judged, t)
        elif feed == FEED_STEERING:
            clean = steering.history == 0
            reason, steering = _take_steering(cfg, tables, steering, route, judged, t)
        elif feed == FEED_VEHICLE:
            if vehicle is None:
                vehicle = _VehicleWork(feeds.vehicle)
            clean = vehicle.history == 0
            reason = _take_vehicle(cfg, tables, vehicle, route, judged, t, drained)
        elif feed == FEED_UDP_VEHICLE:
            if vehicle is None:
                vehicle = _VehicleWork(feeds.vehicle)
            clean = vehicle.history == 0
            reason = _take_datagram(cfg, vehicle, judged, t, drained)
        elif feed == FEED_UDP_CONTROL:
            clean = False
            reason, control = _take_control_datagram(cfg, control, judged, t, drained, events)
        else:
            clean = False  # (control rejections are not reported one by one)
            reason, control = _take_control(cfg, tables, control, route, judged, t)
        if reason is not OK:
            _rejected(drained, route.name, reason)
            if clean:
                events.append(("frame_rejected", {"message": route.name, "reason": reason.name}))
    return _feeds_after(cfg, tables, feeds, steering, parts, vehicle, control), drained
