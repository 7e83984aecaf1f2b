"""Replay: identical commands from live and simulated trials, what-ifs, bad input, real-time play."""

from __future__ import annotations

import json
import threading
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest


from hgs_runtime.replay import ConfigMismatch, LogError, load_trial_config, play, read_log, replay
from hgs_runtime.configuration.params import build_params

from cankit import write_blf
from clikit import hgs as _hgs

EPS_ID = 0x110
CMD_ID = 0x100


def _channel(tag: str) -> str:
    return f"{tag}-{uuid.uuid4().hex[:8]}"


def _replay_json(capsys, *argv) -> tuple[int, dict, str]:
    capsys.readouterr()
    rc = _hgs(["replay", *argv, "--json", "--no-progress"])
    cap = capsys.readouterr()
    return rc, (json.loads(cap.out) if cap.out.strip() else {}), cap.err


@pytest.fixture(scope="module")
def live_trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "live"
    rc = _hgs(["run", "--duration", "3", "--no-status", "--json", "--out", str(out),
                   "--set", f"bus.channel={_channel('rp')}", "--set", "sim.start_offset_m=0.5"])
    assert rc in (0, 3)  # 3: the run ended in FAULT (a deadline fault of a loaded machine); a trial either way
    return out


@pytest.fixture(scope="module")
def sim_trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "sim"
    rc = _hgs(["sim", "--duration", "12", "--pulse", "--set", "sim.pulse_start_s=1", "--no-progress",
                   "--json", "--out", str(out)])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def sim_log(sim_trial):
    return read_log(sim_trial / "frames.blf")


@pytest.fixture(scope="module")
def params(sim_trial):
    return build_params(load_trial_config(sim_trial / "config.yaml"))


# -- identical replays ----------------------------------------------------------------


def test_live_trial_replays_to_identical_commands(live_trial, capsys, tmp_path):
    rc, rep, err = _replay_json(capsys, str(live_trial), "--compare", "--out", str(tmp_path / "r"))
    assert rc == 0, err
    cmp_ = rep["compare"]
    man = json.loads((live_trial / "manifest.json").read_text())
    assert cmp_["compared_commands"] == man["cycles"]
    assert cmp_["differing_commands"] == 0 and cmp_["identical"] and cmp_["first_divergence"] is None
    assert cmp_["max_abs_torque_diff_nm"] == 0.0
    assert rep["cycles"]["index_source"] == "status MissedCycles"
    assert rep["cycles"]["final_zero_frame"] is not None
    # every command frame byte-equal, checked here against the raw log as well
    log = read_log(live_trial / "frames.blf")
    recorded = [f.data for i, f in enumerate(log.frames) if not log.rx[i] and f.arbitration_id == CMD_ID][:-1]
    res = replay(build_params(load_trial_config(live_trial / "config.yaml")), log,
                 shutdown_after_cycle=man["shutdown_after_cycle"])  # a timed run ramps out at its end
    assert res.commands == recorded
    # the recomputed records equal the recorded ones (timing columns aside)
    from hgs_runtime.recording.recorder import load_cycles

    rec, _ = load_cycles(live_trial)
    again, _ = load_cycles(tmp_path / "r")
    np.testing.assert_array_equal(rec["cycle"], again["cycle"])
    np.testing.assert_array_equal(rec["guidance_torque_nm"], again["guidance_torque_nm"])
    np.testing.assert_array_equal(rec["late"], again["late"])
    assert np.max(np.abs(rec["guidance_torque_nm"])) > 0.01


def test_sim_trial_replays_identically(sim_trial, capsys):
    rc, rep, _ = _replay_json(capsys, str(sim_trial), "--compare", "--no-out")
    assert rc == 0 and rep["compare"]["identical"] and rep["compare"]["compared_commands"] == 1440
    assert rep["warnings"] == []


