"""CAN protocol: logical signals mapped onto any DBC, compiled to fast codecs.

The frame layout lives in the DBC only; the config maps the *logical* signals the runtime
needs onto it. :func:`build_protocol` reads that mapping once and compiles every mapped
message into straight-line check and encode functions (shift/mask/scale constants), so
decoding a frame inside the 120 Hz step costs a few microseconds and no cantools call.
Values come out in SI units: the DBC unit string of each signal is converted with
:data:`hgs_runtime.core.conventions.UNIT_TO_SI`.

One job per module:

* :mod:`.schema` — the logical signals by group, their dimensions and accepted units;
* :mod:`.mapping` — the mapping checked against a DBC and built into a :class:`Protocol`
  of :class:`MessageCodec` (:func:`build_protocol`, :class:`ProtocolError`);
* :mod:`.fields` — one DBC signal compiled to integer constants (:class:`Field`);
* :mod:`.integrity` — the integrity rules: CRC-8 SAE J1850, identifier bytes, :class:`RejectReason`;
* :mod:`.schemes` — integrity schemes as data (CRC-8/16 of any parameters, sums, nibble sums):
  :func:`parse_scheme` (a profile's ``integrity`` mapping, already read), :class:`IntegrityScheme`;
* :mod:`.errors` — :class:`ProtocolError`, the one error of the protocol modules;
* :mod:`.codegen` — the generated codec source, ``exec``, and the shipped codecs of
  ``hgs_runtime/_codecs.py`` (which ``tools/gen_codecs.py`` writes);
* :mod:`.table` — the protocol as a table (:func:`describe`, printed by ``hgs dbc``);
* :mod:`.datagrams` — the network feed's datagrams (vehicle state, experiment host's control) as
  fixed little-endian records, checked like frames (the sockets are :mod:`hgs_runtime.netfeed`).

May import: ``core`` (frames, conventions), ``_codecs``, ``values`` (how a wrong value is worded).
Nothing here reads a file: the DBC files are read in the configuration package
(:mod:`hgs_runtime.configuration.dbc_files`), and a parsed database is handed in.
"""

from .codegen import codec_key, codec_source, exec_codec, generate_codec
from .fields import Field, compile_field
from .integrity import J1850_TABLE, RejectReason, crc8_j1850, id_bytes
from .mapping import MessageCodec, Protocol, ProtocolError, build_protocol
from .schema import LOGICAL_SIGNALS, OPTIONAL_GROUPS, REQUIRED_GROUPS, Dim
from .schemes import IntegrityScheme, parse_scheme
from .table import MESSAGE_HEADER, describe, describe_messages

__all__ = [
    "Dim", "Field", "IntegrityScheme", "J1850_TABLE", "LOGICAL_SIGNALS", "MessageCodec", "OPTIONAL_GROUPS",
    "Protocol", "ProtocolError", "REQUIRED_GROUPS", "RejectReason", "build_protocol", "codec_key", "codec_source",
    "compile_field", "crc8_j1850", "describe", "describe_messages", "MESSAGE_HEADER", "exec_codec", "generate_codec", "id_bytes",
    "parse_scheme",
]
