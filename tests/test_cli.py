"""The ``hgs`` command line (``hgs_runtime.cli``): argument errors, exit codes, dispatch.

Every subcommand is one module of the package with a ``run_cli(args) -> int``; ``main``
parses, dispatches and turns a usage error into 2, a config error into 2 and an
interrupt into 130.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import uuid

import pytest

from hgs_runtime import __version__, cli
from hgs_runtime.cli.status import StatusLine, print_summary

from clikit import HGS, hgs as _hgs


def _channel() -> str:
    return f"bus.channel=cli-{uuid.uuid4().hex[:8]}"


# ---------------------------------------------------------------------------
# argument errors and exit codes


@pytest.mark.parametrize("command", ["run", "sim", "emulate"])
@pytest.mark.parametrize("value", ["0", "-1", "-0.5", "nan", "inf", "soon"])
def test_duration_must_be_positive_seconds(command, value, capsys, monkeypatch):
    """`--duration` of run, sim and emulate is refused unless it is a finite number of
    seconds > 0 (0 and -1 used to run one cycle): exit 2, before anything runs, with a
    message naming the option and what it expects."""
    ran = []
    monkeypatch.setitem(cli.COMMANDS, command, lambda args: ran.append(args) or 0)
    rc = _hgs([command, "--duration", value])
    err = capsys.readouterr().err
    assert rc == 2 and not ran
    assert "--duration" in err and "seconds > 0" in err and repr(value) in err


@pytest.mark.parametrize("command", ["run", "sim", "emulate"])
def test_a_positive_duration_is_taken_in_seconds(command, monkeypatch):
    seen = []
    monkeypatch.setitem(cli.COMMANDS, command, lambda args: seen.append(args.duration) or 0)
    assert _hgs([command, "--duration", "2.5"]) == 0
    assert seen == [2.5]


def test_replay_speed_must_be_positive(capsys):
    rc = _hgs(["replay", "some.blf", "--speed", "0"])
    assert rc == 2 and "--speed" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [[], ["frobnicate"], ["sim", "--no-such-option"],
                                  ["sim", "--condition", "tired"], ["analyze"]])
def test_usage_errors_exit_2(argv, capsys):
    assert _hgs(argv) == 2
    assert "usage: hgs" in capsys.readouterr().err


def test_version_and_help_exit_0(capsys):
    assert _hgs(["--version"]) == 0
    assert __version__ in capsys.readouterr().out
    assert _hgs(["--help"]) == 0
    out = capsys.readouterr().out
    for command in cli.COMMANDS:
        assert command in out


def test_config_error_exits_2(tmp_path, capsys):
    rc = _hgs(["check-config", str(tmp_path / "missing.yaml")])
    assert rc == 2 and "hgs: config error" in capsys.readouterr().err
    rc = _hgs(["sim", "--set", "guidance.gains.k1=fast", "--no-record"])
    assert rc == 2 and "guidance.gains.k1" in capsys.readouterr().err


def test_malformed_injection_is_a_config_error(capsys):
    rc = _hgs(["emulate", "--inject", "gremlins@3", "--duration", "1", "--set", _channel()])
    assert rc == 2 and "inject" in capsys.readouterr().err


def test_interrupt_exits_130(monkeypatch):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setitem(cli.COMMANDS, "dbc", interrupted)
    assert _hgs(["dbc"]) == 130


# ---------------------------------------------------------------------------
# dispatch: each subcommand reaches its module's run_cli with its arguments

DISPATCH = [
    (["run", "--no-record"], "hgs_runtime.cli.run", "run_cli"),
    (["sim", "--course", "study1"], "hgs_runtime.cli.sim", "run_cli"),
    (["emulate", "--inject", "crc@5"], "hgs_runtime.cli.emulate", "run_cli"),
    (["analyze", "trials"], "hgs_runtime.cli.analyze", "run_cli"),
    (["check-config", "x.yaml"], "hgs_runtime.cli.config", "check_config_cli"),
    (["dbc"], "hgs_runtime.cli.config", "dbc_cli"),
    (["replay", "trial"], "hgs_runtime.cli.replay", "run_cli"),
]


@pytest.mark.parametrize("argv, module, function", DISPATCH, ids=[d[0][0] for d in DISPATCH])
def test_each_subcommand_dispatches_to_its_module(argv, module, function, monkeypatch):
    calls = []
    monkeypatch.setattr(importlib.import_module(module), function, lambda args: calls.append(args) or 7)
    assert _hgs(argv) == 7  # the command's exit status is main's
    assert len(calls) == 1 and calls[0].command == argv[0]


def test_every_subcommand_has_a_dispatch_test():
    assert {d[0][0] for d in DISPATCH} == set(cli.COMMANDS)


def test_check_config_and_dbc_print(capsys):
    assert _hgs(["check-config"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# ") and ": valid" in out and "rate_hz:" in out
    assert _hgs(["dbc"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:3] == ["group", "message", "id"] and set(lines[1]) <= {"-", " "}
    assert any("HGS_TorqueCommand" in ln for ln in lines) and any(ln.startswith("unit: reference") for ln in lines)
    # the message table: one row per message with its direction, staleness, counter and integrity
    eps = next(ln for ln in lines if ln.startswith("EPS_Status "))
    assert "unit -> runtime" in eps and "25.0 ms" in eps and "4 bits" in eps and "CRC-8 SAE J1850" in eps


def test_sim_runs_without_recording(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _hgs(["sim", "--duration", "1", "--no-record", "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["cycles"] == 120 and summary["course"] == "chapter4" and "trial" not in summary
    assert not (tmp_path / "trials").exists()


def test_run_and_emulate_run_for_their_duration(capsys, tmp_path):
    assert _hgs(["run", "--duration", "1", "--no-record", "--no-status", "--json", "--set", _channel()]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["cycles"] > 60 and sum(summary["cycles_by_state"].values()) == summary["cycles"]
    assert "RAMP_IN" in summary["cycles_by_state"]
    assert {"max_abs_lateral_offset_m", "peak_guidance_torque_nm"} <= set(summary)
    assert _hgs(["emulate", "--duration", "0.25", "--set", _channel()]) == 0
    assert isinstance(json.loads(capsys.readouterr().out), dict)


def test_module_runs_as_hgs():
    """``python -m hgs_runtime.cli`` is the ``hgs`` command."""
    proc = subprocess.run(HGS + ["--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and __version__ in proc.stdout
    proc = subprocess.run(HGS + ["sim", "--duration", "0"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--duration" in proc.stderr


# ---------------------------------------------------------------------------
# what the commands print


def test_summary_lines_show_times_in_ms(capsys):
    print_summary({"max_lateness_s": 0.0012, "cycles": 5, "rms_lateral_offset_m": 0.25})
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[1:] == ["1.200", "ms"]
    assert lines[1].split() == ["cycles", "5"] and lines[2].split() == ["rms_lateral_offset_m", "0.2500"]
    print_summary({"cycles_by_state": {"ACTIVE": 3}, "cycles": 3}, as_json=True)
    assert json.loads(capsys.readouterr().out) == {"cycles_by_state": {"ACTIVE": 3}, "cycles": 3}


def test_status_line_is_silent_off_a_terminal():
    class Pipe:
        text = ""

        def isatty(self):
            return False

        def write(self, s):
            self.text += s

    pipe = Pipe()
    line = StatusLine(enabled=True, every=1, stream=pipe)
    assert not line.enabled
    line.close()
    assert pipe.text == ""
