"""The config's logical signals mapped onto a DBC: checked, then compiled into message codecs.

The frame layout lives in the DBC only. The config maps each *logical* signal the
runtime needs (``driver_torque``, ``x``, ``torque_request`` …, see :mod:`.schema`) to a
``Message.Signal`` of the DBC, and names per message an optional rolling counter, an
optional CRC and (for the vehicle state, which may span several frames) a sequence
signal. :func:`build_protocol` checks that mapping against the DBC (names, units, one
message per group) and compiles every mapped message into a :class:`MessageCodec`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from .codegen import Check, Encode, generate_codec
from .errors import ProtocolError
from .fields import Field, any_big_endian, compile_field
from .integrity import id_bytes
from .schema import DIM_NAMES, DIM_UNITS, LOGICAL_SIGNALS, OPTIONAL_GROUPS, unit_factor

INTEGRITY_ROLES = ("counter", "crc", "sequence")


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

    def counter_modulus(self) -> int:
        return self.modulus


@dataclass(frozen=True, slots=True)
class Protocol:
    """Every mapped message, by group and by frame id."""

    dbc_path: str
    steering: MessageCodec
    vehicle: tuple[MessageCodec, ...]
    command: MessageCodec
    status: MessageCodec | None
    control: MessageCodec | None
    unit_state_ready: frozenset[int]
    unit_state_fault: frozenset[int]
    turn_signal_active: frozenset[int]
    max_counter_step: int

    def by_id(self) -> dict[tuple[int, bool], MessageCodec]:
        out = {}
        for m in (self.steering, *self.vehicle, self.command, self.status, self.control):
            if m is not None:
                out[(m.frame_id, m.is_extended)] = m
        return out

    def vehicle_index(self, logical: str) -> tuple[int, int]:
        """(message index in ``vehicle``, field index) of a vehicle logical signal."""
        for i, m in enumerate(self.vehicle):
            if logical in m.logical:
                return i, m.logical.index(logical)
        return -1, -1


def load_dbc(path: str):
    import cantools

    return cantools.database.load_file(path, strict=True)


# ---------------------------------------------------------------------------
# The steps of build_protocol


@dataclass(frozen=True)
class _Context:
    """What every step of one build reads."""

    dbc_path: str
    db_messages: dict[str, Any]  # name -> cantools message
    integrity: Mapping[str, Mapping[str, str]]  # message name -> role -> signal name
    unit_overrides: Mapping[str, str]  # "group.logical" -> unit
    prefix: str  # config key of the protocol section

    def key(self, *parts: str) -> str:
        return ".".join((self.prefix, *parts))

    def message_choices(self) -> str:
        return f"a message of the DBC {self.dbc_path} (one of {', '.join(sorted(self.db_messages))})"


def _check_integrity_sections(ctx: _Context) -> None:
    """Every message named under ``messages`` is in the DBC, with known roles only."""
    for mname, integ in ctx.integrity.items():
        if mname not in ctx.db_messages:
            raise ProtocolError(ctx.key("messages", mname), ctx.message_choices(), repr(mname))
        for role in integ:
            if role not in INTEGRITY_ROLES:
                raise ProtocolError(ctx.key("messages", mname, role),
                                    f"an integrity role (one of {', '.join(map(repr, INTEGRITY_ROLES))})", repr(role))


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


def _unit_of(ctx: _Context, group: str, lname: str, msg, sig, key: str) -> float:
    """The SI factor of the signal's unit (the DBC's, or the config's override), which must
    be one of the logical signal's dimension."""
    dim = LOGICAL_SIGNALS[group][lname][0]
    override = f"{group}.{lname}"
    unit = ctx.unit_overrides.get(override, sig.unit)
    factor = unit_factor(dim, unit)
    if factor is not None:
        return factor
    set_key = ctx.key("unit_overrides", group, lname)
    if override in ctx.unit_overrides:
        got = f"{unit!r} for {msg.name}.{sig.name} (from {set_key})"
    elif unit:
        got = f"{msg.name}.{sig.name} in {unit!r}"
    else:
        got = f"{msg.name}.{sig.name} without a unit"
    units = ", ".join(map(repr, DIM_UNITS[dim]))
    raise ProtocolError(key, f"a {DIM_NAMES[dim]} unit (one of {units}; or set {set_key})", got)


def _mapped_signal(ctx: _Context, group: str, lname: str, ref: object) -> tuple[Any, Any, float]:
    """(message, signal, SI factor) of the DBC signal that logical signal ``lname`` maps to."""
    key = ctx.key("signals", group, lname)
    mname, sname = _split_ref(ref, key)
    if mname not in ctx.db_messages:
        raise ProtocolError(key, f"'Message.Signal' naming {ctx.message_choices()}", repr(ref))
    msg = ctx.db_messages[mname]
    sig = _signal_of(ctx, msg, sname, key)
    if getattr(sig, "is_float", False) or sig.multiplexer_ids:
        kind = "a float" if getattr(sig, "is_float", False) else "a multiplexed"
        raise ProtocolError(key, "an integer signal that is not multiplexed", f"{kind} signal ({mname}.{sname})")
    return msg, sig, _unit_of(ctx, group, lname, msg, sig, key)


