"""Golden trials, recorded before the core was restructured, replay bit-identically.

``tests/data/golden/`` holds two trials recorded at commit 1f9cd20 (see its README): a
live run of the default demo with an experiment host and injected faults, and a
lock-step simulation. Replaying each with its recorded config must give the recorded
command frames byte for byte and every field of every recorded cycle, bit for bit.
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from hgs_runtime.replay import load_trial_config, read_log, replay
from hgs_runtime.configuration.params import build_params
from hgs_runtime.core.step import RECORD_FIELDS

GOLDEN = Path(__file__).parent / "data" / "golden"


def _bits(v) -> object:
    """A value as something compared exactly: a float by its bits (NaN equal to NaN)."""
    if v is None:  # (the cycle table stores a NaN as null)
        return "nan"
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return struct.pack("<d", v) if not math.isnan(v) else "nan"
    return int(v)


@pytest.mark.parametrize("trial", ["live", "sim"])
def test_golden_trial_replays_bit_identically(trial, tmp_path):
    folder = GOLDEN / trial
    # the recorded config names the repository's files relative to the trial folder
    text = (folder / "config.yaml").read_text().replace("../../../../", f"{GOLDEN.parents[2]}/")
    (tmp_path / "config.yaml").write_text(text)
    cfg = load_trial_config(tmp_path / "config.yaml")
    params = build_params(cfg)
    manifest = json.loads((folder / "manifest.json").read_text())
    res = replay(params, read_log(folder / "frames.blf"),
                 shutdown_after_cycle=manifest.get("shutdown_after_cycle"))
    cmp = res.report["compare"]
    assert cmp["identical"], cmp["first_divergence"]
    assert cmp["differing_commands"] == 0 and cmp["compared_commands"] == len(res.records)

    table = pq.read_table(folder / "cycles.parquet").to_pydict()
    assert len(table["cycle"]) == len(res.records)
    for name in RECORD_FIELDS:
        want = [_bits(v) for v in table[name]]
        got = [_bits(getattr(r, name)) for r in res.records]
        assert got == want, f"{trial}: field {name} differs first at row " \
                            f"{next(i for i, (a, b) in enumerate(zip(got, want)) if a != b)}"
