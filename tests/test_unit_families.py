"""Each vendor family against the emulated unit speaking its layout at its own periods.

One battery per family, on opendbc's vendor file as published (the profiles are
``tests/unitkit.py``'s), with each steering message declared at the period openpilot and
its safety code hold the car to (``opendbc/safety/modes/*.h`` list every message the car
must send with its rate; SAS11 and Chrysler's STEERING at the 100 Hz of openpilot's former
per-message lists):

==================  ================================================  ==============================
family              steering messages (unit → host)                   the command (host → unit)
==================  ================================================  ==============================
Hyundai/Kia CAN     MDPS12 50 Hz (hyundai.h: 0x251 50U), SAS11 100 Hz  LKAS11, every loop cycle
Subaru global       Steering_Torque 50 Hz (subaru.h: 50U)              ES_LKAS, every loop cycle
Chrysler Pacifica   EPS_2 100 Hz (chrysler.h: 100U), STEERING 100 Hz   LKAS_COMMAND, every loop cycle
GM global-A         PSCMStatus 10 Hz (gm.h: 0x184 10U),                ASCMLKASteeringCmd every 4th
                    PSCMSteeringAngle 100 Hz                           cycle, 30 Hz (values.py: ~33 Hz)
Hyundai/Kia CAN FD  MDPS 100 Hz (hyundai_canfd.h: 0xea 24 100U)       LKAS, every loop cycle
Mazda 2017          STEER_TORQUE 83 Hz (mazda.h: MAZDA_STEER_TORQUE    CAM_LKAS, every loop cycle
                    83U), STEER 67 Hz, STEER_RATE 83 Hz
==================  ================================================  ==============================

Hyundai/Kia CAN FD's messages are CAN FD frames (LKAS 16 bytes, MDPS 24), both with openpilot's
CRC-16 (poly 0x1021 over bytes 2 to the end and the id, XORed with 0x819D for 24 bytes:
hyundai_common.h's ``hyundai_common_canfd_compute_checksum``); LKAS's 0x50 is HGS_Control's id, so
the profile moves the runtime's own messages to 0x300; its wheel angle is MDPS's
MDPS_EstStrAnglVal (openpilot reads STEERING_SENSORS, a message with no rate in its safety
code). Mazda's STEER and STEER_RATE are not in mazda.h's checks: their rates are those of
openpilot's former per-message list (``("STEER", 67), ("STEER_RATE", 83), ("STEER_TORQUE", 83)`` in
mazda/carstate.py); their checksums are unpublished (openpilot checks none of Mazda's).
Mazda's CAM_LKAS checksum is a sum over signal values with one corner no weighted sum gives
(openpilot's ``+ 15`` when the angle field's bits 10–11 are 1): with the angle field at openpilot's
raw 2048 the frames carry the published checksum; the corner is an expected failure below.

Each family is checked three ways: a short lock-step simulation (the step and the emulated
unit, no bus) guides with no fault and sees each message at its declared period, every frame
decoded by cantools on the vendor's own message definition and its counter and published
checksum worked out here; the threaded emulator on python-can's virtual bus sends each message
at its period; and ``hgs commission`` against the emulated unit passes, its feed check judging
each message against its own rate. GM's command goes out at its own period too (the command
phase sends a command message slower than the loop only when it is due).
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import can
import cantools
import pytest

from hgs_runtime.configuration.settings import load_config
from hgs_runtime.configuration.startup import start_up
from hgs_runtime.core.supervisor import Fault, State
from hgs_runtime.sim.emulator import Emulator
from hgs_runtime.sim.lockstep import simulate
from hgs_runtime.sim.node import build_node

from clikit import hgs
from livekit import Observer, new_channel, virtual_bus
from unitkit import (
    chrysler_profile,
    chrysler_published_checksum,
    gm_profile,
    gm_published_checksum,
    hyundai_can_profile,
    hyundai_canfd_profile,
    hyundai_canfd_published_checksum,
    hyundai_published_checksum,
    mazda_profile,
    mazda_published_checksum,
    subaru_global_profile,
    subaru_published_checksum,
    with_periods,
    write_vendor_profile,
)

CYCLE = 1.0 / 120.0  # s, the loop's and the emulator's cycle
SIM_S = 6.0  # s of lock-step simulation per family
START_OFFSET_M = 0.4  # the vehicle starts off the lane centre, so the guidance has work to do


@dataclass(frozen=True)
class Family:
    profile: Callable[[], dict]
    periods: dict  # {message: period_s}: the steering messages, and a command sent slower than the loop
    # (frame id, payload, cantools' raw values) -> whether the frame carries the published checksum
    steering_checksum: Callable | None  # None: the unit's checksums are not published
    command_checksum: Callable


def hyundai_lkas11_ok(frame_id: int, data: bytes, raw: dict) -> bool:
    return raw["CF_Lkas_Chksum"] == hyundai_published_checksum(data)


def subaru_ok(frame_id: int, data: bytes, raw: dict) -> bool:
    return raw["CHECKSUM"] == subaru_published_checksum(frame_id, data)


def chrysler_ok(frame_id: int, data: bytes, raw: dict) -> bool:
    return raw["CHECKSUM"] == chrysler_published_checksum(data)


def gm_command_ok(frame_id: int, data: bytes, raw: dict) -> bool:
    return raw["LKASteeringCmdChecksum"] == gm_published_checksum(raw["LKASteeringCmdActive"], raw["LKASteeringCmd"],
                                                                  raw["RollingCounter"])


def hyundai_canfd_ok(frame_id: int, data: bytes, raw: dict) -> bool:
    return raw["CHECKSUM"] == hyundai_canfd_published_checksum(frame_id, data)


def mazda_command_ok(frame_id: int, data: bytes, raw: dict) -> bool:
    return raw["CHKSUM"] == mazda_published_checksum(raw["CTR"], raw["LKAS_REQUEST"], raw["LINE_NOT_VISIBLE"],
                                                     raw["ERR_BIT_1"], raw["LDW"], raw["ERR_BIT_2"], raw["BIT_1"],
                                                     raw["STEERING_ANGLE"], raw["ANGLE_ENABLED"])


def mazda_family_profile() -> dict:
    return mazda_profile(factor=0.002)  # 0.002 N·m per count assumed: the vendor envelope's 3 N·m in range


FAMILIES = {
    "hyundai-can": Family(hyundai_can_profile, {"MDPS12": 0.02, "SAS11": 0.01}, None, hyundai_lkas11_ok),
    "subaru-global": Family(subaru_global_profile, {"Steering_Torque": 0.02}, subaru_ok, subaru_ok),
    "chrysler-pacifica": Family(chrysler_profile, {"EPS_2": 0.01, "STEERING": 0.01}, chrysler_ok, chrysler_ok),
    "gm-global-a": Family(gm_profile, {"PSCMStatus": 0.1, "PSCMSteeringAngle": 0.01, "ASCMLKASteeringCmd": 4 * CYCLE},
                          None, gm_command_ok),
    "hyundai-canfd": Family(hyundai_canfd_profile, {"MDPS": 0.01}, hyundai_canfd_ok, hyundai_canfd_ok),
    "mazda-2017": Family(mazda_family_profile, {"STEER_TORQUE": 1 / 83, "STEER": 1 / 67, "STEER_RATE": 1 / 83},
                         None, mazda_command_ok),
}


@pytest.fixture(scope="module", params=sorted(FAMILIES))
def family(request, tmp_path_factory):
    """(name, Family, the profile file)."""
    fam = FAMILIES[request.param]
    path = write_vendor_profile(tmp_path_factory.mktemp(request.param), with_periods(fam.profile(), fam.periods))
    return request.param, fam, path


def boot_of(path: Path, *more: str):
    return start_up(load_config(overrides=[f"unit={path}", *more]), simulated=True)


def steering_periods(boot) -> dict:
    """{frame id: (message name, declared period)} of the profile's steering messages."""
    return {c.frame_id: (c.name, c.period) for c in boot.params.protocol.steering_parts}