def test_what_if_k1_doubled_gives_larger_torques(sim_trial, capsys, sim_log, params):
    base = replay(params, sim_log)
    rc, rep, err = _replay_json(capsys, str(sim_trial), "--compare", "--no-out", "--set", "guidance.gains.k1=0.5")
    assert rc == 0
    cmp_ = rep["compare"]
    assert not cmp_["identical"] and cmp_["differing_commands"] > 100
    fd = cmp_["first_divergence"]
    assert abs(fd["replayed_torque_nm"]) > abs(fd["recorded_torque_nm"])
    assert cmp_["max_abs_torque_diff_nm"] > 0.05
    cfg = load_trial_config(sim_trial / "config.yaml", None, ["guidance.gains.k1=0.5", "preset=null"])
    doubled = replay(build_params(cfg), sim_log)
    t0 = np.array([r.torque_raw_nm for r in base.records])
    t1 = np.array([r.torque_raw_nm for r in doubled.records])
    # the same inputs (recorded frames, open loop): the raw guidance torque scales with K1
    np.testing.assert_allclose(t1, 2.0 * t0, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs([r.guidance_torque_nm for r in doubled.records])) > \
        1.5 * np.max(np.abs([r.guidance_torque_nm for r in base.records]))
    # the preset what-if does the same
    rc, rep2, _ = _replay_json(capsys, str(sim_trial), "--compare", "--no-out", "--preset", "hg-strong")
    assert rep2["compare"]["differing_commands"] == cmp_["differing_commands"]


def test_set_preset_merges_the_preset(sim_trial, capsys):
    """``--set preset=NAME`` on replay merges that preset's values, as ``--preset NAME``
    does (bug: it only relabelled the run and kept the recorded K1)."""
    cfg = load_trial_config(sim_trial / "config.yaml", None, ["preset=hg-strong"])
    assert cfg.preset == "hg-strong" and cfg.guidance.gains.k1 == 0.5
    rc, by_set, _ = _replay_json(capsys, str(sim_trial), "--compare", "--no-out", "--set", "preset=hg-strong")
    rc2, by_option, _ = _replay_json(capsys, str(sim_trial), "--compare", "--no-out", "--preset", "hg-strong")
    assert rc == rc2 == 0
    assert by_set["config"]["preset"] == by_option["config"]["preset"] == "hg-strong"
    assert by_set["compare"]["differing_commands"] == by_option["compare"]["differing_commands"] > 100


def test_chosen_preset_is_not_warned_about(sim_trial, capsys):
    """A preset the user chose (``--preset`` or ``--set preset=``) differs from the recorded
    one on purpose: no warning that the preset file differs; without --preset the
    recorded preset is kept and nothing is reported either."""
    for extra in (["--preset", "hg-strong"], ["--set", "preset=hg-strong"], []):
        rc, rep, err = _replay_json(capsys, str(sim_trial), "--no-out", *extra)
        assert rc == 0
        assert not any("preset" in w for w in rep["warnings"]), (extra, rep["warnings"])
        assert "preset" not in err, extra
    assert rep["config"]["preset"] == "hg-normal"  # the recorded preset's name, its values not merged again


def test_preset_that_differs_unasked_is_warned_about(sim_trial, tmp_path, capsys):
    """A config whose preset differs from the recorded one without the user choosing it on
    the command line (here: another config file) is still warned about."""
    import yaml

    d = yaml.safe_load((sim_trial / "config.yaml").read_text())
    d["preset"] = "hg-strong"
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump(d))
    rc, rep, err = _replay_json(capsys, str(sim_trial), "--config", str(other), "--no-out")
    assert rc == 0 and any("the preset file differs" in w for w in rep["warnings"])
    assert "preset file differs" in err


def test_recorded_values_over_a_preset_are_kept(tmp_path, capsys):
    """A run recorded with ``--set`` over one of its preset's values replays with the
    recorded value (the recorded config is not merged with its preset file again)."""
    out = tmp_path / "k1"
    assert _hgs(["sim", "--duration", "4", "--no-progress", "--json", "--out", str(out),
                 "--set", "guidance.gains.k1=0.3"]) == 0
    cfg = load_trial_config(out / "config.yaml")
    assert cfg.preset == "hg-normal" and cfg.guidance.gains.k1 == 0.3
    rc, rep, _ = _replay_json(capsys, str(out), "--compare", "--no-out")
    assert rc == 0 and rep["compare"]["identical"] and rep["compare"]["compared_commands"] > 400


