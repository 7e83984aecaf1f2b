"""The config's logical signals mapped onto a DBC: checked, then compiled into message codecs.

The frame layout lives in the DBC only. The config maps each *logical* signal the
runtime needs (``driver_torque``, ``x``, ``torque_request`` …, see :mod:`.schema`) to a
``Message.Signal`` of the DBC, and names per message an optional rolling counter, an
optional CRC and (for the vehicle state, which may span several frames) a sequence
signal. :func:`build_protocol` checks that mapping against the DBC (names, units, one
message per group) and compiles every mapped message into a :class:`MessageCodec`.

Besides one signal per logical value, a mapping may state (what :mod:`.profiled` then decodes
and encodes around the generated codec):

* ``{sum_of: [Msg.A, Msg.B, ...]}`` — an incoming logical value read as the sum of the SI values
  of several fields of one message (Chrysler's ``STEERING_ANGLE`` + ``STEERING_ANGLE_HP``);
  refused for the signals the runtime sends (command, status);
* ``{fault_if_any: {Msg.Sig: RAW or [RAW, ...], ...}, ready_if_all: {...}}`` — the steering
  ``unit_state`` from several signals of one message: the first fault state when any fault
  signal is at one of its values, else the first ready state when every ready signal is at one
  of its values, else a not-ready state (the smallest value >= 0 neither ready nor fault), so
  the core still sees one unit state (:data:`COMBINED_STATES`);
* under ``messages``, ``constants: {SIG: {disabled: RAW, enabled: RAW}}`` — a field written by
  the enable of its own frame (Hyundai CAN FD's ``LKA_SysIndReq``), in a message that carries
  the command's ``enable``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from .codegen import Check, Encode, generate_codec
from .errors import ProtocolError
from .fields import Field, any_big_endian, compile_field
from .integrity import id_bytes
from .profiled import CombinedState, Slot, StateMember, Sum, Switched, wrap_codec
from .schema import DIM_NAMES, DIM_UNITS, LOGICAL_SIGNALS, OPTIONAL_GROUPS, unit_factor

INTEGRITY_ROLES = ("counter", "crc", "sequence")
# what a message's entry under ``messages`` may hold besides the integrity roles
MESSAGE_KEYS = (*INTEGRITY_ROLES, "checksum", "constants", "period_s")
# what a signal's mapping may hold besides the plain "Message.Signal"
SIGNAL_KEYS = ("signal", "factor", "offset", "unit", "sign", "values", "range")
SUM_KEY = "sum_of"  # a logical value read as the sum of several fields
STATE_KEYS = ("fault_if_any", "ready_if_all")  # a unit state combined from several signals
OUTGOING_GROUPS = ("command", "status")  # what the runtime writes: one field per logical signal
# the logical unit states a profile's combined unit state decodes to (its ready and fault values;
# not ready: 0): a profile with one states no unit_state section of its own
COMBINED_STATES = {"ready": 1, "fault": 3}


def is_combined_state(ref: object) -> bool:
    """Whether a signal mapping states a unit state from several signals (:data:`STATE_KEYS`)."""
    return isinstance(ref, Mapping) and any(k in ref for k in STATE_KEYS)


@dataclass(frozen=True, slots=True)
class MessageCodec:
    """A compiled DBC message carrying some logical signals of one group.

    ``check(data, dlc) -> (reason, values, counter, sequence)`` integrity-checks and
    decodes a payload; ``reason`` is :attr:`RejectReason.NONE` for a good frame,
    ``counter``/``sequence`` are -1 when the message has none. Counter continuity is
    judged by the caller, who holds the previous value.

    ``encode(values, counter=0, sequence=0) -> bytes`` encodes logical values (in
    ``logical`` order) with counter, sequence and CRC.

    Both are generated when the protocol is built, as straight-line Python for this
    message's layout (see :func:`.codegen.codec_source`), so the 120 Hz path does no
    per-field looping; those of the shipped configs come from ``hgs_runtime/_codecs.py``,
    which the compiled build compiles.
    """

    group: str
    name: str
    frame_id: int
    is_extended: bool
    length: int
    logical: tuple[str, ...]  # logical names in ``fields`` order
    fields: tuple[Field, ...]
    counter: Field | None
    crc: Field | None
    sequence: Field | None
    crc_clear_mask: int  # little-endian integer mask with the CRC bits cleared
    id_prefix: bytes
    needs_be: bool  # some field is big-endian (Motorola)
    check: Check
    encode: Encode
    modulus: int  # of the rolling counter, 0 without one (see counter_modulus)
    source: str = ""  # the generated source of check and encode (see codec_source)
    scheme: Any = None  # the checksum's IntegrityScheme (.schemes); None: J1850 in ``crc``, or no checksum
    checksum_none: bool = False  # the profile says ``checksum: none`` (reported by check-config)
    period: float = 0.0  # s, the expected period (0: the runtime's)
    constants: tuple = ()  # ((signal name, value), ...) written into every frame
    signs: tuple = ()  # per logical signal: the sign signal of a sign-magnitude pair, or ""
    value_maps: tuple = ()  # per logical signal: (off raw, on raw) or None
    sums: tuple = ()  # per logical signal: the Fields summed into it (a sum_of), or ()
    states: tuple = ()  # per logical signal: its CombinedState (a unit state from several signals), or None
    switched: tuple = ()  # ((signal name, disabled raw, enabled raw), ...) written by the frame's enable

    @property
    def integrity_text(self) -> str:
        """The message's integrity in words (check-config, hgs dbc)."""
        if self.scheme is not None:
            return self.scheme.describe()
        if self.crc is not None:
            return "CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor 0xFF) over ID (LE) + payload"
        return "none"

    def counter_modulus(self) -> int:
        return self.modulus