# ---------------------------------------------------------------------------
# the vendor's own message definitions, read by cantools alone (no runtime code involved)


def _vendor_files(path: Path) -> list[Path]:
    """The vendor file and the files it includes (opendbc's ``CM_ "IMPORT name";``)."""
    text = path.read_text(encoding="utf-8")
    included = [line.split('"IMPORT ')[1].split('"')[0] for line in text.splitlines() if '"IMPORT ' in line]
    return [path, *(path.parent / name for name in included if (path.parent / name).exists())]


def vendor_message(dbc: str, frame_id: int):
    """The message of ``frame_id`` as the vendor file defines it, parsed by cantools from its own
    paragraph (the rest of a file cantools refuses is left out)."""
    for path in _vendor_files(Path(dbc)):
        for paragraph in path.read_text(encoding="utf-8").split("\n\n"):
            paragraph = paragraph.strip("\n")  # a message after two blank lines (opendbc's CAN FD files)
            if paragraph.startswith(f"BO_ {frame_id} "):
                db = cantools.database.load_string('VERSION ""\nNS_ :\nBS_:\nBU_: XXX\n' + paragraph,
                                                   database_format="dbc", strict=False)
                return db.get_message_by_frame_id(frame_id)
    raise AssertionError(f"no BO_ {frame_id} in {dbc}")


