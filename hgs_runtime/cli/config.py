"""``hgs check-config`` and ``hgs dbc``: a config validated and printed, the protocol as a table."""

from __future__ import annotations

from ..config import load_config, to_yaml
from ..protocol import describe
from ..runtime import build_params, load_protocol

DBC_HEADER = ("group", "message", "id", "logical", "signal", "bits", "SI/raw", "integrity")


def check_config_cli(args) -> int:
    cfg = load_config(args.file, args.preset, args.overrides)
    build_params(cfg)  # DBC mapping, course, presets
    print(f"# {cfg.source}: valid" + (f" (preset {cfg.preset})" if cfg.preset else ""))
    print(to_yaml(cfg), end="")
    return 0


def dbc_cli(args) -> int:
    cfg = load_config(args.config)
    proto = load_protocol(cfg)
    print(format_columns([DBC_HEADER, *describe(proto)]))
    print(f"\nDBC: {proto.dbc_path}")
    print("CRC: CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor 0xFF) over ID (LE) + payload with CRC cleared")
    print(f"Counter: +1 mod 2^n per frame; accepted step 1..{proto.max_counter_step}")
    return 0


def format_columns(rows) -> str:
    """Rows of text cells in left-aligned columns, the first row underlined as the header."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
