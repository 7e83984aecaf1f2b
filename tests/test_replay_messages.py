"""Replay --compare over every command message: a unit with several (SensoDrive: the torque 0x201
and the mode request 0x200 every cycle) has each compared with the recorded frames and reported
on its own, in the JSON report and in the text."""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

from cankit import write_blf
from clikit import hgs
from hgs_runtime.replay import load_trial_config, read_log, replay
from hgs_runtime.configuration.params import build_params

TORQUE, MODE, STATUS = 0x201, 0x200, 0x310
CYCLES = 360  # 3 s at 120 Hz


@pytest.fixture(scope="module")
def trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sensodrive") / "trial"
    assert hgs(["sim", "--set", "unit=sensodrive", "--duration", "3", "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def log(trial):
    return read_log(trial / "frames.blf")


@pytest.fixture(scope="module")
def params(trial):
    return build_params(load_trial_config(trial / "config.yaml"))


def _replay(capsys, *argv) -> tuple[dict, str]:
    capsys.readouterr()
    assert hgs(["replay", *argv, "--compare", "--json", "--no-out", "--no-progress"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert hgs(["replay", *argv, "--compare", "--no-out", "--no-progress"]) == 0
    return report, capsys.readouterr().out


def _nth(log, frame_id: int, n: int) -> int:
    """The position in the log of the ``n``-th sent frame with that id (counted from 0)."""
    sent = [i for i, f in enumerate(log.frames) if f.arbitration_id == frame_id and not log.rx[i]]
    return sent[n]


def _altered(i_frame: int, byte: int, xor: int):
    def edit(i, m):
        if i == i_frame:
            data = bytearray(m.data)
            data[byte] ^= xor
            m.data = data
        return m
    return edit


def test_a_sensodrive_trial_compares_identical_in_every_message(trial, capsys):
    report, text = _replay(capsys, str(trial))
    cmp_ = report["compare"]
    assert cmp_["identical"] and cmp_["compared_commands"] == CYCLES and cmp_["differing_commands"] == 0
    assert cmp_["messages"] == {
        "SENSO_Torque": {"id": "0x201", "compared": CYCLES, "differing": 0, "identical": True,
                         "first_divergence": None},
        "SENSO_ModeRequest": {"id": "0x200", "compared": CYCLES, "differing": 0, "identical": True,
                              "first_divergence": None},
    }
    assert report["cycles"]["count"] == CYCLES and report["cycles"]["other_runtime_frames"] == 0
    lines = text.splitlines()
    assert any(ln.startswith("message SENSO_Torque") and ln.endswith(f"0x201: {CYCLES} compared, 0 differing")
               for ln in lines), text
    assert any(ln.startswith("message SENSO_ModeRequest") and ln.endswith(f"0x200: {CYCLES} compared, 0 differing")
               for ln in lines), text


def test_one_altered_mode_request_byte_is_a_mismatch_of_that_message_at_that_cycle(trial, log, tmp_path, capsys):
    at = _nth(log, MODE, 100)
    original = bytes(log.frames[at].data)
    path = write_blf(tmp_path / "altered.blf", log, edit=_altered(at, 0, 0x01))  # 0x14 (on) -> 0x15
    report, text = _replay(capsys, str(path), "--config", str(trial / "config.yaml"))
    cmp_ = report["compare"]
    assert not cmp_["identical"] and cmp_["differing_commands"] == 1 and cmp_["max_abs_torque_diff_nm"] == 0.0
    mode = cmp_["messages"]["SENSO_ModeRequest"]
    altered = bytes([original[0] ^ 0x01]) + original[1:]
    assert (mode["compared"], mode["differing"], mode["identical"]) == (CYCLES, 1, False)
    assert mode["first_divergence"] == {"cycle": 100, "t_s": pytest.approx(100 / 120), "differing_bytes": [0],
                                        "recorded_payload": altered.hex(), "replayed_payload": original.hex()}
    assert cmp_["messages"]["SENSO_Torque"]["identical"]
    first = cmp_["first_divergence"]
    assert first["cycle"] == 100 and first["messages"] == ["SENSO_ModeRequest"]
    assert first["recorded_torque_nm"] == first["replayed_torque_nm"]
    line = next(ln for ln in text.splitlines() if ln.startswith("message SENSO_ModeRequest"))
    assert line.endswith(f"0x200: {CYCLES} compared, 1 differing, first at cycle 100 (t=0.833 s): recorded "
                         f"{altered.hex()}, replayed {original.hex()} (bytes 0)")
    assert "commands differing       1" in text


def test_both_messages_altered_in_one_cycle_are_one_differing_cycle(log, params, tmp_path):
    torque_at, mode_at = _nth(log, TORQUE, 200), _nth(log, MODE, 200)
    alter_torque, alter_mode = _altered(torque_at, 1, 0x10), _altered(mode_at, 7, 0x01)  # TorqueLimitBeyond
    path = write_blf(tmp_path / "both.blf", log, edit=lambda i, m: alter_mode(i, alter_torque(i, m)))
    cmp_ = replay(params, read_log(path)).report["compare"]
    assert cmp_["differing_commands"] == 1 and cmp_["max_abs_torque_diff_nm"] > 4.0  # 0x10 in the high byte: 4.096 N·m
    assert cmp_["first_divergence"]["cycle"] == 200
    assert sorted(cmp_["first_divergence"]["messages"]) == ["SENSO_ModeRequest", "SENSO_Torque"]
    assert cmp_["messages"]["SENSO_Torque"]["first_divergence"]["differing_bytes"] == [1]
    assert cmp_["messages"]["SENSO_ModeRequest"]["first_divergence"]["differing_bytes"] == [7]


def test_a_log_out_of_the_recorder_order_is_compared_per_message_too(log, params, tmp_path):
    # a sent frame of another id after the status of cycle 50: the frames no longer alternate,
    # so the log is cut frame by frame
    after = _nth(log, STATUS, 50)
    alter = _altered(_nth(log, MODE, 300), 0, 0x01)

    def edit(i, m):
        if i == after:
            return [m, can.Message(timestamp=m.timestamp, arbitration_id=0x7AB, data=bytes(8), is_rx=False)]
        return alter(i, m)

    rep = replay(params, read_log(write_blf(tmp_path / "other.blf", log, edit=edit))).report
    cmp_ = rep["compare"]
    assert rep["cycles"]["count"] == CYCLES and rep["cycles"]["other_runtime_frames"] == 1
    mode = cmp_["messages"]["SENSO_ModeRequest"]
    assert (mode["compared"], mode["differing"], mode["first_divergence"]["cycle"]) == (CYCLES, 1, 300)
    assert cmp_["messages"]["SENSO_Torque"] == {"id": "0x201", "compared": CYCLES, "differing": 0,
                                                "identical": True, "first_divergence": None}


def test_a_lost_mode_request_is_not_compared_and_the_next_cycle_had_a_failed_send(log, params, tmp_path):
    lost = _nth(log, MODE, 150)
    rep = replay(params, read_log(write_blf(tmp_path / "lost.blf", log, edit=lambda i, m: None if i == lost else m))).report
    cmp_ = rep["compare"]
    assert cmp_["messages"]["SENSO_ModeRequest"]["compared"] == CYCLES - 1
    assert cmp_["messages"]["SENSO_Torque"]["compared"] == CYCLES
    # live, a send that fails faults the next cycle (SEND_FAILED): the replay gives the step the same
    assert rep["faults"]["SEND_FAILED"]["first_cycle"] == 151


def test_a_log_without_direction_flags_takes_the_mode_requests_as_the_runtimes(log, params, tmp_path):
    path = tmp_path / "candump.log"
    with open(path, "w") as f:  # candump -l: no direction column
        for fr in log.frames:
            f.write(f"({fr.timestamp:.6f}) can0 {fr.arbitration_id:03X}#{bytes(fr.data).hex().upper()}\n")
    rep = replay(params, read_log(path)).report
    cmp_ = rep["compare"]
    assert cmp_["identical"] and cmp_["messages"]["SENSO_ModeRequest"]["compared"] == CYCLES
    assert rep["cycles"]["other_runtime_frames"] == 0


def test_the_final_zero_frame_with_its_mode_request_is_no_cycle(log, params, tmp_path):
    last = len(log.frames) - 1
    final = log.frames[last].timestamp + 1 / 240

    def edit(i, m):
        if i != last:
            return m
        return [m, can.Message(timestamp=final, arbitration_id=TORQUE, data=bytes(8), is_rx=False),
                can.Message(timestamp=final, arbitration_id=MODE, data=bytes([0x10, 0, 0xC2, 0x01, 0, 0, 100, 100]),
                            is_rx=False)]

    rep = replay(params, read_log(write_blf(tmp_path / "final.blf", log, edit=edit))).report
    assert rep["cycles"]["count"] == CYCLES and rep["compare"]["final_zero_frame_recorded"]
    assert rep["compare"]["identical"] and rep["compare"]["messages"]["SENSO_ModeRequest"]["compared"] == CYCLES