@dataclass(frozen=True, slots=True)
class Protocol:
    """Every mapped message, by group and by frame id."""

    dbc_path: str
    steering: MessageCodec  # the first steering message (``steering_parts[0]``)
    vehicle: tuple[MessageCodec, ...]
    command: MessageCodec  # the message carrying the torque request
    status: MessageCodec | None
    control: MessageCodec | None
    unit_state_ready: frozenset[int]
    unit_state_fault: frozenset[int]
    turn_signal_active: frozenset[int]
    max_counter_step: int
    steering_parts: tuple[MessageCodec, ...] = ()  # every steering message, each judged on its own
    command_extra: tuple[MessageCodec, ...] = ()  # further command messages, sent after ``command`` each cycle
    unit_state_idle: int = 1  # the state the emulated unit reports when ready but not applying torque
    unit_state_active: int = 2  # ... while applying torque
    load_warnings: tuple[str, ...] = ()  # what reading the DBC files found (dropped comment lines, ...)

    def messages(self) -> tuple[MessageCodec, ...]:
        """Every mapped message: steering, vehicle, command, status, control."""
        parts = self.steering_parts or (self.steering,)
        return tuple(m for m in (*parts, *self.vehicle, self.command, *self.command_extra, self.status,
                                 self.control) if m is not None)

    def by_id(self) -> dict[tuple[int, bool], MessageCodec]:
        return {(m.frame_id, m.is_extended): m for m in self.messages()}

    def vehicle_index(self, logical: str) -> tuple[int, int]:
        """(message index in ``vehicle``, field index) of a vehicle logical signal."""
        for i, m in enumerate(self.vehicle):
            if logical in m.logical:
                return i, m.logical.index(logical)
        return -1, -1


# ---------------------------------------------------------------------------
# The steps of build_protocol


@dataclass(frozen=True)
class _Context:
    """What every step of one build reads."""

    dbc_path: str
    db_messages: dict[str, Any]  # name -> cantools message
    integrity: Mapping[str, Mapping[str, Any]]  # message name -> role -> signal name (or spec)
    unit_overrides: Mapping[str, str]  # "group.logical" -> unit
    prefix: str  # config key of the protocol section
    profile_groups: frozenset = frozenset()  # groups mapped by a unit profile: their keys are the profile's
    profile_messages: frozenset = frozenset()  # messages described by a unit profile
    unit_state_ready: tuple = ()  # the logical unit states taken as ready (a combined state's values)
    unit_state_fault: tuple = ()  # ... and as a fault

    def key(self, *parts: str) -> str:
        """The key path of ``parts``: in the config's protocol section, or (for what a unit
        profile maps) at the top of the profile, without the prefix."""
        if len(parts) > 1 and ((parts[0] == "signals" and parts[1] in self.profile_groups)
                               or (parts[0] == "messages" and parts[1] in self.profile_messages)):
            return ".".join(parts)
        return ".".join((self.prefix, *parts))

    def message_choices(self) -> str:
        return f"a message of the DBC {self.dbc_path} (one of {', '.join(sorted(self.db_messages))})"


def _check_integrity_sections(ctx: _Context) -> None:
    """Every message named under ``messages`` is in the DBC, with known roles only."""
    for mname, integ in ctx.integrity.items():
        if mname not in ctx.db_messages:
            raise ProtocolError(ctx.key("messages", mname), ctx.message_choices(), repr(mname))
        if not isinstance(integ, Mapping):
            raise ProtocolError(ctx.key("messages", mname), "a mapping (counter, crc, checksum, ...)", repr(integ))
        for role in integ:
            if role not in MESSAGE_KEYS:
                raise ProtocolError(ctx.key("messages", mname, role),
                                    f"a message key (one of {', '.join(map(repr, MESSAGE_KEYS))})", repr(role))


def _check_group_names(ctx: _Context, signals: Mapping[str, Any]) -> None:
    for g in signals:
        if g not in LOGICAL_SIGNALS:
            raise ProtocolError(ctx.key("signals", g), f"a signal group (one of {', '.join(LOGICAL_SIGNALS)})",
                                repr(g))


def _check_logical_names(ctx: _Context, group: str, mapping: Mapping[str, Any]) -> None:
    """Every name of ``mapping`` is a logical signal of ``group``, and every required one is there."""
    spec = LOGICAL_SIGNALS[group]
    for lname in mapping:
        if lname not in spec:
            raise ProtocolError(ctx.key("signals", group, lname),
                                f"a logical {group} signal (one of {', '.join(spec)})", repr(lname))
    for lname, (_, required) in spec.items():
        if required and lname not in mapping:
            raise ProtocolError(ctx.key("signals", group, lname),
                                f"'Message.Signal' (a required {group} signal)", "nothing")


def _split_ref(ref: object, key: str) -> tuple[str, str]:
    if not isinstance(ref, str) or ref.count(".") != 1:
        raise ProtocolError(key, "'Message.Signal' (a string with one dot)", repr(ref))
    msg, sig = ref.split(".")
    return msg.strip(), sig.strip()


def _signal_of(ctx: _Context, msg, sname: str, key: str):
    """The cantools signal ``sname`` of ``msg``."""
    sig = next((s for s in msg.signals if s.name == sname), None)
    if sig is None:
        raise ProtocolError(key, f"a signal of message {msg.name} in {ctx.dbc_path} "
                                 f"(one of {', '.join(s.name for s in msg.signals)})", repr(sname))
    return sig