def counter_steps_by_one(values: list[int], modulus: int) -> bool:
    return all((b - a) % modulus == 1 for a, b in zip(values, values[1:]))


# ---------------------------------------------------------------------------
# the lock-step simulation


def _on_grid(times: list[float], period: float) -> None:
    """Each frame in the first cycle at or after its point n·period: less than one cycle late,
    the gaps whole cycles, the mean period the declared one."""
    n0 = round(times[0] / period)
    for n, t in enumerate(times, start=n0):
        assert -1e-6 <= t - n * period < CYCLE - 1e-6, (n, t)
    gaps = {round((b - a) / CYCLE) for a, b in zip(times, times[1:])}
    assert gaps <= {math.floor(period / CYCLE + 1e-6), math.ceil(period / CYCLE - 1e-6)}, gaps
    assert (times[-1] - times[0]) / (len(times) - 1) == pytest.approx(period, rel=0.01)


def test_a_lockstep_sim_guides_without_a_fault_at_the_units_own_rates(family):
    name, fam, path = family
    boot = boot_of(path, f"sim.start_offset_m={START_OFFSET_M}")
    params = boot.params
    res = simulate(params, build_node(boot), SIM_S, keep_frames=True)
    assert all(r.fault is Fault.NONE for r in res.records), next(r for r in res.records if r.fault is not Fault.NONE)
    assert res.records[-1].state is State.ACTIVE
    assert max(abs(r.guidance_torque_nm) for r in res.records) > 0.05  # it guided the vehicle back
    dbc = str(boot.profile.dbc[0])
    periods = steering_periods(boot)
    assert {n: p for n, p in periods.values()} == {n: fam.periods[n] for n, _ in periods.values()}  # as declared
    for frame_id, (msg_name, period) in periods.items():
        frames = [f for f in res.frames if f.arbitration_id == frame_id and f.is_rx]
        assert len(frames) == pytest.approx(SIM_S / period, abs=1), msg_name
        _on_grid([f.timestamp for f in frames], period)
        vendor = vendor_message(dbc, frame_id)
        raws = [vendor.decode(bytes(f.data), decode_choices=False, scaling=False) for f in frames]
        codec = next(c for c in params.protocol.steering_parts if c.frame_id == frame_id)
        if codec.counter is not None:
            assert counter_steps_by_one([raw[codec.counter.name] for raw in raws], codec.modulus), msg_name
        if fam.steering_checksum is not None:
            assert all(fam.steering_checksum(frame_id, bytes(f.data), raw) for f, raw in zip(frames, raws)), msg_name
    cmd = params.protocol.command
    sent = [f for f in res.frames if f.arbitration_id == cmd.frame_id and not f.is_rx]
    vendor = vendor_message(dbc, cmd.frame_id)
    assert len(sent) >= SIM_S / max(cmd.period, CYCLE) - 1
    for f in sent:
        raw = vendor.decode(bytes(f.data), decode_choices=False, scaling=False)
        assert fam.command_checksum(cmd.frame_id, bytes(f.data), raw), (f.timestamp, bytes(f.data).hex())