# -- bad input ------------------------------------------------------------------------


def test_truncated_blf(sim_trial, tmp_path, capsys, params, sim_log):
    data = (sim_trial / "frames.blf").read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = read_log(cut)
    assert log.damage and log.damage.startswith("truncated")
    assert 0 < len(log.frames) < len(sim_log.frames)
    assert log.damage_offset is not None and log.bytes_read <= len(data) * 0.6
    assert list(log.frames) == list(sim_log.frames[: len(log.frames)])  # read up to the damage
    rc, rep, err = _replay_json(capsys, str(cut), "--config", str(sim_trial / "config.yaml"), "--compare",
                                "--no-out")
    assert rc == 0
    assert rep["log"]["complete"] is False and rep["log"]["frames"] == len(log.frames)
    assert "damaged log: truncated" in err and "bytes" in err
    assert rep["compare"]["identical"]


def test_corrupted_blf(sim_trial, tmp_path, params):
    data = bytearray((sim_trial / "frames.blf").read_bytes())
    # the second container: damage its compressed data
    first = data.index(b"LOBJ", 144)
    size = int.from_bytes(data[first + 8:first + 12], "little")
    second = first + size + size % 4
    assert data[second:second + 4] == b"LOBJ"
    for i in range(second + 40, second + 80):
        data[i] ^= 0x5A
    bad = tmp_path / "corrupt.blf"
    bad.write_bytes(bytes(data))
    log = read_log(bad)
    assert log.damage.startswith("corrupt") and log.damage_offset == second
    assert len(log.frames) > 1000
    rep = replay(params, log).report
    assert any("damaged log: corrupt" in w for w in rep["warnings"])


def test_unreadable_logs(tmp_path, capsys):
    junk = tmp_path / "junk.blf"
    junk.write_bytes(b"not a log at all" * 10)
    with pytest.raises(LogError):
        read_log(junk)
    rc, _, err = _replay_json(capsys, str(junk))
    assert rc == 1 and "not a BLF file" in err
    rc, _, err = _replay_json(capsys, str(tmp_path / "missing.blf"))
    assert rc == 1 and "no such file" in err


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("hgs replay: error: "), err
    assert "Traceback" not in err
    return lines[0][len("hgs replay: error: "):]


def test_unsupported_file_type_is_a_clear_error(sim_trial, capsys):
    """A file that is no log the replay reads (a trial's cycles.csv) is a one-line error
    naming the file and the supported kinds, exit status 1 (bug: a raw ``ValueError: too
    many values to unpack`` from python-can's CSV reader)."""
    rc, _, err = _replay_json(capsys, str(sim_trial / "cycles.csv"))
    msg = _one_error_line(err)
    assert rc == 1
    assert msg.startswith(f"{sim_trial / 'cycles.csv'}: unsupported file type: expected ")
    assert all(k in msg for k in (".blf", ".asc", ".log", ".mf4")) and msg.endswith("got '.csv'")
    assert "too many values" not in err


@pytest.mark.parametrize("suffix", [".asc", ".log"])
def test_binary_text_log_is_a_clear_error(tmp_path, capsys, suffix):
    """A text log (ASC, candump) holding binary data is an error naming the file and what
    is wrong, exit status 1 (bug: a raw ``UnicodeDecodeError`` text)."""
    junk = tmp_path / f"junk{suffix}"
    junk.write_bytes(bytes([0x8E, 0xFF, 0x00, 0x41]) * 500)
    with pytest.raises(LogError, match="not text at byte 0"):
        read_log(junk)
    rc, _, err = _replay_json(capsys, str(junk))
    msg = _one_error_line(err)
    assert rc == 1 and msg.startswith(f"{junk}: unreadable ")
    assert "not text at byte 0: expected" in msg and "got the byte 0x8E" in msg
    assert "UnicodeDecodeError" not in err and "codec can't decode" not in err


