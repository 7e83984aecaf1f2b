#!/usr/bin/env python3
"""Writes hgs_runtime/_codecs.py: the generated codecs of the shipped configs, which the
compiled build compiles with mypyc (see the README, "Compiled build").

    tools/gen_codecs.py           # write it
    tools/gen_codecs.py --check   # exit 1 if it is not current (tests/test_protocol.py checks too)

Run it after changing the shipped DBC, the protocol section of config/default.yaml or
config/hil-vcan.yaml, or the code generator in hgs_runtime/protocol.py; then tools/setup
rebuilds. A layout that is not in the file still works: its codecs run as generated Python.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET = REPO / "hgs_runtime" / "_codecs.py"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only check that the file is current")
    args = ap.parse_args()
    os.environ["HGS_PURE_PYTHON"] = "1"  # the generator needs no compiled module
    sys.path.insert(0, str(REPO))
    from hgs_runtime.protocol import shipped_codecs_module

    text = shipped_codecs_module()
    current = TARGET.read_text() if TARGET.exists() else None
    if args.check:
        if current != text:
            print(f"{TARGET.relative_to(REPO)} is not current: run tools/gen_codecs.py", file=sys.stderr)
            return 1
        print(f"{TARGET.relative_to(REPO)} is current")
        return 0
    if current == text:
        print(f"{TARGET.relative_to(REPO)} unchanged")
    else:
        TARGET.write_text(text)
        print(f"wrote {TARGET.relative_to(REPO)} ({text.count('(check_')} codecs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
