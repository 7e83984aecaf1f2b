"""Telemetry from the runs that step faster than real time: ``hgs sim --telemetry`` and ``hgs replay
--telemetry`` send every cycle's record, in cycle order, paced to ``--speed`` times real time
(hgs_runtime.live.telemetry.Paced); without the option they open no socket."""

from __future__ import annotations

import csv
import json
import socket

import pytest
from clikit import hgs

from hgs_runtime.cli import build_parser
from hgs_runtime.live import telemetry
from hgs_runtime.live.telemetry import Paced, recorded_outputs
from hgs_runtime.monitor.intake import FIELDS, judge

SPEED = 4.0  # a second of driving in a quarter of a second


@pytest.fixture
def listener():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    yield sock
    sock.close()


def received(sock) -> list[bytes]:
    out = []
    sock.settimeout(0.5)
    try:
        while True:
            out.append(sock.recv(65536))
    except socket.timeout:
        pass
    return out


def as_the_monitor_takes_them(datagrams: list[bytes]) -> list[dict]:
    """Each datagram judged by the monitor's intake: every one accepted, every field kept."""
    records = []
    for data in datagrams:
        verdict, record = judge(data)
        assert verdict == "ok", data[:200]
        sent = {name for name, value in json.loads(data).items() if value is not None}  # null: not known
        assert sent <= set(FIELDS) and set(record) == sent
        records.append(record)
    return records


def simulated_trial(folder) -> None:
    assert hgs(["sim", "--duration", "2", "--no-progress", "--json", "--out", str(folder)]) == 0


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


class Rec:
    def __init__(self, k: int, missed: int = 0) -> None:
        self.cycle, self.t_s, self.missed = k, k / 120, missed


def test_paced_sends_each_cycle_when_its_time_is_due_at_the_speed_asked():
    clock, sent = FakeClock(), []
    paced = Paced(lambda rec, out, timing: sent.append((rec.cycle, clock.now, timing)), speed=2.0,
                  clock=clock, sleep=clock.sleep)
    for k in range(10, 14):
        paced(Rec(k, missed=k % 2), None)
    # the first at once, then every 1/120 s of the run's time in 1/240 s of the clock's
    assert [k for k, _, _ in sent] == [10, 11, 12, 13]
    assert [now - 100.0 for _, now, _ in sent] == pytest.approx([0.0, 1 / 240, 2 / 240, 3 / 240])
    assert [timing for _, _, timing in sent] == [(0.0, 0.0, 0), (0.0, 0.0, 1), (0.0, 0.0, 0), (0.0, 0.0, 1)]


def test_paced_sends_a_record_that_is_due_already_at_once_with_its_lateness():
    clock, sent = FakeClock(), []
    paced = Paced(lambda rec, out, timing: sent.append((rec.cycle, timing[0])), clock=clock, sleep=clock.sleep)
    paced(Rec(0), None)
    clock.now += 0.5  # the run held up for half a second
    paced(Rec(1), None)
    paced(Rec(120), None)  # due at 1 s: waits again
    assert sent[1] == (1, pytest.approx(0.5 - 1 / 120))
    assert clock.slept == [pytest.approx(0.5)]
    assert sent[2] == (120, 0.0)
    with pytest.raises(ValueError, match="speed"):
        Paced(lambda *a: None, speed=0.0)


def test_a_simulation_sends_every_cycle_in_order_at_its_pace(listener, capsys):
    port = listener.getsockname()[1]
    assert hgs(["sim", "--duration", "1", "--no-record", "--no-progress", "--json", "--telemetry", str(port),
                "--speed", str(SPEED), "--set", "sim.pulse_start_s=0.2"]) == 0
    summary = json.loads(capsys.readouterr().out)
    records = as_the_monitor_takes_them(received(listener))
    assert summary["cycles"] == 120 and summary["telemetry_sent"] == 120 and summary["telemetry_dropped"] == 0
    assert [r["k"] for r in records] == list(range(120))
    assert [r["t"] for r in records] == pytest.approx([k / 120 for k in range(120)], abs=1e-6)
    assert {r["state"] for r in records} >= {"RAMP_IN"} and records[-1]["speed"] > 10.0
    assert all(len(r["terms"]) == 4 and len(r["pose"]) == 3 for r in records)
    # paced: the last cycle went out no sooner than its time at SPEED after the first
    assert records[-1]["wall"] - records[0]["wall"] >= 0.95 * (119 / 120) / SPEED