def test_candump_log_with_a_garbage_line_is_read_up_to_it(sim_log, tmp_path, capsys, params):
    """A candump log is read up to a line that is not a frame, as a damaged BLF is: the
    frames before it replay, the damage names the line (a log that starts with one is an
    error naming the file, the line and what a frame looks like)."""
    lines = [f"({f.timestamp:.6f}) can0 {f.arbitration_id:03X}#{f.data.hex().upper()} {'R' if sim_log.rx[i] else 'T'}\n"
             for i, f in enumerate(sim_log.frames)]
    path = tmp_path / "garbage.log"
    path.write_text("".join(lines[:3000]) + "@@ not a frame @@\n" + "".join(lines[3000:]))
    log = read_log(path)
    assert len(log.frames) == 3000
    assert [f[:5] for f in log.frames] == [f[:5] for f in sim_log.frames[:3000]]  # (time stamps: 6 decimals)
    assert log.damage == "line 3001 is not a frame: expected '(timestamp) channel ID#data', got '@@ not a frame @@'"
    rep = replay(params, log).report
    assert any(w.startswith("damaged log: line 3001 is not a frame") for w in rep["warnings"])
    bad = tmp_path / "text.log"
    bad.write_text("hello world\n" + "".join(lines[:10]))
    rc, _, err = _replay_json(capsys, str(bad))
    assert rc == 1 and _one_error_line(err) == (f"{bad}: unreadable candump log: line 1 is not a frame: "
                                                "expected '(timestamp) channel ID#data', got 'hello world'")


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".mf4"])
def test_empty_file_says_empty(tmp_path, capsys, suffix):
    """An empty log file is reported as an empty file (bug: "no LOGG header" for a BLF)."""
    empty = tmp_path / f"empty{suffix}"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="empty file"):
        read_log(empty)
    rc, _, err = _replay_json(capsys, str(empty))
    msg = _one_error_line(err)
    assert rc == 1 and msg.startswith(f"{empty}: empty file: expected a")
    assert msg.endswith("log, got 0 bytes") and "LOGG" not in msg


def test_error_wording(tmp_path, sim_trial, capsys):
    """Every error about a log reads "FILE: what: expected ..., got ..." (only a missing
    path is just "FILE: no such file or folder"), "expected" once, no doubled word."""
    import re

    (tmp_path / "short.blf").write_bytes(b"LOGG" + bytes(20))
    (tmp_path / "junk.blf").write_bytes(b"not a log at all" * 10)
    (tmp_path / "empty.asc").write_bytes(b"")
    (tmp_path / "nothing.asc").write_text("date Mon Jan 1 00:00:00.000 am 2024\nbase hex  timestamps absolute\n")
    (tmp_path / "folder").mkdir()
    (tmp_path / "noext").write_bytes(b"x")
    for name in ("short.blf", "junk.blf", "empty.asc", "nothing.asc", "folder", "noext", "missing.blf"):
        path = tmp_path / name
        rc, _, err = _replay_json(capsys, str(path))
        msg = _one_error_line(err)
        assert rc == 1 and msg.startswith(f"{path}: "), msg
        what = msg[len(f"{path}: "):]
        assert not re.search(r"\b(\w+) \1\b", what), msg
        if name == "missing.blf":
            assert what == "no such file or folder"
            continue
        assert re.fullmatch(r"[a-z][^:]*: expected .+, got .+", what), msg
        assert what.count("expected") == 1, msg