@pytest.mark.xfail(strict=True, reason="the runtime's values8 scheme is (constant + Σ weight·value) mod 256: "
                   "openpilot's Mazda CAM_LKAS checksum adds 15 when STEERING_ANGLE's bits 10–11 (its 'ahi') are 1, "
                   "a correction no weighted sum of the signals gives (docs/connecting/units.md, Integrity schemes)")
@pytest.mark.parametrize("angle_raw", [1024, 1500, 2047])
def test_mazdas_checksum_with_the_angle_field_in_its_plus_15_corner(tmp_path, angle_raw):
    """CAM_LKAS with its STEERING_ANGLE field held at a raw value whose bits 10–11 are 1 (openpilot
    sends 2048, the case every other test covers): the published checksum adds 15 there."""
    from hgs_runtime.configuration.params import load_protocol

    profile = mazda_profile({"STEERING_ANGLE": angle_raw, "ANGLE_ENABLED": 0, "BIT_1": 1}, factor=0.002)
    path = write_vendor_profile(tmp_path, profile)
    codec = load_protocol(load_config(overrides=[f"unit={path}"])).command
    vendor = vendor_message(profile["dbc"], codec.frame_id)
    for counter in range(16):
        data = codec.encode((0.5,), counter)
        raw = vendor.decode(data, decode_choices=False, scaling=False)
        assert raw["STEERING_ANGLE"] == angle_raw
        assert mazda_command_ok(codec.frame_id, data, raw), (counter, data.hex())


def test_mazdas_plus_15_corner_is_the_only_difference(tmp_path):
    """What the expected failure above comes to: in that corner the runtime's CAM_LKAS checksum is
    the published one less 15, exactly; at openpilot's raw 2048 the two agree."""
    from hgs_runtime.configuration.params import load_protocol

    for angle_raw, short in ((1024, 15), (2047, 15), (2048, 0), (3000, 0), (500, 0)):
        profile = mazda_profile({"STEERING_ANGLE": angle_raw, "ANGLE_ENABLED": 0, "BIT_1": 1}, factor=0.002)
        codec = load_protocol(load_config(overrides=[f"unit={write_vendor_profile(tmp_path, profile)}"])).command
        vendor = vendor_message(profile["dbc"], codec.frame_id)
        for counter in range(16):
            raw = vendor.decode(codec.encode((-0.7,), counter), decode_choices=False, scaling=False)
            published = mazda_published_checksum(raw["CTR"], raw["LKAS_REQUEST"], raw["LINE_NOT_VISIBLE"],
                                                 raw["ERR_BIT_1"], raw["LDW"], raw["ERR_BIT_2"], raw["BIT_1"],
                                                 raw["STEERING_ANGLE"], raw["ANGLE_ENABLED"])
            assert (published - raw["CHKSUM"]) % 256 == short, (angle_raw, counter)


def test_gms_command_goes_out_at_its_declared_period(tmp_path):
    """GM's EPS faults on steering commands closer than 15 ms; openpilot sends one every third
    100 Hz frame. The profile declares the command at every 4th loop cycle (30 Hz)."""
    fam = FAMILIES["gm-global-a"]
    boot = boot_of(write_vendor_profile(tmp_path, with_periods(fam.profile(), fam.periods)))
    cmd = boot.params.protocol.command
    assert cmd.period == pytest.approx(4 * CYCLE)
    res = simulate(boot.params, build_node(boot), 2.0, keep_frames=True)
    times = [f.timestamp for f in res.frames if f.arbitration_id == cmd.frame_id and not f.is_rx]
    assert min(b - a for a, b in zip(times, times[1:])) >= 0.015
    assert (times[-1] - times[0]) / (len(times) - 1) == pytest.approx(4 * CYCLE, rel=0.01)