class SignalSpec:
    """A logical signal's mapping: the DBC signal and what the profile adds to it."""

    def __init__(self, *, ref: str, factor: float | None = None, offset: float = 0.0, unit: str | None = None,
                 sign: str | None = None, values: tuple[int, int] | None = None,
                 range_si: tuple[float, float] | None = None) -> None:
        self.ref = ref  # "Message.Signal"
        self.factor = factor  # SI per raw count, replacing the DBC's scale and unit (None: the DBC's)
        self.offset = offset  # SI, with ``factor``
        self.unit = unit  # replaces the DBC's unit (None: the DBC's)
        self.sign = sign  # the sign signal of a sign-magnitude pair (same message; 1: negative)
        self.values = values  # (disabled raw, enabled raw) of a 0/1 value
        self.range_si = range_si  # the accepted range in SI instead of the DBC's [min|max] (None: the DBC's)


def _number(value: object, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError(key, "a number", repr(value))
    return float(value)


def _raw_value(value: object, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(key, "an integer raw value", repr(value))
    return value


def _value_map(spec: object, key: str) -> tuple[int, int]:
    if not isinstance(spec, Mapping) or set(spec) != {"disabled", "enabled"}:
        raise ProtocolError(key, "a mapping {disabled: RAW, enabled: RAW}", repr(spec))
    return _raw_value(spec["disabled"], f"{key}.disabled"), _raw_value(spec["enabled"], f"{key}.enabled")


def signal_spec(ref: object, key: str) -> SignalSpec:
    """A signal mapping: "Message.Signal", or a mapping with ``signal`` and the keys of :data:`SIGNAL_KEYS`."""
    if not isinstance(ref, Mapping):
        _split_ref(ref, key)
        return SignalSpec(ref=str(ref))
    for k in ref:
        if k not in SIGNAL_KEYS:
            raise ProtocolError(f"{key}.{k}", f"a signal key (one of {', '.join(map(repr, SIGNAL_KEYS))})", repr(k))
    if "signal" not in ref:
        raise ProtocolError(f"{key}.signal", "'Message.Signal'", "nothing")
    _split_ref(ref["signal"], f"{key}.signal")
    factor = _number(ref["factor"], f"{key}.factor") if "factor" in ref else None
    if factor == 0.0:
        raise ProtocolError(f"{key}.factor", "a non-zero number (SI per raw count)", "0")
    if "offset" in ref and factor is None:
        raise ProtocolError(f"{key}.offset", "an offset together with a factor", "an offset alone")
    unit = ref.get("unit")
    if unit is not None and not isinstance(unit, str):
        raise ProtocolError(f"{key}.unit", "a unit name (string)", repr(unit))
    sign = ref.get("sign")
    if sign is not None and not isinstance(sign, str):
        raise ProtocolError(f"{key}.sign", "the name of the sign signal (string)", repr(sign))
    values = _value_map(ref["values"], f"{key}.values") if "values" in ref else None
    return SignalSpec(ref=str(ref["signal"]), factor=factor,
                      offset=_number(ref.get("offset", 0.0), f"{key}.offset"), unit=unit, sign=sign, values=values,
                      range_si=_range(ref["range"], f"{key}.range") if "range" in ref else None)


def _range(spec: object, key: str) -> tuple[float, float]:
    """``none`` (any value the signal holds) or ``[lo, hi]`` in SI."""
    if spec == "none":
        return -math.inf, math.inf
    if not isinstance(spec, list) or len(spec) != 2:
        raise ProtocolError(key, "'none' or [lo, hi] in SI units", repr(spec))
    lo, hi = _number(spec[0], f"{key}[0]"), _number(spec[1], f"{key}[1]")
    if lo > hi:
        raise ProtocolError(key, "[lo, hi] with lo <= hi", repr(spec))
    return lo, hi


def _unit_of(ctx: _Context, group: str, lname: str, msg, sig, key: str, spec_unit: str | None = None) -> float:
    """The SI factor of the signal's unit (the DBC's, or the config's override), which must
    be one of the logical signal's dimension."""
    dim = LOGICAL_SIGNALS[group][lname][0]
    override = f"{group}.{lname}"
    unit = spec_unit if spec_unit is not None else ctx.unit_overrides.get(override, sig.unit)
    factor = unit_factor(dim, unit)
    if factor is not None:
        return factor
    set_key = ctx.key("unit_overrides", group, lname)
    if spec_unit is not None:
        got = f"{unit!r} for {msg.name}.{sig.name} (from {key}.unit)"
    elif override in ctx.unit_overrides:
        got = f"{unit!r} for {msg.name}.{sig.name} (from {set_key})"
    elif unit:
        got = f"{msg.name}.{sig.name} in {unit!r}"
    else:
        got = f"{msg.name}.{sig.name} without a unit"
    units = ", ".join(map(repr, DIM_UNITS[dim]))
    raise ProtocolError(key, f"a {DIM_NAMES[dim]} unit (one of {units}; or set {set_key})", got)


class Mapped:
    """A logical signal resolved against the DBC: its message, signal, field and extras."""

    def __init__(self, *, lname: str, msg: Any, field: Field, sign: Any = None,
                 values: tuple[int, int] | None = None, summed: Sum | None = None,
                 state: CombinedState | None = None) -> None:
        self.lname = lname
        self.msg = msg
        self.field = field  # (a sum's or combined state's: its first field)
        self.sign = sign  # the cantools sign signal, or None
        self.values = values
        self.summed = summed  # a sum of fields, or None
        self.state = state  # a unit state from several signals, or None

    def extra_fields(self) -> tuple[Field, ...]:
        """The fields of a sum or combined state after the first."""
        if self.summed is not None:
            return self.summed.parts[1:]
        if self.state is not None:
            return tuple(m.field for m in self.state.members[1:])
        return ()


def _rescaled(field: Field, sig, factor: float, offset: float) -> Field:
    """``field`` with the profile's SI factor and offset instead of the DBC's scale and unit;
    the DBC's [min|max] (in its own scale) taken over into SI."""
    dbc_scale, dbc_offset = float(sig.scale), float(sig.offset)
    lo, hi = field.minimum, field.maximum
    if sig.minimum is not None and sig.maximum is not None and not (sig.minimum == 0 and sig.maximum == 0):
        ends = sorted(((float(v) - dbc_offset) / dbc_scale * factor + offset) for v in (sig.minimum, sig.maximum))
        tol = abs(factor) * 0.5
        lo, hi = ends[0] - tol, ends[1] + tol
    return field._replace(factor=factor, offset=offset, minimum=lo, maximum=hi)


# what tells an angle signal: its DBC unit, a word of its name, a word of its DBC comment
ANGLE_UNITS = ("deg", "degree", "degrees", "rad", "mrad", "°", "unit_degreeofarc")
ANGLE_WORDS = re.compile(r"angle|winkel", re.I)


def _angle_evidence(sig) -> str:
    """Why ``sig`` reads as an angle ("" if nothing says so): its unit, its name, its comment."""
    unit = (sig.unit or "").strip()
    if unit.lower() in ANGLE_UNITS:
        return f"in {unit!r}, an angle unit"
    if ANGLE_WORDS.search(sig.name):
        return "an angle by its name"
    comment = " ".join(str(sig.comment or "").split())
    if ANGLE_WORDS.search(comment):
        return f"an angle by its DBC comment ({comment if len(comment) <= 40 else comment[:37] + '...'!r})"
    return ""


def _check_torque_request(msg, sig, stated_unit: str | None, key: str) -> None:
    """The runtime commands a torque: a torque request mapped onto an angle signal is refused
    (a unit that takes an angle command, such as Nissan's LKAS.DESIRED_ANGLE, cannot be driven),
    unless the mapping states that the signal's unit is a torque's (``unit:``, or a unit override)."""
    if stated_unit is not None and unit_factor(LOGICAL_SIGNALS["command"]["torque_request"][0],
                                               stated_unit) is not None:
        return
    evidence = _angle_evidence(sig)
    if evidence:
        raise ProtocolError(key, "a torque signal for the torque request (the runtime commands a torque, not an "
                                 "angle; if the signal is a torque, say so with unit: Nm)",
                            f"{msg.name}.{sig.name}, {evidence}")


def _db_message(ctx: _Context, mname: str, ref: object, key: str):
    if mname not in ctx.db_messages:
        raise ProtocolError(key, f"'Message.Signal' naming {ctx.message_choices()}", repr(ref))
    return ctx.db_messages[mname]


def _integer_signal(ctx: _Context, msg, sname: str, key: str):
    """The cantools signal ``sname`` of ``msg``, an integer one that is not multiplexed."""
    sig = _signal_of(ctx, msg, sname, key)
    if getattr(sig, "is_float", False) or sig.multiplexer_ids:
        kind = "a float" if getattr(sig, "is_float", False) else "a multiplexed"
        raise ProtocolError(key, "an integer signal that is not multiplexed", f"{kind} signal ({msg.name}.{sname})")
    return sig


def _raw_field(sig, length: int) -> Field:
    """``sig`` compiled to its raw count, whatever the DBC's scale (its [min|max] in raw counts too)."""
    return _rescaled(compile_field(sig, length, 1.0), sig, 1.0, 0.0)


def _one_message(msg, previous, ref: object, key: str, what: str) -> None:
    if previous is not None and msg is not previous:
        raise ProtocolError(key, f"a signal of {previous.name}, as the others ({what} of one message: each "
                                 "message is judged on its own)", repr(ref))


def _summed_signal(ctx: _Context, group: str, lname: str, ref: Mapping, key: str) -> Mapped:
    """``{sum_of: [Msg.A, Msg.B, ...]}``: the logical value as the sum of the fields' SI values."""
    if group in OUTGOING_GROUPS:
        raise ProtocolError(f"{key}.{SUM_KEY}", f"one 'Message.Signal' (a sum of fields is read from an incoming "
                                                f"message; the runtime writes each {group} signal into one field)",
                            repr(ref[SUM_KEY]))
    for k in ref:
        if k != SUM_KEY:
            raise ProtocolError(f"{key}.{k}", f"nothing beside {SUM_KEY} (each field is read with its DBC scale "
                                              "and unit)", repr(k))
    refs = ref[SUM_KEY]
    if not isinstance(refs, list) or len(refs) < 2:
        raise ProtocolError(f"{key}.{SUM_KEY}", "a list of two or more 'Message.Signal' of one message", repr(refs))
    msg = None
    parts: list[Field] = []
    for i, r in enumerate(refs):
        k = f"{key}.{SUM_KEY}[{i}]"
        msg, sname, sig = _signal_in_one_message(ctx, r, k, msg, "a sum is of fields")
        if any(p.name == sname for p in parts):
            raise ProtocolError(k, "a field not summed already", repr(r))
        parts.append(compile_field(sig, msg.length, _unit_of(ctx, group, lname, msg, sig, k)))
    summed = Sum(tuple(parts))
    return Mapped(lname=lname, msg=msg, field=parts[0], summed=summed)


def _signal_in_one_message(ctx: _Context, ref: object, key: str, msg: Any, what: str) -> tuple[Any, str, Any]:
    """(message, signal name, integer signal) of the reference ``ref``, which must be in ``msg``
    when a part before it named one (``what``: why the parts share a message)."""
    mname, sname = _split_ref(ref, key)
    m = _db_message(ctx, mname, ref, key)
    _one_message(m, msg, ref, key, what)
    return m, sname, _integer_signal(ctx, m, sname, key)


def _raw_values(value: object, key: str) -> tuple[int, ...]:
    """A raw value or a non-empty list of them."""
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ProtocolError(key, "a raw value or a list of raw values", "an empty list")
    return tuple(_raw_value(v, f"{key}[{i}]" if isinstance(value, list) else key) for i, v in enumerate(items))


def _first_not_in(f: Field, taken: Iterable[int]) -> int | None:
    """The smallest raw value ``f`` holds (within its DBC range) that is not in ``taken``."""
    lo, hi = f.raw_range()
    lo = max(lo, math.ceil(f.minimum)) if math.isfinite(f.minimum) else lo
    hi = min(hi, math.floor(f.maximum)) if math.isfinite(f.maximum) else hi
    taken = set(taken)
    return next((v for v in range(lo, min(hi, lo + len(taken)) + 1) if v not in taken), None)


def _state_conditions(ctx: _Context, ref: Mapping, key: str) -> tuple[Any, dict[str, dict[str, Any]]]:
    """The message and, per signal named, its reference, its field and its fault and ready values."""
    msg = None
    found: dict[str, dict[str, Any]] = {}
    for role in STATE_KEYS:
        conds = ref.get(role)
        if role not in ref:
            continue
        if not isinstance(conds, Mapping) or not conds:
            raise ProtocolError(f"{key}.{role}", "a mapping of 'Message.Signal' to a raw value or a list of them",
                                repr(conds))
        for r, v in conds.items():
            k = f"{key}.{role}.{r}"
            msg, sname, sig = _signal_in_one_message(ctx, r, k, msg, "a unit state is read from signals")
            entry = found.setdefault(sname, {"ref": r, "field": _raw_field(sig, msg.length), "fault": (), "ready": ()})
            values = _raw_values(v, k)
            lo, hi = entry["field"].raw_range()
            for raw in values:
                if not lo <= raw <= hi:
                    raise ProtocolError(k, f"raw values {sname} holds ({lo} to {hi})", repr(v))
            entry["fault" if role == "fault_if_any" else "ready"] = values
            if set(entry["fault"]) & set(entry["ready"]):
                raise ProtocolError(k, f"ready values of {sname} that are none of its fault values", repr(v))
    return msg, found


def _state_member(entry: dict[str, Any], key: str) -> StateMember:
    """One signal of a combined unit state, with the raws the emulated unit writes."""
    f, fault, ready = entry["field"], entry["fault"], entry["ready"]
    ok = ready[0] if ready else _first_not_in(f, fault)
    if ok is None:
        raise ProtocolError(f"{key}.fault_if_any.{entry['ref']}", f"fault values that leave {f.name} a value that "
                                                                   "is no fault", repr(list(fault)))
    not_ready = _first_not_in(f, (*fault, *ready)) if ready else ok
    if not_ready is None:
        raise ProtocolError(f"{key}.ready_if_all.{entry['ref']}", f"ready values that leave {f.name} a value that "
                                                                   "is not ready", repr(list(ready)))
    return StateMember(field=f, fault=fault, ready=ready, ok_raw=ok, fault_raw=fault[0] if fault else ok,
                       not_ready_raw=not_ready)


def _combined_state(ctx: _Context, group: str, lname: str, ref: Mapping, key: str) -> Mapped:
    """``{fault_if_any: {...}, ready_if_all: {...}}``: the steering unit state from several signals."""
    if (group, lname) != ("steering", "unit_state"):
        raise ProtocolError(key, f"'Message.Signal' or a mapping with 'signal' ({' and '.join(STATE_KEYS)} state "
                                 "the steering unit_state only)", repr(dict(ref)))
    for k in ref:
        if k not in STATE_KEYS:
            raise ProtocolError(f"{key}.{k}", f"{' or '.join(STATE_KEYS)} (a unit state from several signals)",
                                repr(k))
    msg, found = _state_conditions(ctx, ref, key)
    ready, fault = sorted(ctx.unit_state_ready), sorted(ctx.unit_state_fault)
    for name, states, needed in (("ready", ready, True), ("fault", fault, "fault_if_any" in ref)):
        if needed and not states:
            raise ProtocolError(ctx.key(f"unit_state_{name}"), f"a {name} state for the unit state combined in {key}",
                                "none")
    not_ready = next(v for v in range(len(ready) + len(fault) + 1) if v not in ready and v not in fault)
    state = CombinedState(members=tuple(_state_member(e, key) for e in found.values()),
                          fault_value=fault[0] if fault else not_ready, ready_value=ready[0],
                          not_ready_value=not_ready, fault_values=frozenset(fault), ready_values=frozenset(ready))
    return Mapped(lname=lname, msg=msg, field=state.members[0].field, state=state)


def _mapped_signal(ctx: _Context, group: str, lname: str, ref: object) -> Mapped:
    """The DBC signal that logical signal ``lname`` maps to, compiled with its SI scale (or the
    fields of a sum, or the signals of a combined unit state)."""
    key = ctx.key("signals", group, lname)
    if isinstance(ref, Mapping) and SUM_KEY in ref:
        return _summed_signal(ctx, group, lname, ref, key)
    if isinstance(ref, Mapping) and is_combined_state(ref):
        return _combined_state(ctx, group, lname, ref, key)
    spec = signal_spec(ref, key)
    mname, sname = _split_ref(spec.ref, key)
    msg = _db_message(ctx, mname, spec.ref, key)
    sig = _integer_signal(ctx, msg, sname, key)
    if (group, lname) == ("command", "torque_request"):
        _check_torque_request(msg, sig, spec.unit if spec.unit is not None else
                              ctx.unit_overrides.get("command.torque_request"), key)
    if spec.factor is not None:
        field = _rescaled(compile_field(sig, msg.length, 1.0), sig, spec.factor, spec.offset)
    else:
        field = compile_field(sig, msg.length, _unit_of(ctx, group, lname, msg, sig, key, spec.unit))
    sign = _signal_of(ctx, msg, spec.sign, f"{key}.sign") if spec.sign is not None else None
    if spec.range_si is not None:
        field = field._replace(minimum=spec.range_si[0], maximum=spec.range_si[1])
    return Mapped(lname=lname, msg=msg, field=field, sign=sign, values=spec.values)


def _integrity_field(ctx: _Context, msg, role: str) -> Field | None:
    """The counter, CRC or sequence signal of ``msg`` named in the config, compiled raw."""
    sname = ctx.integrity.get(msg.name, {}).get(role)
    if sname is None:
        return None
    if not isinstance(sname, str):
        raise ProtocolError(ctx.key("messages", msg.name, role), "a signal name (string)", repr(sname))
    sig = _signal_of(ctx, msg, sname, ctx.key("messages", msg.name, role))
    return compile_field(sig, msg.length, 1.0)


def _crc_clear_mask(crc: Field | None, length: int) -> int:
    """The little-endian payload mask with the CRC field's bits cleared (all ones without a CRC)."""
    full = (1 << (length * 8)) - 1
    if crc is None:
        return full
    placed, big = crc.place(crc.mask)
    if big:
        placed = int.from_bytes(placed.to_bytes(length, "big"), "little")
    return full & ~placed


def _checksum(ctx: _Context, msg) -> tuple[Field | None, Any, bool]:
    """A message's ``checksum`` entry: (its signal's field, its scheme, whether it says ``none``)."""
    key = ctx.key("messages", msg.name, "checksum")
    spec = ctx.integrity.get(msg.name, {}).get("checksum")
    if spec is None:
        return None, None, False
    if spec == "none" or (isinstance(spec, Mapping) and spec.get("scheme") == "none" and "signal" not in spec):
        return None, None, True
    if not isinstance(spec, Mapping) or "signal" not in spec:
        raise ProtocolError(key, "'none' or a mapping with 'signal' and 'scheme'", repr(spec))
    if "crc" in ctx.integrity.get(msg.name, {}):
        raise ProtocolError(key, "either 'crc' (CRC-8 J1850) or 'checksum'", "both")
    from .schemes import parse_scheme

    sig = _signal_of(ctx, msg, spec["signal"], f"{key}.signal")
    scheme = parse_scheme({k: v for k, v in spec.items() if k != "signal"}, key)
    field = compile_field(sig, msg.length, 1.0)
    if scheme.terms:
        scheme = scheme.placed(tuple(_term_place(ctx, msg, sig.name, term.signal, f"{key}.terms[{i}].signal")
                                     for i, term in enumerate(scheme.terms)))
    width = int(getattr(scheme, "width_bits", field.length_bits) or field.length_bits)
    if width != field.length_bits:
        raise ProtocolError(f"{key}.signal", f"a signal of {width} bits for the {scheme.kind} scheme",
                            f"{sig.name}, a signal of {field.length_bits} bits")
    return field, scheme, False


def _term_place(ctx: _Context, msg, checksum: str, name: str, key: str) -> Any:
    """Where a values scheme's term signal sits: a signal of the message, not the checksum itself."""
    from .schemes import Place

    if name == checksum:
        raise ProtocolError(key, f"a signal of {msg.name} other than the checksum {checksum}", repr(name))
    f = compile_field(_signal_of(ctx, msg, name, key), msg.length, 1.0)
    return Place(shift=f.shift, mask=f.mask, big_endian=f.big_endian)


def _constants(ctx: _Context, msg, items: list[Mapped]) -> tuple[list[tuple[Field, float]],
                                                                   list[tuple[Field, int, int]]]:
    """A message's ``constants``: those written into every frame, (field, raw); and those written by
    the frame's enable, (field, disabled raw, enabled raw), in a message that carries the enable."""
    key = ctx.key("messages", msg.name, "constants")
    spec = ctx.integrity.get(msg.name, {}).get("constants") or {}
    if not isinstance(spec, Mapping):
        raise ProtocolError(key, "a mapping of signal name to raw value", repr(spec))
    fixed, switched = [], []
    for name, v in spec.items():
        raw = _raw_field(_signal_of(ctx, msg, name, f"{key}.{name}"), msg.length)  # whatever the DBC's scale
        if not isinstance(v, Mapping):
            fixed.append((raw, float(_raw_value(v, f"{key}.{name}"))))
            continue
        if set(v) != {"disabled", "enabled"}:
            raise ProtocolError(f"{key}.{name}", "an integer raw value or {disabled: RAW, enabled: RAW}", repr(v))
        if not any(m.lname == "enable" for m in items):
            raise ProtocolError(f"{key}.{name}", "a raw value (a field written by the enable is one of the message "
                                                 "that carries the command's enable)",
                                f"{{disabled, enabled}} in {msg.name}, which does not carry it")
        off, on = _value_map(v, f"{key}.{name}")
        switched.append((raw, off, on))
    return fixed, switched


def _period(ctx: _Context, msg) -> float:
    v = ctx.integrity.get(msg.name, {}).get("period_s", 0.0)
    key = ctx.key("messages", msg.name, "period_s")
    if _number(v, key) < 0.0:
        raise ProtocolError(key, "a period in seconds >= 0 (0: the runtime's)", repr(v))
    return float(v)


def _message_codec(ctx: _Context, group: str, msg, items: list[Mapped]) -> MessageCodec:
    """The codec of one message carrying the mapped signals ``items``."""
    crc = _crc8_field(ctx, msg)
    checksum, scheme, said_none = _checksum(ctx, msg)
    constants, switched = _constants(ctx, msg, items)
    fields = tuple(m.field for m in items)
    counter, sequence = _integrity_field(ctx, msg, "counter"), _integrity_field(ctx, msg, "sequence")
    if scheme is not None:  # a data ID per counter value: one for every value the counter takes
        scheme.check_counter(counter.length_bits if counter is not None else 0,
                             ctx.key("messages", msg.name, "checksum"))
    is_extended = bool(msg.is_extended_frame)
    prefix = id_bytes(msg.frame_id, is_extended)
    if scheme is None and not constants and not switched and all(_plain(m) for m in items):
        clear = _crc_clear_mask(crc, msg.length)
        check, encode, source = generate_codec(msg.name, msg.length, fields, counter, crc, sequence, clear, prefix)
    else:
        check, encode, source, clear = _wrapped(msg, items, constants, switched, counter, sequence, checksum,
                                                scheme)
        crc = checksum
    return MessageCodec(
        group=group, name=msg.name, frame_id=msg.frame_id, is_extended=is_extended, length=msg.length,
        logical=tuple(m.lname for m in items), fields=fields, counter=counter, crc=crc, sequence=sequence,
        crc_clear_mask=clear, id_prefix=prefix, needs_be=any_big_endian(*fields, counter, crc, sequence),
        check=check, encode=encode, modulus=(counter.mask + 1) if counter is not None else 0, source=source,
        scheme=scheme, checksum_none=said_none, period=_period(ctx, msg),
        constants=tuple((f.name, v) for f, v in constants), switched=tuple((f.name, off, on) for f, off, on in switched),
        **_per_signal(items))


def _crc8_field(ctx: _Context, msg) -> Field | None:
    """The message's ``crc`` field (the reference protocol's CRC-8: 8 bits), if it has one."""
    crc = _integrity_field(ctx, msg, "crc")
    if crc is not None and crc.length_bits != 8:
        raise ProtocolError(ctx.key("messages", msg.name, "crc"), "an 8-bit CRC signal",
                            f"{crc.name}, a {crc.length_bits}-bit signal")
    return crc


def _plain(m: Mapped) -> bool:
    """A mapped signal the generated codec reads and writes as it is (no sign, value map, sum or state)."""
    return m.sign is None and m.values is None and m.summed is None and m.state is None


def _per_signal(items: list[Mapped]) -> dict[str, tuple]:
    """What a codec records per mapped signal besides its field: sign, value map, sum, state."""
    return {"signs": tuple(m.sign.name if m.sign is not None else "" for m in items),
            "value_maps": tuple(m.values for m in items),
            "sums": tuple(m.summed.parts if m.summed is not None else () for m in items),
            "states": tuple(m.state for m in items)}


def _wrapped(msg, items: list[Mapped], constants: list[tuple[Field, float]], switched: list[tuple[Field, int, int]],
             counter: Field | None, sequence: Field | None, checksum: Field | None, scheme: Any):
    """(check, encode, source, clear mask) of a message with a scheme, sign pairs, value maps, sums,
    a combined unit state, constants or fields written by the enable."""
    base: list[Field] = [m.field for m in items]
    slots = []
    for i, m in enumerate(items):
        sign_index = -1
        if m.sign is not None:
            sign_index = len(base)
            base.append(compile_field(m.sign, msg.length, 1.0))
        if m.values is not None:  # a value-mapped signal is read raw
            base[i] = compile_field(next(s for s in msg.signals if s.name == m.field.name), msg.length, 1.0)
        more = m.extra_fields()
        parts = (i, *range(len(base), len(base) + len(more))) if more else ()
        base.extend(more)
        off, on = m.values if m.values is not None else (None, None)
        slots.append(Slot(index=i, sign_index=sign_index, on_raw=on, off_raw=off, parts=parts, summed=m.summed,
                          state=m.state))
    consts = []
    for f, v in constants:
        consts.append((len(base), v))
        base.append(f)
    written = []
    for f, off, on in switched:
        written.append(Switched(index=len(base), off_raw=off, on_raw=on))
        base.append(f)
    fields = tuple(base)
    clear = _crc_clear_mask(checksum, msg.length)
    prefix = id_bytes(msg.frame_id, bool(msg.is_extended_frame))
    check, encode, source = generate_codec(msg.name, msg.length, fields, counter, None, sequence,
                                           (1 << (8 * msg.length)) - 1, prefix)
    check, encode = wrap_codec(check=check, encode=encode, length=msg.length, frame_id=msg.frame_id,
                               is_extended=bool(msg.is_extended_frame), n_fields=len(fields), slots=slots,
                               constants=consts, checksum=checksum, scheme=scheme, switched=written,
                               enable_at=next((i for i, m in enumerate(items) if m.lname == "enable"), -1))
    return check, encode, source, clear


def _group_codecs(ctx: _Context, group: str, mapping: Mapping[str, Any]) -> list[MessageCodec]:
    """The codecs of the messages that carry the mapped signals of ``group``."""
    _check_logical_names(ctx, group, mapping)
    per_msg: dict[str, list[Mapped]] = {}
    for lname, ref in mapping.items():
        m = _mapped_signal(ctx, group, lname, ref)
        per_msg.setdefault(m.msg.name, []).append(m)
    codecs = [_message_codec(ctx, group, ctx.db_messages[mname], items) for mname, items in per_msg.items()]
    if group == "command":  # the message with the torque request first
        codecs.sort(key=lambda c: "torque_request" not in c.logical)
    return codecs


MULTI_MESSAGE_GROUPS = ("steering", "vehicle", "command")


def _build_groups(ctx: _Context, signals: Mapping[str, Mapping[str, str]]) -> dict[str, list[MessageCodec]]:
    """The codecs of every group (none for an absent optional one); one message per group
    but the steering, vehicle and command ones."""
    built: dict[str, list[MessageCodec]] = {}
    for group in LOGICAL_SIGNALS:
        if group in OPTIONAL_GROUPS and not signals.get(group):
            built[group] = []
            continue
        codecs = _group_codecs(ctx, group, signals.get(group) or {})
        if group not in MULTI_MESSAGE_GROUPS and len(codecs) > 1:
            raise ProtocolError(ctx.key("signals", group), f"all {group} signals in one message",
                                f"{len(codecs)} messages ({', '.join(c.name for c in codecs)})")
        built[group] = codecs
    return built


def _check_vehicle_sequences(ctx: _Context, vehicle: list[MessageCodec]) -> None:
    """A vehicle state over several messages needs a sequence signal in each."""
    if len(vehicle) < 2:
        return
    for c in vehicle:
        if c.sequence is None:
            raise ProtocolError(ctx.key("messages", c.name, "sequence"),
                                "a sequence signal that pairs the frames of one instant (the vehicle "
                                f"state spans {len(vehicle)} messages)", "nothing")


def _check_own_messages(ctx: _Context, built: dict[str, list[MessageCodec]]) -> None:
    """No message carries signals of two groups (:meth:`Protocol.by_id` dispatches one codec per id)."""
    owner: dict[str, str] = {}
    for group, codecs in built.items():
        for c in codecs:
            if c.name in owner and owner[c.name] != group:
                raise ProtocolError(ctx.key("signals", group), f"the {group} signals in a message of their own",
                                    f"{c.name}, which the {owner[c.name]} signals use too")
            owner[c.name] = group


def build_protocol(
    db,
    dbc_path: str,
    signals: Mapping[str, Mapping[str, Any]],
    messages: Mapping[str, Mapping[str, Any]],
    unit_overrides: Mapping[str, str] | None = None,
    unit_state_ready: Iterable[int] = (1, 2),
    unit_state_fault: Iterable[int] = (3,),
    turn_signal_active: Iterable[int] = (1, 2, 3),
    max_counter_step: int = 1,
    key_prefix: str = "protocol",
    profile_groups: Iterable[str] = (),
    profile_messages: Iterable[str] = (),
    unit_state_idle: int | None = None,
    unit_state_active: int | None = None,
) -> Protocol:
    """Compile the mapping against a loaded cantools database (or anything with ``messages``).

    ``signals``: group -> logical name -> "Message.Signal" (or a mapping, see :func:`signal_spec`).
    ``messages``: message name -> {"counter": sig, "crc": sig, "sequence": sig, "checksum": spec,
    "constants": {sig: raw or {disabled: raw, enabled: raw}}, "period_s": s} (each optional).
    ``profile_groups``/``profile_messages``: what a unit profile maps (its error keys have no prefix).
    Raises :class:`ProtocolError` naming the config key on any mismatch.
    """
    ctx = _Context(dbc_path, {m.name: m for m in db.messages}, messages, dict(unit_overrides or {}), key_prefix,
                   frozenset(profile_groups), frozenset(profile_messages),
                   tuple(int(v) for v in unit_state_ready), tuple(int(v) for v in unit_state_fault))
    _check_integrity_sections(ctx)
    _check_group_names(ctx, signals)
    built = _build_groups(ctx, signals)
    _check_vehicle_sequences(ctx, built["vehicle"])
    _check_own_messages(ctx, built)
    ready = sorted(int(v) for v in unit_state_ready)
    return Protocol(
        dbc_path=dbc_path,
        steering=built["steering"][0],
        vehicle=tuple(built["vehicle"]),
        command=built["command"][0],
        status=built["status"][0] if built["status"] else None,
        control=built["control"][0] if built["control"] else None,
        unit_state_ready=frozenset(ready),
        unit_state_fault=frozenset(int(v) for v in unit_state_fault),
        turn_signal_active=frozenset(int(v) for v in turn_signal_active),
        max_counter_step=int(max_counter_step),
        steering_parts=tuple(built["steering"]),
        command_extra=tuple(built["command"][1:]),
        unit_state_idle=unit_state_idle if unit_state_idle is not None else (ready[0] if ready else 1),
        unit_state_active=unit_state_active if unit_state_active is not None else (ready[-1] if ready else 2),
    )