def test_backwards_and_jumping_timestamps(sim_log, tmp_path, params):
    def edit(i, m):
        if i == 500:
            m.timestamp -= 0.1
        if i >= 3000:
            m.timestamp += 2.0  # a 2 s jump
        return m

    log = read_log(write_blf(tmp_path / "ts.blf", sim_log, edit=edit))
    rep = replay(params, log).report
    ts = rep["timestamps"]
    assert ts["backwards"] == 1 and ts["first_backwards"]["frame"] == 500
    assert ts["jumps"] == 1 and ts["first_jump"]["frame"] == 3000 and abs(ts["first_jump"]["gap_s"] - 2.0) < 0.01
    assert any("backwards" in w for w in rep["warnings"]) and any("jump" in w for w in rep["warnings"])
    assert rep["compare"]["identical"]  # the cycle index comes from the status frames


def test_unknown_ids_are_counted(sim_log, tmp_path, params):
    def edit(i, m):
        if i % 50 == 0:
            return [m, can.Message(timestamp=m.timestamp, arbitration_id=0x7AB, is_extended_id=False, data=b"\x01\x02",
                                                            is_rx=True)]
        return m

    log = read_log(write_blf(tmp_path / "unknown.blf", sim_log, edit=edit))
    rep = replay(params, log).report
    n = len(range(0, len(sim_log.frames), 50))
    assert rep["ids"]["unknown"] == {"0x7AB": n} and rep["ids"]["unknown_frames"] == n
    assert rep["compare"]["identical"]
    assert any("0x7AB" in w for w in rep["warnings"])


def test_missing_steering_frames_fault(sim_log, tmp_path, params):
    log = read_log(write_blf(tmp_path / "nosteer.blf", sim_log,
                              edit=lambda i, m: None if m.arbitration_id == EPS_ID and m.timestamp - sim_log.ts[0] > 5.0
                              else m))
    res = replay(params, log)
    faults = res.report["faults"]
    assert "STEERING_STALE" in faults
    first = faults["STEERING_STALE"]["first_cycle"]
    assert 600 < first <= 605
    assert any("STEERING_STALE" in w for w in res.report["warnings"])
    # after the fault the replayed command is zero torque, where the recording had guidance
    assert all(r.guidance_torque_nm == 0.0 for r in res.records[first:])


def test_error_frame_in_log_is_a_bus_error(sim_log, tmp_path, params):
    def edit(i, m):
        if i == 2000:
            return [m, can.Message(timestamp=m.timestamp, is_error_frame=True, arbitration_id=0, dlc=0, is_rx=True)]
        return m

    log = read_log(write_blf(tmp_path / "err.blf", sim_log, edit=edit))
    assert sum(f.is_error_frame for f in log.frames) == 1
    faults = replay(params, log).report["faults"]
    assert "BUS_ERROR" in faults


def test_config_that_does_not_match_the_log(sim_trial, sim_log, tmp_path, capsys, params):
    # (a) a log without any of the config's input IDs: an error, exit status 2
    only = read_log(write_blf(tmp_path / "foreign.blf", sim_log,
                               edit=lambda i, m: can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id + 0x400, is_extended_id=False,
                                                             data=m.data, is_rx=m.is_rx)))
    with pytest.raises(ConfigMismatch):
        replay(params, only)
    rc, _, err = _replay_json(capsys, str(tmp_path / "foreign.blf"), "--config", str(sim_trial / "config.yaml"))
    assert rc == 2 and "does not match the log" in err
    # (b) most frames rejected (their CRC does not fit): a warning
    def bad_crc(i, m):
        if m.is_rx:
            d = bytearray(m.data)
            d[7] ^= 0xFF
            m.data = d
        return m

    rep = replay(params, read_log(write_blf(tmp_path / "crc.blf", sim_log, edit=bad_crc))).report
    assert any("rejected" in w for w in rep["warnings"]) and rep["config"]["rejected_frames"] > 1000
    # (c) files that differ from the recorded ones (another course)
    cfg_text = (sim_trial / "config.yaml").read_text()
    other = tmp_path / "other.yaml"
    import yaml

    d = yaml.safe_load(cfg_text)
    d["course"] = "study2"
    d["preset"] = None
    other.write_text(yaml.safe_dump(d))
    rc, rep, err = _replay_json(capsys, str(sim_trial), "--config", str(other), "--compare", "--no-out")
    assert rc == 0 and "course file differs" in err
    # (d) a config that does not load: exit 2
    rc, _, err = _replay_json(capsys, str(sim_trial), "--set", "limits.max_torque_nm=-1")
    assert rc == 2 and "config error" in err


