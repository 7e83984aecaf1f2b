#!/usr/bin/env python3
"""The integrity schemes' cost per frame, beside the reference protocol's CRC-8 J1850.

    tools/bench_schemes.py              # each shipped scheme on a frame of its message's length
    tools/bench_schemes.py --n 200000

``IntegrityScheme.compute`` runs once per received and per sent frame of a unit profile; the
figures are the median of five runs of ``--n`` calls, in microseconds, and as a ratio to
``crc8_j1850`` over the same bytes (the reference protocol's generated codecs inline that CRC).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hgs_runtime.protocol import crc8_j1850, id_bytes, parse_scheme  # noqa: E402
from benchrecord import add_record_option, run_recorded  # noqa: E402  (tools/, the script's folder)

SCHEMES = [
    # name, spec, frame id, payload length
    ("j1850 (reference)", "j1850", 0x110, 8),
    ("sum8 (toyota-lka)", {"scheme": "sum8", "include_id": True, "include_length": True}, 0x2E4, 5),
    ("nibble4 (honda-lkas)", {"scheme": "nibble4", "base": 8, "base_extended": 11}, 0xE4, 5),
    ("crc8 + data ID (vw-hca)", {"scheme": "crc8", "poly": 0x2F, "init": 0xFF, "xor_out": 0xFF, "bytes": [1, -1],
                                 "data_id": 0xDA}, 0x126, 8),
    ("crc8, a byte skipped", {"scheme": "crc8", "poly": 0x1D, "init": 0x22, "xor_out": 0xDF, "skip_bytes": [6]},
     0x340, 8),
    ("crc16, CAN FD 64 bytes", {"scheme": "crc16", "poly": 0x1021, "bytes": [2, -1], "include_id": "after"}, 0x50, 64),
]


def _median_us(fn, n: int) -> float:
    return statistics.median(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50_000, help="calls per run (default 50000)")
    add_record_option(ap)
    args = ap.parse_args(argv)
    print(f"{'scheme':<26} {'bytes':>5} {'compute µs':>11} {'J1850 µs':>9} {'ratio':>6}")
    for name, spec, frame_id, length in SCHEMES:
        scheme = parse_scheme(spec, "bench")
        payload = bytes(range(length))
        ours = _median_us(lambda: scheme.compute(frame_id, False, payload, 5), args.n)
        prefix = id_bytes(frame_id, False)
        ref = _median_us(lambda: crc8_j1850(prefix + payload), args.n)
        print(f"{name:<26} {length:>5} {ours:>11.2f} {ref:>9.2f} {ours / ref:>6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(run_recorded(main))
