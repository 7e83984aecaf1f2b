"""Trial recording: folder contents, manifest, log order, formats, crash safety (SIGKILL)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest


from hgs_runtime.configuration.settings import load_config
from hgs_runtime.recording.recorder import (LIVE_COLUMNS, SIM_COLUMNS, default_trial_dir, load_cycles, read_csv_table,
                                sha256_file)
from hgs_runtime.replay import read_log, replay
from hgs_runtime.configuration.params import build_params
from hgs_runtime.core.step import RECORD_FIELDS

from clikit import HGS, hgs as _hgs


def _channel(tag: str) -> str:
    return f"bus.channel={tag}-{uuid.uuid4().hex[:8]}"


@pytest.fixture(scope="module")
def live_trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "live"
    rc = _hgs(["run", "--duration", "3", "--no-status", "--json", "--out", str(out),
                   "--set", _channel("rec"), "--set", "sim.start_offset_m=0.5",
                   "--participant", "p01", "--condition-id", "hg", "--trial", "3"])
    assert rc in (0, 3)  # 3: the run ended in FAULT (a deadline fault of a loaded machine); a trial either way
    return out


def test_live_trial_folder(live_trial):
    for name in ("frames.blf", "cycles.csv", "cycles.parquet", "manifest.json", "config.yaml"):
        assert (live_trial / name).exists(), name
    man = json.loads((live_trial / "manifest.json").read_text())
    assert man["kind"] == "run" and man["complete"] is True
    assert man["ids"] == {"participant": "p01", "condition": "hg", "trial": "3"}
    assert man["rate_hz"] == 120.0
    for key in ("start_utc", "stop_utc", "host", "command_line", "package_version", "git_commit", "summary",
                "config"):
        assert key in man
    assert man["summary"]["cycles"] == man["cycles"]
    cfg = load_config(None)
    assert man["files"]["dbc"]["sha256"] == sha256_file(cfg.protocol.dbc)
    assert man["files"]["config"]["sha256"] == sha256_file(cfg.source)
    assert man["files"]["course"]["sha256"]
    # the CSV: every record field plus the two timing columns, one row per cycle
    header = (live_trial / "cycles.csv").read_text().split("\n", 1)[0].split(",")
    assert tuple(header) == LIVE_COLUMNS == RECORD_FIELDS + ("lateness_s", "compute_s")
    cycles, src = load_cycles(live_trial)
    assert src.endswith("cycles.parquet")
    assert cycles["cycle"].size == man["cycles"] > 300
    assert np.all(np.diff(cycles["cycle"]) >= 1)
    assert np.all(cycles["lateness_s"] >= 0) and np.all(cycles["compute_s"] > 0)
    table = read_csv_table(live_trial / "cycles.csv")
    assert table.num_rows == cycles["cycle"].size
    np.testing.assert_array_equal(np.asarray(table.column("guidance_torque_nm")), cycles["guidance_torque_nm"])


def test_recorded_config_loads(live_trial):
    cfg = load_config(live_trial / "config.yaml")
    build_params(cfg)
    assert Path(cfg.protocol.dbc).is_absolute()


def test_log_order_is_cycle_order(live_trial):
    msgs = list(can.BLFReader(str(live_trial / "frames.blf")))
    cfg = load_config(None)
    p = build_params(cfg)
    cmd, st = p.protocol.command.frame_id, p.protocol.status.frame_id
    sent = [(m.arbitration_id, m.is_rx) for m in msgs if not m.is_rx]
    assert all(i in (cmd, st) for i, _ in sent)
    # per cycle: received frames, then command, then status; the final zero frame last
    kinds = "".join("c" if (not m.is_rx and m.arbitration_id == cmd) else "s" if not m.is_rx else "r"
                    for m in msgs)
    assert kinds.replace("r", "").startswith("cs" * 10)
    assert kinds.rstrip("r").endswith("csc")
    man = json.loads((live_trial / "manifest.json").read_text())
    assert kinds.count("c") == man["cycles"] + 1


def test_default_trial_dir(tmp_path):
    import datetime as dt

    now = dt.datetime(2025, 1, 2, 3, 4, 5)
    assert default_trial_dir(base=tmp_path, now=now).name == "20250102-030405"
    p = default_trial_dir("p 1", "hg", "2", base=tmp_path, now=now)
    assert p.name == "20250102-030405-p_1-hg-2"


def test_partial_csv_line_and_missing_parquet(tmp_path):
    out = tmp_path / "sim"
    assert _hgs(["sim", "--duration", "2", "--no-progress", "--json", "--out", str(out)]) == 0
    header = (out / "cycles.csv").read_text().split("\n", 1)[0].split(",")
    assert tuple(header) == SIM_COLUMNS
    (out / "cycles.parquet").unlink()
    with open(out / "cycles.csv", "a") as f:
        f.write("240,2.0,5,0,0.1")  # a killed recorder's half line
    cycles, src = load_cycles(out)
    assert src.endswith("cycles.csv") and cycles["cycle"].size == 240
    assert (out / "cycles.parquet").exists()  # regenerated


@pytest.mark.parametrize("fmt", ["asc", "log", "mf4"])
def test_formats_round_trip(tmp_path, fmt):
    if fmt == "mf4":
        pytest.importorskip("asammdf")
    out = tmp_path / fmt
    assert _hgs(["sim", "--duration", "4", "--no-progress", "--json", "--out", str(out), "--can-log", fmt,
                     "--set", "sim.start_offset_m=0.4"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["frames"]["file"] == f"frames.{fmt}"
    log = read_log(out / man["frames"]["file"])
    assert log.has_direction and log.damage is None
    cfg = load_config(out / "config.yaml")
    res = replay(build_params(cfg), log)
    cmp_ = res.report["compare"]
    assert cmp_["compared_commands"] == 480 and cmp_["identical"], cmp_
    assert max(abs(r.guidance_torque_nm) for r in res.records) > 0.05


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(HGS + ["run", "--no-status", "--out", str(out), "--set", _channel("kill")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # until the loop has written rows
            csv = out / "cycles.csv"
            if csv.exists() and csv.read_text().count("\n") > 2:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the recorder wrote nothing")
        man = json.loads((out / "manifest.json").read_text())
        time.sleep(2.5)
        t_kill = time.time()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    import datetime as dt

    t_start = dt.datetime.fromisoformat(man["start_utc"]).timestamp()
    assert man["complete"] is False
    # the CSV: readable, whole rows, up to at most ~1 s before the kill
    cycles, _ = load_cycles(out, regenerate=False)
    n = cycles["cycle"].size
    assert n > 0
    last_t = cycles["t_s"][-1]
    assert last_t >= (t_kill - t_start) - 1.0 - 0.8, (last_t, t_kill - t_start)
    # the BLF: python-can reads it, and so does the replay (reporting the unfinished header)
    msgs = list(can.BLFReader(str(out / "frames.blf")))
    assert msgs and msgs[-1].timestamp - msgs[0].timestamp >= last_t - 1.0
    log = read_log(out / "frames.blf")
    assert len(log.frames) == len(msgs)
    assert any("never finalised" in n_ for n_ in log.notes)
    res = replay(build_params(load_config(out / "config.yaml")), log)
    assert res.report["compare"]["identical"]
    assert res.report["cycles"]["count"] >= n - 130
    # the events: whole JSON lines up to the last flush
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert events[0]["event"] == "run_started" and any(e["event"] == "state_changed" for e in events)


# ---------------------------------------------------------------------------
# column types


def test_column_kinds_follow_the_record_annotations():
    """The table types come from CycleRecord's annotations in the pure-Python build (whose
    annotations are postponed, ForwardRefs) as in the compiled one (classes): int fields
    are int columns, bool fields bool columns, the rest and the timing columns float."""
    from hgs_runtime.recording.recorder import column_kinds

    kinds = column_kinds(LIVE_COLUMNS)
    assert kinds["cycle"] == kinds["turn_signal"] == kinds["state"] == kinds["fault"] == "int"
    assert kinds["late"] == kinds["enable"] == kinds["new_vehicle_sample"] == "bool"
    assert kinds["t_s"] == kinds["guidance_torque_nm"] == kinds["lateness_s"] == "float"


def test_int_columns_take_whole_numbers_written_as_floats(tmp_path):
    """An int column reads a whole number written as a float (``0.0``: what the step puts
    in ``turn_signal`` when no signal is mapped to it) as that integer, an empty cell as
    null; a fraction in an int column is an error naming the column."""
    path = tmp_path / "cycles.csv"
    path.write_text("cycle,t_s,turn_signal,late\n0,0.0,0.0,0\n1,0.008333,2,1\n2,0.016667,,0\n")
    table = read_csv_table(path)
    assert str(table.schema.field("turn_signal").type) == "int64"
    assert table.column("turn_signal").to_pylist() == [0, 2, None]
    assert table.column("cycle").to_pylist() == [0, 1, 2]
    assert table.column("late").to_pylist() == [False, True, False]
    path.write_text("cycle,t_s,turn_signal\n0,0.0,1.5\n")
    with pytest.raises(ValueError, match="turn_signal"):
        read_csv_table(path)


def _config_without_turn_signal(folder: Path) -> Path:
    """config/default.yaml without the vehicle.turn_signal mapping, its paths absolute."""
    import yaml

    from hgs_runtime.configuration.settings import config_dir

    base = config_dir()
    data = yaml.safe_load((base / "default.yaml").read_text())
    del data["protocol"]["signals"]["vehicle"]["turn_signal"]
    data["protocol"]["dbc"] = str((base / data["protocol"]["dbc"]).resolve())
    for key in ("plant", "driver"):
        data["sim"][key] = str((base / data["sim"][key]).resolve())
    path = folder / "no-turn-signal.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_trial_without_turn_signal_mapping_is_written_and_analysed(tmp_path, capsys):
    """A config that maps no vehicle.turn_signal records a trial whose cycles.parquet is
    written (its turn_signal column an int column of zeros) and which ``hgs analyze``
    reads (it used to stop at "CSV conversion error to int64: invalid value '0.0'")."""
    config = _config_without_turn_signal(tmp_path)
    out = tmp_path / "trial"
    assert _hgs(["sim", "-c", str(config), "--duration", "2", "--no-progress", "--json", "--out", str(out)]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert "parquet_error" not in man and man["cycles_parquet"] == "cycles.parquet"
    cycles, src = load_cycles(out)
    assert src.endswith("cycles.parquet") and cycles["cycle"].size == 240
    assert cycles["turn_signal"].dtype == np.int64 and not cycles["turn_signal"].any()
    (out / "cycles.parquet").unlink()  # the trial reader's own path: from the CSV
    capsys.readouterr()
    assert _hgs(["analyze", str(out), "--no-plots", "--json", "--out", str(tmp_path / "analysis")]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 1 and rows[0]["cycles"] == 240
