"""Steering-unit profiles: the shipped five against their DBCs, their checksums on hand-worked
frames, several steering and command messages in the step, the emulated unit, replay, errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cantools
import pytest
from crccheck.crc import Crc8Autosar

from clikit import hgs
from hgs_runtime.configuration.settings import ConfigError, load_config
from hgs_runtime.protocol import RejectReason
from hgs_runtime.configuration.params import build_params, load_protocol, load_unit_profile
from hgs_runtime.sim.lockstep import simulate
from hgs_runtime.sim.node import build_node
from hgs_runtime.core.step import CycleInputs, initial_state, step
from hgs_runtime.core.frames import make_frame
from hgs_runtime.core.supervisor import Fault
from hgs_runtime.configuration.profiles import profile_warnings

REPO = Path(__file__).resolve().parents[1]
UNITS = REPO / "config" / "units"
SHIPPED = ("reference", "sensodrive", "toyota-lka", "honda-lkas", "vw-hca")


def params_of(unit: str, *more: str):
    cfg = load_config(overrides=[f"unit={unit}", *more])
    return cfg, build_params(cfg)


@pytest.fixture(scope="module", params=SHIPPED)
def unit(request):
    cfg, params = params_of(request.param)
    return request.param, cfg, params


def test_every_shipped_profile_is_listed():
    assert sorted(p.stem for p in UNITS.glob("*.yaml")) == sorted(SHIPPED)


def test_every_profile_has_an_envelope_mapping(unit):
    name, cfg, _ = unit
    env = load_unit_profile(cfg).envelope
    assert set(env) == {"max_torque_nm", "max_rate_up_nm_per_s", "max_rate_down_nm_per_s", "min_ramp_in_s",
                        "min_ramp_out_s"}
    assert 0 < env["max_torque_nm"] <= 5.0 and env["min_ramp_out_s"] > 0


# ---------------------------------------------------------------------------
# the runtime's encode decoded by cantools, bit for bit


def _unit_messages(params):
    p = params.protocol
    return (*p.steering_parts, p.command, *p.command_extra)


def _vendor_db(cfg):
    profile = load_unit_profile(cfg)
    db = cantools.database.Database()
    for path in profile.dbc:
        db.add_dbc_file(path)
    return db


VALUES = {"driver_torque": -1.23, "wheel_angle": 0.4321, "wheel_rate": -0.8, "motor_torque": 0.55,
          "unit_state": None, "torque_request": -2.345, "enable": 1, "mode_request": 0x12}


def _raw_expected(codec, lname, value):
    """The raw count(s) a value must become, worked out from the profile's factor (not the codec's code)."""
    i = codec.logical.index(lname)
    f = codec.fields[i]
    if codec.value_maps and codec.value_maps[i] is not None:
        return {f.name: codec.value_maps[i][1 if value else 0]}
    raw = round((value - f.offset) / f.factor)
    if codec.signs and codec.signs[i]:
        return {f.name: abs(raw), codec.signs[i]: 1 if raw < 0 else 0}
    return {f.name: raw}


def test_frames_round_trip_through_the_units_dbc(unit):
    name, cfg, params = unit
    db = _vendor_db(cfg)
    for codec in _unit_messages(params):
        states = sorted(params.protocol.unit_state_ready)
        values = [VALUES[n] if VALUES[n] is not None else states[0] for n in codec.logical]
        data = codec.encode(values, 1)
        msg = db.get_message_by_frame_id(codec.frame_id)
        raw = msg.decode(data, decode_choices=False, scaling=False)
        for lname, v in zip(codec.logical, values):
            for sig, expected in _raw_expected(codec, lname, v).items():
                assert raw[sig] == expected, (name, codec.name, sig)
        for sig, value in codec.constants:
            assert raw[sig] == value
        if codec.counter is not None:
            assert raw[codec.counter.name] == 1
        assert msg.encode(raw, scaling=False) == data  # every bit accounted for by the DBC's layout
        reason, decoded, counter, _ = codec.check(data, len(data))
        assert reason is RejectReason.NONE
        for lname, v, d in zip(codec.logical, values, decoded):
            f = codec.fields[codec.logical.index(lname)]
            assert d == pytest.approx(v, abs=abs(f.factor) / 2 + 1e-12)


# ---------------------------------------------------------------------------
# checksums on frames worked out by hand


def _check(params, name):
    codec = next(m for m in params.protocol.messages() if m.name == name)
    return codec


def test_toyota_sum_checksum_by_hand():
    _, params = params_of("toyota-lka")
    lka = _check(params, "STEERING_LKA")
    # STEERING_LKA 0x2E4, 5 bytes: byte 0 = STEER_REQUEST (bit 0) | COUNTER << 1 (bits 1-6) | SET_ME_1 (bit 7)
    # enable 1, counter 5, SET_ME_1: 0x80 | 5 << 1 | 1 = 0x8B; torque −100 counts (−0.2 N·m) big-endian: FF 9C;
    # LKA_STATE 0; checksum = (0xE4 + 0x02 + 5 + 0x8B + 0xFF + 0x9C + 0x00) & 0xFF
    #                      = (228 + 2 + 5 + 139 + 255 + 156 + 0) & 0xFF = 785 & 0xFF = 0x311 & 0xFF = 0x11
    frame = bytes([0x8B, 0xFF, 0x9C, 0x00, 0x11])
    assert lka.encode([-0.2, 1], 5) == frame
    reason, values, counter, _ = lka.check(frame, 5)
    assert reason is RejectReason.NONE and values == (pytest.approx(-0.2), 1) and counter == 5
    assert lka.check(frame[:4] + bytes([0x12]), 5)[0] is RejectReason.CRC


def test_honda_nibble_checksum_by_hand():
    _, params = params_of("honda-lkas")
    ctl = _check(params, "STEERING_CONTROL")
    # STEERING_CONTROL 0xE4, 5 bytes: torque +256 counts (0.256 N·m) big-endian 01 00; byte 2 bit 7 = request;
    # byte 4: COUNTER in bits 5-4, CHECKSUM in bits 3-0. Counter 2: byte 4 = 0x20 | checksum.
    # nibbles: ID 0x0E4 -> 0 + 14 + 4 = 18; data 0,1, 0,0, 8,0, 0,0, 2 = 11; (8 - 29) mod 16 = 11 = 0xB
    frame = bytes([0x01, 0x00, 0x80, 0x00, 0x2B])
    assert ctl.encode([0.256, 1], 2) == frame
    assert ctl.check(frame, 5)[0] is RejectReason.NONE
    assert ctl.check(frame[:4] + bytes([0x2C]), 5)[0] is RejectReason.CRC


def test_vw_crc_against_an_independent_autosar_crc8():
    _, params = params_of("vw-hca")
    hca = _check(params, "HCA_01")
    data = hca.encode([1.5, 1], 7)
    # AUTOSAR CRC-8H2F (poly 0x2F, init 0xFF, xor 0xFF) over bytes 1..7 and then the data ID 0xDA
    assert data[0] == Crc8Autosar.calc(data[1:] + bytes([0xDA]))
    assert data[1] & 0x0F == 7
    assert hca.check(data, 8)[0] is RejectReason.NONE
    assert hca.check(bytes([data[0] ^ 1]) + data[1:], 8)[0] is RejectReason.CRC
    eps = _check(params, "LH_EPS_03")
    frame = eps.encode([-0.5, 0.1, 3], 9)
    assert frame[0] == Crc8Autosar.calc(frame[1:] + bytes([0xF5]))


def _step_frames(params, frames, cycles=1):
    state = initial_state(params)
    outs = []
    for k in range(cycles):
        state, out, rec = step(params, state, CycleInputs(k, frames(k)), k * params.period)
        outs.append((out, rec))
    return state, outs


@pytest.mark.parametrize("name", ["toyota-lka", "honda-lkas", "vw-hca"])
def test_a_wrong_checksum_is_rejected_and_counted_by_message(name):
    cfg, params = params_of(name)
    node = build_node(cfg, params)
    target = params.protocol.steering_parts[0]
    crc = target.crc

    def frames(k):
        out = node.frames(k * params.period)
        if k == 3:
            out = [make_frame(f.arbitration_id, _flip(f.data, crc, target.length), f.dlc, f.is_extended_id,
                              f.timestamp) if f.arbitration_id == target.frame_id else f for f in out]
        return out

    state, outs = _step_frames(params, frames, cycles=6)
    assert [o.rejections for o, _ in outs] == [(), (), (), ((target.name, "CRC"),), (), ()]
    assert state.counts.rejected == 1


def _flip(data: bytes, field, length: int) -> bytes:
    le = int.from_bytes(data, "little")
    placed, big = field.place(1)
    if big:
        placed = int.from_bytes(placed.to_bytes(length, "big"), "little")
    return (le ^ placed).to_bytes(length, "little")


# ---------------------------------------------------------------------------
# several steering messages, several command messages


def test_one_stale_steering_message_of_two_faults_the_steering_feed():
    cfg, params = params_of("honda-lkas")
    node = build_node(cfg, params)
    sensors = params.protocol.steering_parts[1].frame_id  # STEERING_SENSORS

    def frames(k):
        return [f for f in node.frames(k * params.period) if k < 5 or f.arbitration_id != sensors]

    _, outs = _step_frames(params, frames, cycles=12)
    faults = [rec.fault for _, rec in outs]
    assert faults[:5] == [Fault.NONE] * 5
    assert Fault.STEERING_STALE in faults[5:]


def test_sensodrive_sends_torque_then_mode_request_every_cycle():
    cfg, params = params_of("sensodrive")
    p = params.protocol
    assert (p.command.frame_id, [c.frame_id for c in p.command_extra]) == (0x201, [0x200])
    node = build_node(cfg, params)
    state = initial_state(params)
    modes = []
    for k in range(240):
        state, out, rec = step(params, state, CycleInputs(k, node.frames(k * params.period)), k * params.period)
        assert len(out.extra) == 1 and len(out.extra[0]) == 8
        modes.append(out.extra[0][0])
        node.receive(0x201, out.command, 8, k * params.period)
        node.receive(0x200, out.extra[0], 8, k * params.period)
        node.advance(params.period)
    changes = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    assert changes == [0x10, 0x12, 0x14]  # the switch-on sequence, then on while guidance is wanted
    assert rec.unit_state == 0x14  # the emulated unit answers with its on state
    assert node.unit_events == []  # never a request out of order


def test_sensodrive_check_config_says_staleness_is_its_only_check():
    cfg, params = params_of("sensodrive")
    warnings = profile_warnings(load_unit_profile(cfg), params.protocol)
    assert len(warnings) == 4
    assert all("no checksum and no counter" in w and "staleness is its only integrity check" in w for w in warnings)


def test_reference_profile_has_no_warnings():
    cfg, params = params_of("reference")
    assert profile_warnings(load_unit_profile(cfg), params.protocol) == []


# ---------------------------------------------------------------------------
# the emulated unit, sim --out and replay


@pytest.mark.parametrize("name", SHIPPED[1:])
def test_sim_out_with_the_emulated_unit_replays_bit_identically(name, tmp_path, capsys):
    out = tmp_path / "trial"
    assert hgs(["sim", "--set", f"unit={name}", "--duration", "3", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert hgs(["replay", str(out), "--compare", "--json", "--out", str(tmp_path / "replay")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["compare"]["identical"] and report["compare"]["compared_commands"] == 360
    integrity = report["integrity"]
    cfg, params = params_of(name)
    for m in params.protocol.steering_parts:
        assert integrity[m.name]["frames"] == 360 and integrity[m.name]["accepted"] == 360
    cycles = (out / "cycles.csv").read_text().splitlines()
    assert len(cycles) == 361


def test_the_emulated_unit_rejects_a_command_with_a_wrong_checksum():
    cfg, params = params_of("vw-hca")
    node = build_node(cfg, params)
    good = params.protocol.command.encode([1.0, 1], 0)
    node.receive(0x126, good, 8, 0.0)
    node.receive(0x126, bytes([good[0] ^ 0xFF]) + good[1:], 8, 0.01)
    assert (node.counters.commands_ok, node.counters.commands_rejected) == (1, 1)
    assert node.applied_command(0.01) == (pytest.approx(1.0), True)


def test_sensodrive_applies_torque_only_once_switched_on():
    cfg, params = params_of("sensodrive")
    node = build_node(cfg, params)
    result = simulate(params, node, duration_s=1.0)
    on = next(i for i, r in enumerate(result.records) if r.unit_state == 0x14)
    assert on > 0
    assert all(r.guidance_torque_nm == 0.0 and r.inhibit.name == "UNIT_NOT_READY" for r in result.records[:on])


def test_a_shutdown_ends_with_the_unit_switched_off():
    cfg, params = params_of("sensodrive")
    node = build_node(cfg, params)
    state = initial_state(params)
    requests, off = [], []
    for k in range(400):
        t = k * params.period
        state, out, rec = step(params, state, CycleInputs(k, node.frames(t), shutdown=k >= 200), t)
        node.receive(0x201, out.command, 8, t)
        node.receive(0x200, out.extra[0], 8, t)
        node.advance(params.period)
        requests.append(out.extra[0][0])
        off.append(out.unit_off)
    assert requests[199] == 0x14 and requests[-1] == 0x10
    after = [m for i, m in enumerate(requests[200:]) if i == 0 or m != requests[199 + i]]
    assert after == [0x14, 0x12, 0x10]  # torque ramped out first, then the switch-off sequence
    assert off[-1] and not any(off[:200])
    assert rec.unit_state == 0x10 and node.unit_events == []


def test_sim_of_the_live_default_with_sensodrive_holds_the_lane():
    cfg, params = params_of("sensodrive")
    node = build_node(cfg, params)
    result = simulate(params, node, duration_s=5.0)
    assert all(math.isfinite(o) for o in result.true_offsets)
    assert max(abs(r.guidance_torque_nm) for r in result.records) <= 5.0


# ---------------------------------------------------------------------------
# errors


def _profile(tmp_path, text: str) -> Path:
    path = tmp_path / "unit.yaml"
    path.write_text(text.replace("DBC", str(REPO / "dbc" / "units" / "vw_hca.dbc")), encoding="utf-8")
    return path


VW = (UNITS / "vw-hca.yaml").read_text(encoding="utf-8").replace("../../dbc/units/vw_hca.dbc", "DBC")


def test_unknown_profile_name():
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=["unit=nope"])
    assert str(ei.value).endswith("unit: expected a unit profile name (one of: honda-lkas, reference, sensodrive, "
                                  "toyota-lka, vw-hca) or a path to a profile file, got 'nope'")


def test_missing_profile_file(tmp_path):
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=[f"unit={tmp_path / 'x.yaml'}"])
    assert str(ei.value).endswith(f"unit: expected an existing unit profile file, got '{tmp_path / 'x.yaml'}'")


@pytest.mark.parametrize("old, new, key, message", [
    ("factor: 0.01, sign: HCA_01_LM_OffSign", "factor: 0.01, sign: NoSuchSign", "signals.command.torque_request.sign",
     "expected a signal of message HCA_01 in "),
    ("torque_request: {signal: HCA_01.HCA_01_LM_Offset, factor: 0.01,", "torque_request: {signal: HCA_01.HCA_01_LM_Offset, factor: 0,",
     "signals.command.torque_request.factor", "expected a non-zero number (SI per raw count), got 0"),
    ("enable: HCA_01.HCA_01_Sendestatus", "enable: {signal: HCA_01.HCA_01_Sendestatus, values: {on: 1}}",
     "signals.command.enable.values", "expected a mapping {disabled: RAW, enabled: RAW}, got {True: 1}"),
    ("constants: {HCA_01_Status_HCA: 5}", "constants: {HCA_01_Status_HCA: 5.5}",
     "messages.HCA_01.constants.HCA_01_Status_HCA", "expected an integer raw value, got 5.5"),
    ("  max_torque_nm: 3.0", "  max_torque: 3.0", "envelope.max_torque", "expected a known key"),
    ("data_id: 0xDA}", "data_id: 0xDA, colour: red}", "messages.HCA_01.checksum.colour", "expected"),
])
def test_profile_errors_name_the_file_and_key(tmp_path, old, new, key, message):
    assert old in VW
    path = _profile(tmp_path, VW.replace(old, new))
    with pytest.raises(ConfigError) as ei:
        cfg = load_config(overrides=[f"unit={path}"])
        load_protocol(cfg)
    text = str(ei.value)
    assert text.startswith(f"{path}: {key}: {message}")
    assert "expected expected" not in text and text.count("expected") == 1


def test_steering_signals_in_both_config_and_profile_is_an_error():
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=["unit=vw-hca", "protocol.signals.steering.driver_torque=EPS_Status.DriverTorque"])
    assert "protocol.signals.steering: expected the steering and command signals in the unit profile only " \
           "(unit is set), got a mapping here as well" in str(ei.value)


def test_toyota_profile_on_the_vendors_published_dbc_unmodified(tmp_path, capsys):
    """The profile's dbc pointed at opendbc's toyota_nodsu_pt.dbc as published (it imports
    _toyota_2017.dbc and _toyota_adas_standard.dbc): sim --out works and replays bit-identically."""
    opendbc = pytest.importorskip("opendbc")
    vendor = Path(opendbc.__file__).parent / "dbc" / "generator" / "toyota" / "toyota_nodsu_pt.dbc"
    if not vendor.is_file():
        pytest.skip(f"{vendor} is not in this opendbc package")
    text = (UNITS / "toyota-lka.yaml").read_text(encoding="utf-8")
    profile = tmp_path / "toyota.yaml"
    profile.write_text(text.replace("dbc: ../../dbc/units/toyota_lka.dbc", f"dbc: {vendor}"), encoding="utf-8")
    out = tmp_path / "trial"
    assert hgs(["sim", "--set", f"unit={profile}", "--duration", "2", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert hgs(["replay", str(out), "--compare", "--json", "--out", str(tmp_path / "replay")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["compare"]["identical"]
    assert report["integrity"]["STEER_TORQUE_SENSOR"]["accepted"] == 240


def test_a_slower_steering_message_is_stale_after_its_own_periods(tmp_path):
    """STEERING_SENSORS declared at 50 ms: silent for 3 × 50 ms it is stale, not after 3 loop periods."""
    text = (UNITS / "honda-lkas.yaml").read_text(encoding="utf-8").replace(
        "../../dbc/units/honda_lkas.dbc", str(REPO / "dbc" / "units" / "honda_lkas.dbc"))
    text = text.replace("  STEERING_SENSORS:\n    counter: COUNTER\n",
                        "  STEERING_SENSORS:\n    period_s: 0.05\n    counter: COUNTER\n")
    profile = tmp_path / "honda.yaml"
    profile.write_text(text, encoding="utf-8")
    cfg, params = params_of(str(profile))
    assert params.config.feeds.steering_slack == (0.0, pytest.approx(3 * (0.05 - 1 / 120)))
    node = build_node(cfg, params)
    sensors = params.protocol.steering_parts[1].frame_id

    def frames(k):  # STEERING_SENSORS only in cycle 0
        return [f for f in node.frames(k * params.period) if k == 0 or f.arbitration_id != sensors]

    _, outs = _step_frames(params, frames, cycles=24)
    stale = [k for k, (_, rec) in enumerate(outs) if rec.fault == Fault.STEERING_STALE]
    assert stale and stale[0] == 19  # 3 × 50 ms = 0.15 s = 18 loop periods after cycle 0, then one more


def test_replay_integrity_counts_the_drains_rejections_per_message():
    """The replay's integrity section: frames given to the step per input message, and the
    drain's rejections of them by reason: a wrong checksum in cycle 3, cycle 4's frame again in
    cycle 5 (a repeated counter), after which cycle 6's counter is two steps on (COUNTER)."""
    from collections import Counter

    from hgs_runtime.replay.summary import add_integrity_report

    cfg, params = params_of("vw-hca")
    node = build_node(cfg, params)
    eps = params.protocol.steering
    cycles, rejections, state = [], Counter(), initial_state(params)
    previous = None
    for k in range(8):
        frames = node.frames(k * params.period)
        if k == 3:
            frames = [make_frame(f.arbitration_id, bytes([f.data[0] ^ 0x5A]) + f.data[1:], f.dlc, f.is_extended_id)
                      if f.arbitration_id == eps.frame_id else f for f in frames]
        if k == 5:
            frames = [previous if f.arbitration_id == eps.frame_id else f for f in frames]
        previous = next(f for f in frames if f.arbitration_id == eps.frame_id)
        state, out, _ = step(params, state, CycleInputs(k, frames), k * params.period)
        rejections.update(out.rejections)
        cycles.append(frames)
    report: dict = {}
    add_integrity_report(report, params.tables.feeds, cycles, rejections)
    assert report["integrity"]["LH_EPS_03"] == {
        "group": "steering", "id": "0x9F", "frames": 8, "accepted": 5, "rejected": 3,
        "rejected_by_reason": {"COUNTER": 1, "CRC": 1, "REPEATED": 1}}
    assert report["integrity"]["SIM_VehiclePose"]["accepted"] == 8