def test_log_without_direction_flags(sim_log, tmp_path, params):
    path = tmp_path / "candump.log"
    with open(path, "w") as f:  # candump -l style: no R/T column
        for fr in sim_log.frames:
            f.write(f"({fr.timestamp:.6f}) can0 {fr.arbitration_id:03X}#{fr.data.hex().upper()}\n")
    log = read_log(path)
    assert not log.has_direction
    rep = replay(params, log).report
    assert rep["compare"]["identical"] and rep["compare"]["compared_commands"] == 1440
    assert any("no direction flags" in w for w in rep["warnings"])


def test_foreign_command_frames_fault(sim_log, tmp_path, params):
    def edit(i, m):
        if i == 3000:  # a second controller's command, received by the runtime
            return [m, can.Message(timestamp=m.timestamp, arbitration_id=CMD_ID, is_extended_id=False,
                                   data=bytes(8), is_rx=True)]
        return m

    rep = replay(params, read_log(write_blf(tmp_path / "second.blf", sim_log, edit=edit))).report
    assert "FOREIGN_COMMAND" in rep["faults"]
    assert rep["compare"]["compared_commands"] == 1440


def test_fallback_to_timestamps_without_status(sim_log, tmp_path, params):
    log = read_log(write_blf(tmp_path / "nostatus.blf", sim_log,
                              edit=lambda i, m: None if m.arbitration_id == 0x310 else m))
    rep = replay(params, log).report
    assert rep["cycles"]["index_source"].startswith("command time stamps")
    # the status frames are gone, but the commands are all there and still identical
    assert rep["compare"]["identical"] and rep["compare"]["compared_commands"] == 1440


# -- real-time playback -----------------------------------------------------------------


def test_realtime_playback_timing(sim_trial, capsys):
    ch = _channel("play")
    observer = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    got: list = []
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            m = observer.recv(0.05)
            if m is not None:
                got.append((time.perf_counter(), m))

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    try:
        rc, stats, _ = _replay_json(capsys, str(sim_trial), "--realtime", "--speed", "10", "--interface", "virtual",
                                    "--channel", ch)
        time.sleep(0.1)
    finally:
        stop.set()
        th.join(2)
        observer.shutdown()
    assert rc == 0
    log = read_log(sim_trial / "frames.blf")
    rx = [f for i, f in enumerate(log.frames) if log.rx[i]]
    assert stats["frames_sent"] == len(rx) == len(got)  # only what the runtime received
    assert all(m.arbitration_id != CMD_ID for _, m in got)
    t_obs = np.array([t for t, _ in got]) - got[0][0]
    t_exp = (np.array([f.timestamp for f in rx]) - rx[0].timestamp) / 10.0
    err = t_obs - t_exp
    assert abs(err[-1]) < 0.05  # no drift over the log (1.2 s of playing)
    assert np.median(np.abs(err - np.median(err))) < 0.005
    assert abs(stats["wall_duration_s"] - t_exp[-1]) < 0.05


def test_play_keeps_pauses_scaled(sim_log, tmp_path):
    def edit(i, m):
        if i >= 100:
            m.timestamp += 1.0  # a 1 s pause
        return m

    log = read_log(write_blf(tmp_path / "pause.blf", sim_log, edit=edit))
    log.frames, log.rx = log.frames[:200], log.rx[:200]
    log.ts = log.ts[:200]
    ch = _channel("pause")
    bus = can.Bus(interface="virtual", channel=ch)
    obs = can.Bus(interface="virtual", channel=ch)
    try:
        stats = play(log, bus, speed=4.0, all_frames=True)
        times = []
        while (m := obs.recv(0)) is not None:
            times.append(m.timestamp)
    finally:
        bus.shutdown()
        obs.shutdown()
    assert stats["frames_sent"] == 200 == len(times)
    gap = times[100] - times[99]
    assert 0.24 <= gap < 0.28  # (1 s + at most 1/120 s) / 4