def test_a_simulation_sends_the_cycles_it_recorded(listener, tmp_path, capsys):
    port = listener.getsockname()[1]
    folder = tmp_path / "trial"
    assert hgs(["sim", "--duration", "1", "--no-progress", "--json", "--out", str(folder), "--telemetry", str(port),
                "--speed", "20"]) == 0
    capsys.readouterr()
    records = as_the_monitor_takes_them(received(listener))
    with (folder / "cycles.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(records) == 120
    for row, r in zip(rows, records):
        assert int(row["cycle"]) == r["k"]
        assert float(row["guidance_torque_nm"]) == pytest.approx(r["cmd"], abs=1e-5)
        assert float(row["e_y_m"]) == pytest.approx(r["e_y"], abs=1e-5)


def test_a_replay_sends_every_cycle_in_order_at_its_pace(listener, tmp_path, capsys):
    folder = tmp_path / "trial"
    simulated_trial(folder)
    capsys.readouterr()
    port = listener.getsockname()[1]
    assert hgs(["replay", str(folder), "--no-out", "--no-progress", "--json", "--telemetry", str(port),
                "--speed", str(SPEED * 2), "--set", "guidance.gains.k1=0.5"]) == 0
    report = json.loads(capsys.readouterr().out)
    records = as_the_monitor_takes_them(received(listener))
    assert report["cycles"]["count"] == 240 == report["telemetry_sent"] and report["telemetry_dropped"] == 0
    assert [r["k"] for r in records] == list(range(240))
    assert {r["k1"] for r in records} == {0.5}  # the what-if's gains, as replayed
    assert records[-1]["wall"] - records[0]["wall"] >= 0.95 * (239 / 120) / (SPEED * 2)
    assert report["replay_s"] >= 0.95 * (239 / 120) / (SPEED * 2)  # the replay itself went at that pace


def test_a_replay_sends_the_rejected_frames_by_feed_and_reason(listener, tmp_path, capsys):
    """A log whose steering-unit frames went bad now and then: the replay's records count them by
    feed and reason, as the step's drain judged them."""
    import can

    from hgs_runtime.replay import resolve_source

    folder = tmp_path / "trial"
    simulated_trial(folder)
    capsys.readouterr()
    bad = tmp_path / "bad.blf"
    broken = 0
    with can.LogReader(resolve_source(str(folder)).log_path) as reader, can.Logger(str(bad)) as writer:
        for i, msg in enumerate(reader):
            if msg.arbitration_id == 0x110 and msg.is_rx and i > 300 and i % 10 == 0:
                msg.data[1] ^= 0x55  # the CRC no longer matches
                broken += 1
            writer.on_message_received(msg)
    assert broken > 5
    port = listener.getsockname()[1]
    assert hgs(["replay", str(bad), "--config", str(folder / "config.yaml"), "--no-out", "--no-progress", "--json",
                "--telemetry", str(port), "--speed", "50"]) == 0
    report = json.loads(capsys.readouterr().out)
    records = as_the_monitor_takes_them(received(listener))
    counted = records[-1]["rejected"]
    assert counted == {"EPS_Status": {"CRC": broken}}, (counted, report.get("integrity"))
    firsts = [r["k"] for r in records if r["rejected"]]
    assert firsts and firsts[0] > 0 and records[firsts[0] - 1]["rejected"] == {}  # counted as they come


def test_without_the_option_neither_opens_a_socket(monkeypatch, tmp_path, capsys):
    made = []

    class Counting(telemetry.TelemetrySender):
        def __init__(self, *a, **kw) -> None:
            made.append(a)
            super().__init__(*a, **kw)

    import hgs_runtime.cli.replay as replay_cli
    import hgs_runtime.cli.sim as sim_cli

    monkeypatch.setattr(sim_cli, "TelemetrySender", Counting)
    monkeypatch.setattr(replay_cli, "TelemetrySender", Counting)
    folder = tmp_path / "trial"
    simulated_trial(folder)  # a simulation without the option
    assert hgs(["replay", str(folder), "--no-out", "--no-progress", "--json"]) == 0  # a replay without it
    out = capsys.readouterr().out
    assert made == [] and "telemetry" not in out
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # the control case: with it, one sender
        s.bind(("127.0.0.1", 0))
        assert hgs(["sim", "--duration", "0.1", "--no-record", "--no-progress", "--json", "--telemetry",
                    str(s.getsockname()[1]), "--speed", "100"]) == 0
    assert len(made) == 1


def test_speed_goes_with_telemetry_and_telemetry_with_a_replay_through_the_step(tmp_path, capsys):
    assert hgs(["sim", "--duration", "0.1", "--no-record", "--speed", "2"]) == 2
    assert "--speed goes with --telemetry" in capsys.readouterr().err
    for other in ("--check", "--realtime"):
        assert hgs(["replay", str(tmp_path), "--telemetry", other]) == 2
        assert f"--telemetry goes with a replay through the step, not with {other}" in capsys.readouterr().err
    parser = build_parser()
    assert parser.parse_args(["sim"]).telemetry is None and parser.parse_args(["replay", "x"]).telemetry is None
    assert parser.parse_args(["sim", "--telemetry"]).telemetry == parser.parse_args(["run", "--telemetry"]).telemetry
    assert parser.parse_args(["replay", "x", "--telemetry", "47999"]).telemetry == 47999


def test_recorded_outputs_are_the_commands_own():
    from stepkit import Rig

    rig = Rig()
    cycle = rig.activate()
    out = recorded_outputs(cycle.record)
    assert (out.torque, out.enable, out.rejections) == (cycle.outputs.torque, cycle.outputs.enable, ())
