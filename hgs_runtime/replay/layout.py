"""What the replay needs to know about the runtime's frames and timing, read from the
step's parameters in one place (:func:`layout_of`).

The replay steps with the parameters as they are (``step(params, ...)``,
``initial_state(params)``); besides that it reads, all of it here:

* ``params.period`` and ``params.config.status_every``;
* ``params.tables.command.torque_i`` (where the torque is in the command's values) and
  ``params.tables.feeds.routes`` (the feed of each mapped frame key);
* ``params.protocol``: the command and status codecs (id, ``check``, the status message's
  length, logical signal names and the bit fields of its counts), the further command
  messages (``command_extra``: name, id) and the steering and vehicle messages (name, id,
  id type).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from ..core.feeds import FEED_CONTROL, FEED_STEERING, FEED_UDP_CONTROL, FEED_UDP_VEHICLE, FEED_VEHICLE
from ..core.frames import frame_key
from ..protocol.datagrams import UDP_VEHICLE_ID, VEHICLE_NAME

STEP_INPUT_FEEDS = (FEED_STEERING, FEED_VEHICLE, FEED_CONTROL, FEED_UDP_VEHICLE, FEED_UDP_CONTROL)


@dataclass(frozen=True)
class BitField:
    """Where a cumulative count sits in the status payload (as the payload integer)."""

    shift: int
    mask: int
    big_endian: bool


@dataclass(frozen=True)
class ReplayLayout:
    period: float  # s
    status_every: int  # cycles between status frames
    command_id: int
    command_name: str
    command_check: Callable[..., tuple]  # (payload, dlc) -> (reason, values, counter, sequence)
    command_torque: int  # index of the torque request in the command's values
    status_id: int  # -1: no status message
    status_check: Callable[..., tuple] | None
    status_length: int  # bytes
    state_index: int  # index in the status values (-1: not mapped)
    missed_index: int
    late_index: int
    missed_field: BitField | None  # the status counts as bit fields (for reading them with numpy)
    late_field: BitField | None
    inputs: tuple[tuple[str, int, bool], ...]  # (name, frame id, extended) of the steering and vehicle messages
    mapped: dict[int, bool]  # frame key (frames.frame_key) of every mapped message -> an input of the step
    # the further command messages (protocol.command_extra), sent after the command in their order
    extra_ids: tuple[int, ...] = ()
    extra_names: tuple[str, ...] = ()

    def is_mapped(self, frame_id: int, extended: bool) -> bool:
        return frame_key(frame_id, extended) in self.mapped

    def is_input(self, frame_id: int, extended: bool) -> bool:
        """A steering, vehicle or control frame (what the step reads)."""
        return self.mapped.get(frame_key(frame_id, extended), False)


def layout_of(params: Any) -> ReplayLayout:
    """The replay's view of ``params`` (a ``step.StepParams``)."""
    proto = params.protocol
    cmd = proto.command
    st = proto.status
    return ReplayLayout(
        period=params.period,
        status_every=params.config.status_every,
        command_id=cmd.frame_id,
        command_name=cmd.name,
        command_check=cmd.check,
        command_torque=params.tables.command.torque_i,
        status_id=st.frame_id if st is not None else -1,
        status_check=st.check if st is not None else None,
        status_length=st.length if st is not None else 0,
        state_index=_index(st, "state"),
        missed_index=_index(st, "missed_cycles"),
        late_index=_index(st, "late_cycles"),
        missed_field=_bit_field(st, "missed_cycles"),
        late_field=_bit_field(st, "late_cycles"),
        inputs=(*((m.name, m.frame_id, m.is_extended) for m in (proto.steering_parts or (proto.steering,))),
                *_vehicle_inputs(params)),
        mapped={key: route.feed in STEP_INPUT_FEEDS for key, route in params.tables.feeds.routes.items()},
        extra_ids=tuple(c.frame_id for c in proto.command_extra),
        extra_names=tuple(c.name for c in proto.command_extra),
    )


def _vehicle_inputs(params: Any) -> tuple[tuple[str, int, bool], ...]:
    """The vehicle messages, or the network feed's vehicle record (``vehicle_feed: udp``)."""
    if params.config.feeds.udp_vehicle:
        return ((VEHICLE_NAME, UDP_VEHICLE_ID, True),)
    return tuple((m.name, m.frame_id, m.is_extended) for m in params.protocol.vehicle)


def _index(codec, logical: str) -> int:
    return codec.logical.index(logical) if codec is not None and logical in codec.logical else -1


def _bit_field(codec, logical: str) -> BitField | None:
    i = _index(codec, logical)
    if i < 0:
        return None
    f = codec.fields[i]
    return BitField(f.shift, f.mask, f.big_endian)