def test_sigterm_stopped_run_replays_identically(tmp_path, capsys):
    import signal
    import subprocess
    import sys

    out = tmp_path / "term"
    proc = subprocess.Popen([sys.executable, "-m", "hgs_runtime.cli", "run", "--no-status", "--out", str(out),
                             "--set", f"bus.channel={_channel('term')}", "--set", "sim.start_offset_m=0.5"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            csv = out / "cycles.csv"
            if csv.exists() and csv.read_text().count("\n") > 2:
                break
            time.sleep(0.05)
        time.sleep(2.0)  # into the guidance (ramp-in 1 s)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) in (130, 3)  # 3: ended in FAULT (a loaded machine); replayable either way
    finally:
        if proc.poll() is None:
            proc.kill()
    man = json.loads((out / "manifest.json").read_text())
    assert man["complete"] and man["shutdown_after_cycle"] is not None
    rc, rep, err = _replay_json(capsys, str(out), "--compare", "--no-out")
    assert rc == 0, err
    assert rep["compare"]["identical"], rep["compare"]
    assert rep["compare"]["compared_commands"] == man["cycles"]
    from hgs_runtime.recording.recorder import load_cycles
    from hgs_runtime.core.supervisor import State

    cyc, _ = load_cycles(out)
    after = cyc["cycle"] > man["shutdown_after_cycle"]
    assert after.any() and set(cyc["state"][after].tolist()) <= {int(State.RAMP_OUT), int(State.STANDBY),
                                                                  int(State.FAULT)}


def test_blf_reader_gives_what_python_can_reads(sim_trial, tmp_path):
    """The replay's own BLF reader (numpy for runs of plain CAN messages, object by object
    otherwise) against python-can's reader, frame by frame, on a log with extended IDs,
    short frames, error frames and both directions mixed in."""
    def edit(i, m):
        if i % 97 == 5:
            return [m, can.Message(timestamp=m.timestamp, arbitration_id=0x1ABCDE01, is_extended_id=True,
                                   data=bytes([i % 256, 0, 0]), is_rx=False)]
        if i % 1013 == 7:
            return [m, can.Message(timestamp=m.timestamp, is_error_frame=True, arbitration_id=0x4, data=bytes(8))]
        if i % 211 == 3:
            m.data, m.dlc = bytes(m.data[:2]) + b"\x00", 3  # a short frame ending in a zero byte
        return m

    # the source frames come from python-can's reader too: nothing here passes through ours first
    source = list(can.LogReader(str(sim_trial / "frames.blf")))
    path = tmp_path / "mixed.blf"
    with can.BLFWriter(str(path)) as w:
        for i, m in enumerate(source):
            out = edit(i, m)
            for o in (out if isinstance(out, list) else [out]):
                w.on_message_received(o)
    ours = read_log(path)
    assert ours.damage is None
    theirs = list(can.LogReader(str(path)))
    assert len(ours.frames) == len(theirs) > len(source)
    for i, (f, m) in enumerate(zip(ours.frames, theirs)):
        assert (f.arbitration_id, bytes(f.data), f.dlc, f.is_extended_id, f.is_error_frame) == (
            m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id, m.is_error_frame), i
        assert f.timestamp == m.timestamp and ours.ts[i] == m.timestamp, i
        assert ours.rx[i] == (1 if m.is_rx else 0), i
    assert sum(1 for f in ours.frames if f.is_extended_id) == sum(1 for m in theirs if m.is_extended_id) > 0
    assert sum(1 for f in ours.frames if not f.is_extended_id) > len(source) // 2
    assert any(f.is_error_frame for f in ours.frames)
    # and the unedited log: runs of whole 8-byte frames only
    plain = read_log(sim_trial / "frames.blf")
    original = list(can.LogReader(str(sim_trial / "frames.blf")))  # (edit changed the source's messages)
    assert all(m.dlc == 8 for m in original)
    assert [(f.arbitration_id, bytes(f.data), f.dlc, f.is_extended_id, f.timestamp) for f in plain.frames] == [
        (m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id, m.timestamp) for m in original]
    assert all(type(f.data) is bytes for f in plain.frames[:50])


def test_frames_carry_every_field_of_frame(sim_log, tmp_path):
    """Every frame a reader makes is a whole ``Frame`` (every field, in its order), its
    direction in ``is_rx``: BLF runs read with numpy, BLF objects read one by one (error
    frames, extended ids, short frames) and python-can's text readers alike."""
    from hgs_runtime.core.frames import Frame

    def edit(i, m):
        if i % 97 == 5:
            return [m, can.Message(timestamp=m.timestamp, arbitration_id=0x1ABCDE01, is_extended_id=True,
                                   data=bytes([1, 2, 3]), is_rx=False)]
        if i % 1013 == 7:
            return [m, can.Message(timestamp=m.timestamp, is_error_frame=True, arbitration_id=0x4, data=bytes(8))]
        return m

    candump = tmp_path / "frames.log"
    candump.write_text("".join(f"({f.timestamp:.6f}) can0 {f.arbitration_id:03X}#{f.data.hex().upper()} "
                               f"{'R' if sim_log.rx[i] else 'T'}\n" for i, f in enumerate(sim_log.frames[:500])))
    for log in (sim_log, read_log(write_blf(tmp_path / "mixed.blf", sim_log, edit=edit)), read_log(candump)):
        assert all(type(f) is Frame and len(f) == len(Frame._fields) for f in log.frames), log.path
        assert [f.is_rx for f in log.frames] == [bool(r) for r in log.rx], log.path
        assert any(not f.is_rx for f in log.frames), log.path


def test_a_replay_names_each_recorded_file_that_differs_now(tmp_path):
    """The warnings of a replay compare every file the trial's start-up read (the unit profile
    too) with the one the replay's config reads; a preset the user chose is not compared, nor
    the plant and driver files (a replay simulates nothing)."""
    from hgs_runtime.configuration.settings import load_config
    from hgs_runtime.configuration.startup import sources_of
    from hgs_runtime.recording.recorder import file_hashes
    from hgs_runtime.replay import hash_warnings

    repo = Path(__file__).resolve().parents[1]
    unit = tmp_path / "unit.yaml"
    unit.write_text((repo / "config/units/reference.yaml").read_text().replace(
        "dbc: ../../dbc/hgs_eps.dbc", f"dbc: {repo / 'dbc/hgs_eps.dbc'}"))
    cfg = load_config(None, overrides=[f"unit={unit}"])
    manifest = {"files": file_hashes(sources_of(cfg, simulated=True))}
    assert {"unit", "plant", "driver", "preset"} <= set(manifest["files"])
    assert hash_warnings(manifest, cfg) == []

    unit.write_text(unit.read_text() + "# changed after the trial\n")
    manifest["files"]["plant"]["sha256"] = "0" * 64  # not compared: a replay reads no plant
    manifest["files"]["preset"]["sha256"] = "1" * 64
    said = hash_warnings(manifest, cfg)
    assert len(said) == 2
    assert said[0].startswith(f"the unit file differs from the one the trial was recorded with ({unit}")
    assert said[1].startswith("the preset file differs")
    assert hash_warnings(manifest, cfg, preset_chosen=True) == said[:1]

    manifest["files"]["dbc_2"] = {"path": "/elsewhere/vendor.dbc", "sha256": "2" * 64}
    assert hash_warnings(manifest, cfg, preset_chosen=True)[-1] == (
        "the recorded dbc_2 file /elsewhere/vendor.dbc is not part of this config")