def test_hgs_sim_records_the_units_rates_and_its_trial_replays(family, tmp_path, capsys):
    """``hgs sim`` with the profile: the trial's log holds each steering message at its rate,
    and its replay reproduces every command."""
    name, fam, path = family
    trial = tmp_path / "trial"
    assert hgs(["sim", "--set", f"unit={path}", "--duration", "3", "--out", str(trial), "--json"]) == 0
    capsys.readouterr()
    assert hgs(["replay", str(trial), "--compare", "--json"]) == 0
    replay = json.loads(capsys.readouterr().out)
    counts = {int(i, 16): n for i, n in replay["ids"]["counts"].items()}
    for frame_id, (msg_name, period) in steering_periods(boot_of(path)).items():
        assert counts[frame_id] == pytest.approx(3.0 / period, abs=1), msg_name
        assert replay["integrity"][msg_name]["accepted"] == counts[frame_id], msg_name
    assert replay["compare"]["identical"] and replay["compare"]["compared_commands"] > 0


# ---------------------------------------------------------------------------
# the threaded emulator on a bus


def test_the_emulator_on_a_bus_sends_each_message_at_its_period(family):
    name, fam, path = family
    boot = boot_of(path)
    channel = new_channel()
    observer = Observer(channel)
    bus = virtual_bus(channel)
    emu = Emulator(build_node(boot), bus, boot.params.period)
    thread = threading.Thread(target=emu.run, kwargs={"duration_s": 1.5}, daemon=True)
    try:
        thread.start()
        thread.join(timeout=10.0)
        assert not thread.is_alive()
    finally:
        emu.stop()
        bus.shutdown()
        observer.close()
    for frame_id, (msg_name, period) in steering_periods(boot).items():
        times = [m.timestamp for m in observer.frames(frame_id)]
        assert len(times) == pytest.approx(1.5 / period, abs=1), msg_name
        mean = (times[-1] - times[0]) / (len(times) - 1)
        assert mean == pytest.approx(period, rel=0.10), msg_name  # commissioning's tolerance


# ---------------------------------------------------------------------------
# hgs commission against the emulated unit


@pytest.mark.slow
def test_commission_passes_against_the_emulated_unit_at_its_periods(family, tmp_path):
    name, fam, path = family
    rc = hgs(["commission", "--yes", "--json", "--dir", str(tmp_path), "--set", f"bus.channel={new_channel()}",
              "--set", f"unit={path}"])
    report = json.loads(next(Path(tmp_path).glob("*/*/report.json")).read_text())
    feeds = report["checks"][0]
    assert feeds["name"] == "feeds" and feeds["passed"], feeds["message"]
    for msg_name, period in fam.periods.items():
        if msg_name in feeds["figures"]:
            assert feeds["figures"][msg_name]["rate_hz"] == pytest.approx(1.0 / period, rel=0.10), msg_name
    assert {n for n in fam.periods if n in feeds["figures"]} == {n for n, _ in steering_periods(boot_of(path)).values()}
    assert rc == 0, report["first_problem"]


def test_commissioning_sends_gms_command_at_its_declared_period(tmp_path):
    """The commissioning link runs the step's command phase with the step's schedule: on GM's
    profile it sends a command every 4th cycle (never two closer than 15 ms), nothing between."""
    from hgs_runtime.commission.routine import commission_link

    fam = FAMILIES["gm-global-a"]
    boot = boot_of(write_vendor_profile(tmp_path, with_periods(fam.profile(), fam.periods)))
    channel = new_channel()
    with can.Bus(interface="virtual", channel=channel) as bus, \
            can.Bus(interface="virtual", channel=channel) as observer:
        link = commission_link(bus, boot.params)
        for k in range(40):
            link._command(0.0, False, k * CYCLE)
        seen = []
        while (msg := observer.recv(timeout=0.05)) is not None:
            seen.append(msg)
    cmd_id = boot.params.protocol.command.frame_id
    assert sum(m.arbitration_id == cmd_id for m in seen) == 10  # on the bus: one frame per due cycle
    assert [round(row.t / CYCLE) for row in link.commands] == list(range(0, 40, 4))
