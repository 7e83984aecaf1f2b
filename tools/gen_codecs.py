#!/usr/bin/env python3
"""Writes hgs_runtime/_codecs.py: the generated codecs of the shipped configs, which the
compiled build compiles with mypyc (see docs/development.md, "Compiled build").

    tools/gen_codecs.py           # write it
    tools/gen_codecs.py --check   # exit 1 if it is not current (tests/test_protocol.py checks too)

Run it after changing the shipped DBC, the protocol section of config/default.yaml or
config/hil-vcan.yaml, or the code generator in hgs_runtime/protocol/codegen.py; then
tools/setup rebuilds. A layout that is not in the file still works: its codecs run as
generated Python.

This tool imports the library (after choosing its pure-Python variant: the generator needs
no compiled module); the library never imports this tool.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET = REPO / "hgs_runtime" / "_codecs.py"
SHIPPED_CONFIGS = ("default.yaml", "hil-vcan.yaml")  # in config/

# The head of the module: the names a generated codec uses besides builtins, as
# hgs_runtime.protocol.exec_codec gives them to a source run through exec.
_HEADER = [
    '"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). Generated codecs: do not edit.',
    "",
    "The codecs of the shipped configs, compiled by the compiled build.",
    "",
    f"Written by tools/gen_codecs.py from {', '.join('config/' + n for n in SHIPPED_CONFIGS)}:",
    "the source of each message's check and encode (hgs_runtime.protocol.codec_source), one",
    "pair of functions per source, named by its hash. hgs_runtime.protocol takes a codec from",
    "CODECS when the compiled build is in use and holds that exact source; any other layout",
    'runs its source through exec."""',
    "",
    "from typing import Any, Final, Sequence",
    "",
    "from mypy_extensions import i64",
    "",
    "from .protocol.integrity import J1850_TABLE, RejectReason",
    "",
    "R_NONE: Final = RejectReason.NONE",
    "R_DLC: Final = RejectReason.DLC",
    "R_CRC: Final = RejectReason.CRC",
    "R_RANGE: Final = RejectReason.RANGE",
    "T: Final = J1850_TABLE",
    "",
]


def shipped_sources() -> list[tuple[str, str, str]]:
    """(key, message name, source) of every distinct codec source of the shipped configs,
    by message name, then key."""
    from hgs_runtime.configuration.settings import config_dir, load_config
    from hgs_runtime.protocol import codec_key
    from hgs_runtime.configuration.params import load_protocol

    sources: dict[str, tuple[str, str]] = {}  # key -> (message name, source)
    for name in SHIPPED_CONFIGS:
        proto = load_protocol(load_config(str(config_dir() / name)))
        for codec in proto.by_id().values():
            sources.setdefault(codec_key(codec.source), (codec.name, codec.source))
    ordered = sorted(sources.items(), key=lambda kv: (kv[1][0], kv[0]))
    return [(key, mname, src) for key, (mname, src) in ordered]


def shipped_codecs_module() -> str:
    """The text of ``hgs_runtime/_codecs.py`` for the configs in :data:`SHIPPED_CONFIGS`."""
    sources = shipped_sources()
    out = list(_HEADER)
    for key, mname, src in sources:
        out += ["", f"# {mname}",
                src.replace("def check(", f"def check_{key}(").replace("def encode(", f"def encode_{key}(")]
    out += ["", "CODECS: Final = {"]
    out += [f'    "{key}": (check_{key}, encode_{key}),  # {mname}' for key, mname, _ in sources]
    out.append("}")
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only check that the file is current")
    args = ap.parse_args()
    os.environ["HGS_PURE_PYTHON"] = "1"  # before the package is imported: no compiled module
    sys.path.insert(0, str(REPO))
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