def _integrity_field(ctx: _Context, msg, role: str) -> Field | None:
    """The counter, CRC or sequence signal of ``msg`` named in the config, compiled raw."""
    sname = ctx.integrity.get(msg.name, {}).get(role)
    if sname is None:
        return None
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


def _message_codec(ctx: _Context, group: str, msg, items: list[tuple[str, Any, float]]) -> MessageCodec:
    """The codec of one message carrying the (logical name, signal, SI factor) ``items``."""
    crc = _integrity_field(ctx, msg, "crc")
    if crc is not None and crc.length_bits != 8:
        raise ProtocolError(ctx.key("messages", msg.name, "crc"), "an 8-bit CRC signal",
                            f"{crc.name}, a {crc.length_bits}-bit signal")
    clear = _crc_clear_mask(crc, msg.length)
    fields = tuple(compile_field(s, msg.length, f) for _, s, f in items)
    counter, sequence = _integrity_field(ctx, msg, "counter"), _integrity_field(ctx, msg, "sequence")
    is_extended = bool(msg.is_extended_frame)
    prefix = id_bytes(msg.frame_id, is_extended)
    check, encode, source = generate_codec(msg.name, msg.length, fields, counter, crc, sequence, clear, prefix)
    return MessageCodec(
        group=group,
        name=msg.name,
        frame_id=msg.frame_id,
        is_extended=is_extended,
        length=msg.length,
        logical=tuple(lname for lname, _, _ in items),
        fields=fields,
        counter=counter,
        crc=crc,
        sequence=sequence,
        crc_clear_mask=clear,
        id_prefix=prefix,
        needs_be=any_big_endian(*fields, counter, crc, sequence),
        check=check,
        encode=encode,
        modulus=(counter.mask + 1) if counter is not None else 0,
        source=source,
    )


def _group_codecs(ctx: _Context, group: str, mapping: Mapping[str, Any]) -> list[MessageCodec]:
    """The codecs of the messages that carry the mapped signals of ``group``."""
    _check_logical_names(ctx, group, mapping)
    per_msg: dict[str, list[tuple[str, Any, float]]] = {}
    for lname, ref in mapping.items():
        msg, sig, factor = _mapped_signal(ctx, group, lname, ref)
        per_msg.setdefault(msg.name, []).append((lname, sig, factor))
    return [_message_codec(ctx, group, ctx.db_messages[mname], items) for mname, items in per_msg.items()]


def _build_groups(ctx: _Context, signals: Mapping[str, Mapping[str, str]]) -> dict[str, list[MessageCodec]]:
    """The codecs of every group (none for an absent optional one); one message per group
    but the vehicle state."""
    built: dict[str, list[MessageCodec]] = {}
    for group in LOGICAL_SIGNALS:
        if group in OPTIONAL_GROUPS and not signals.get(group):
            built[group] = []
            continue
        codecs = _group_codecs(ctx, group, signals.get(group) or {})
        if group != "vehicle" and len(codecs) > 1:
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
    signals: Mapping[str, Mapping[str, str]],
    messages: Mapping[str, Mapping[str, str]],
    unit_overrides: Mapping[str, str] | None = None,
    unit_state_ready: Iterable[int] = (1, 2),
    unit_state_fault: Iterable[int] = (3,),
    turn_signal_active: Iterable[int] = (1, 2, 3),
    max_counter_step: int = 1,
    key_prefix: str = "protocol",
) -> Protocol:
    """Compile the mapping against a loaded cantools database.

    ``signals``: group -> logical name -> "Message.Signal".
    ``messages``: message name -> {"counter": sig, "crc": sig, "sequence": sig} (each optional).
    Raises :class:`ProtocolError` naming the config key on any mismatch.
    """
    ctx = _Context(dbc_path, {m.name: m for m in db.messages}, messages, dict(unit_overrides or {}), key_prefix)
    _check_integrity_sections(ctx)
    _check_group_names(ctx, signals)
    built = _build_groups(ctx, signals)
    _check_vehicle_sequences(ctx, built["vehicle"])
    _check_own_messages(ctx, built)
    return Protocol(
        dbc_path=dbc_path,
        steering=built["steering"][0],
        vehicle=tuple(built["vehicle"]),
        command=built["command"][0],
        status=built["status"][0] if built["status"] else None,
        control=built["control"][0] if built["control"] else None,
        unit_state_ready=frozenset(int(v) for v in unit_state_ready),
        unit_state_fault=frozenset(int(v) for v in unit_state_fault),
        turn_signal_active=frozenset(int(v) for v in turn_signal_active),
        max_counter_step=int(max_counter_step),
    )
