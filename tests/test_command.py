"""The command phase (hgs_runtime/core/command.py): limiter → enable → encode → read back →
independent check, on every command layout the protocol allows (the enable in the torque's
message, first or after the torque; no enable at all; the enable or a lifecycle's mode request in
a further message; a mode request in the torque's message), and the command counter through the
step. Each test states the rule it holds."""

from __future__ import annotations

import math
import tempfile
from functools import lru_cache
from pathlib import Path

import pytest
import yaml

from hgs_runtime.core.checker import Envelope, Violation
from hgs_runtime.core.command import (CommandConfig, CommandLayout, CommandState, command, dt_since_command, due,
                                 encode_command, encode_extras, read_back, zero_frame_reads_back)
from hgs_runtime.configuration.settings import config_dir, load_config
from hgs_runtime.core.limits import Limits
from hgs_runtime.configuration.params import load_protocol
from hgs_runtime.core.supervisor import Fault, Mode, State, Supervision

from cankit import decode_command
from stepkit import Rig, params_for

DT = 1.0 / 120.0
LIM = Limits(max_torque=5.0, rate_up=5.0, rate_down=20.0, ramp_in_s=1.0, ramp_out_s=0.5, resolution=0.001)
ENV = Envelope(max_torque=5.0, rate_up=5.0, rate_down=20.0, min_ramp_in_s=1.0, min_ramp_out_s=0.5,
               resolution=0.001)
CFG = CommandConfig(limits=LIM, envelope=ENV, period=DT)
# a limiter far looser than the unit's envelope: its commands are the checker's to refuse
LOOSE = CommandConfig(limits=Limits(max_torque=20.0, rate_up=1e6, rate_down=1e6, ramp_in_s=1.0, ramp_out_s=0.5,
                                    resolution=0.001), envelope=ENV, period=DT)
ON, IDLE = 0x14, 0x10  # the sensodrive lifecycle's on and idle requests

REFERENCE_DBC = config_dir().parent / "dbc" / "hgs_eps.dbc"
STEERING = {"driver_torque": "EPS_Status.DriverTorque", "wheel_angle": "EPS_Status.WheelAngle",
            "wheel_rate": "EPS_Status.WheelRate", "motor_torque": "EPS_Status.MotorTorque",
            "unit_state": "EPS_Status.UnitState"}
TORQUE = "HGS_TorqueCommand.TorqueRequest"
CRC_LINE = ' SG_ CRC : 56|8@1+ (1,0) [0|255] "" EPS\n'
ENABLE_MSG = ('\nBO_ 257 HGS_Enable: 8 HGS\n SG_ Enable : 0|1@1+ (1,0) [0|1] "" EPS\n'
              ' SG_ Counter : 52|4@1+ (1,0) [0|15] "" EPS\n' + CRC_LINE)
MODE_SIG = ' SG_ ModeRequest : 24|8@1+ (1,0) [0|255] "" EPS\n'


def _protocol(tmp: Path, command: dict, messages: dict, dbc_edit=lambda text: text):
    """The reference unit mapped inline, its command mapped as ``command`` (in that order)."""
    raw = yaml.safe_load((config_dir() / "default.yaml").read_text())
    (tmp / "eps.dbc").write_text(dbc_edit(REFERENCE_DBC.read_text()))
    raw["unit"] = None
    raw["protocol"]["dbc"] = str(tmp / "eps.dbc")
    raw["protocol"]["signals"]["steering"] = dict(STEERING)
    raw["protocol"]["signals"]["command"] = command
    raw["protocol"]["messages"].update({"EPS_Status": {"counter": "Counter", "crc": "CRC"}, **messages})
    path = tmp / "layout.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return load_protocol(load_config(path))


COUNTED = {"HGS_TorqueCommand": {"counter": "Counter", "crc": "CRC"}}


@lru_cache(maxsize=1)
def _all_protocols() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        return _layout_protocols(Path(tmp))


def _layout_protocols(tmp: Path) -> dict:
    def made(name, command, messages=COUNTED, dbc_edit=lambda text: text):
        (tmp / name).mkdir()
        return _protocol(tmp / name, command, messages, dbc_edit)

    return {
        "reference": params_for().protocol,
        # the enable mapped before the torque: the enable is the message's first logical signal
        "enable_first": made("enable-first", {"enable": "HGS_TorqueCommand.Enable", "torque_request": TORQUE}),
        # no enable at all: a torque other than 0 is the enable
        "torque_only": made("torque-only", {"torque_request": TORQUE}),
        # a mode request (first) in the torque's message
        "mode_first": made("mode-first", {"mode_request": "HGS_TorqueCommand.ModeRequest", "torque_request": TORQUE},
                           dbc_edit=lambda t: t.replace(' SG_ Enable : 16|1@1+ (1,0) [0|1] "" EPS\n', MODE_SIG, 1)),
        # the enable in a further message of its own, with counter and CRC
        "enable_apart": made("enable-apart", {"torque_request": TORQUE, "enable": "HGS_Enable.Enable"},
                             {**COUNTED, "HGS_Enable": {"counter": "Counter", "crc": "CRC"}},
                             lambda t: t.replace(CRC_LINE + "\nBO_ 272", CRC_LINE + ENABLE_MSG + "\nBO_ 272", 1)),
        # the mode request in a further message without a counter (no counter anywhere)
        "sensodrive": params_for(["unit=sensodrive"]).protocol,
    }


@pytest.fixture()
def protocols() -> dict:
    """The protocols of each command layout (built once: they do not depend on the phase)."""
    return _all_protocols()


def _layout(protocols, name: str, **lifecycle) -> CommandLayout:
    p = protocols[name]
    if name in ("sensodrive", "mode_first") and not lifecycle:
        lifecycle = {"mode_on": ON, "mode_idle": IDLE}
    return CommandLayout(p.command, p.command_extra, **lifecycle)


def _field(codec, payload: bytes, name: str) -> float:
    return codec.check(payload, len(payload))[1][codec.logical.index(name)]


def _counter(codec, payload: bytes) -> int:
    return codec.check(payload, len(payload))[2]


def _active(gain: float = 1.0) -> Supervision:
    return Supervision(mode=Mode.NORMAL, gain=gain, requested_prev=True, state=State.ACTIVE)


def _fault() -> Supervision:
    return Supervision(mode=Mode.FAULT, fault=Fault.BUS_ERROR, state=State.FAULT)


def _idle() -> Supervision:
    return Supervision(mode=Mode.NORMAL, gain=0.0, state=State.STANDBY)


def _run(layout, state=None, raw=0.0, sv=None, sv_prev=None, tx_failed=0, t=1.0, dt=DT, cfg=CFG, request=-1,
         events=None):
    sv = sv if sv is not None else _active()
    return command(cfg, layout, state if state is not None else CommandState(sent_t=t - dt), raw, sv,
                   sv_prev if sv_prev is not None else sv, tx_failed, t, dt, events if events is not None else [],
                   request)


# ---------------------------------------------------------------------------
# the layouts: what each writes and reads back


def test_the_layouts_find_their_signals(protocols):
    """Layouts: each signal is found where the protocol maps it (the enable or mode request of
    the torque's message, or the further message that carries it), and nowhere else."""
    ref = _layout(protocols, "reference")
    assert (ref.torque_i, ref.enable_i, ref.mode_i, ref.enable_part, ref.mode_part) == (0, 1, -1, -1, -1)
    first = _layout(protocols, "enable_first")
    assert (first.enable_i, first.torque_i, first.fields) == (0, 1, 2) and first.extras == ()
    mode = _layout(protocols, "mode_first")
    assert (mode.mode_i, mode.torque_i, mode.enable_i) == (0, 1, -1) and mode.extras == ()
    apart = _layout(protocols, "enable_apart")
    assert (apart.enable_i, apart.mode_i, apart.enable_part, apart.mode_part) == (-1, -1, 0, -1)
    assert (apart.extras[0].enable_i, apart.extras[0].mode_i, apart.extras[0].fields) == (0, -1, 1)
    senso = _layout(protocols, "sensodrive")
    assert (senso.enable_i, senso.mode_i, senso.enable_part, senso.mode_part) == (-1, -1, -1, 0)
    assert (senso.extras[0].mode_i, senso.extras[0].enable_i) == (0, -1)
    assert senso.modulus == 0 and senso.extras[0].modulus == 0 and apart.extras[0].modulus == 16
    assert _layout(protocols, "reference").modulus == 16


@pytest.mark.parametrize("name", ["reference", "enable_first"])
def test_the_enable_bit_reads_back_as_written(protocols, name):
    """Rule "Enable" (torque's message): the frame carries the enable the phase decided, and the
    read back is the receiver's: enabled or not, with 0 N·m or a torque."""
    layout = _layout(protocols, name)
    for torque in (0.0, 1.25, -2.5):
        for enable in (False, True):
            payload = encode_command(layout, torque, enable, 3)
            assert _field(protocols[name].command, payload, "enable") == (1.0 if enable else 0.0)
            assert read_back(layout, payload) == (torque, enable)


def test_without_an_enable_signal_a_torque_is_the_enable(protocols):
    """Rule "Enable", a command without an enable signal: the receiver sees a torque other than
    0 as enabled and 0 N·m as disabled, whatever the phase decided."""
    layout = _layout(protocols, "torque_only")
    assert read_back(layout, encode_command(layout, 0.0, True, 0)) == (0.0, False)
    assert read_back(layout, encode_command(layout, 1.0, False, 0)) == (1.0, True)
    assert read_back(layout, encode_command(layout, -0.5, True, 0)) == (-0.5, True)
    assert zero_frame_reads_back(protocols["torque_only"].command)


def test_a_mode_request_in_the_torque_message_is_the_enable(protocols):
    """Lifecycle units: the mode request (the first signal of the torque's message here) is the
    one asked for, the idle request when none is; the frame reads back enabled exactly when it
    is the on request, and a request 0 is written as 0 (not taken for "none")."""
    codec = protocols["mode_first"].command
    layout = _layout(protocols, "mode_first")
    on = encode_command(layout, 0.5, True, 2, ON)
    assert _field(codec, on, "mode_request") == ON and read_back(layout, on) == (0.5, True)
    assert read_back(layout, encode_command(layout, 0.5, True, 2, 0x12)) == (0.5, False)
    idle = encode_command(layout, 0.0, False, 2)
    assert _field(codec, idle, "mode_request") == IDLE and read_back(layout, idle) == (0.0, False)
    zero = CommandLayout(codec, mode_on=0, mode_idle=IDLE)
    assert _field(codec, encode_command(zero, 0.0, True, 2, 0), "mode_request") == 0
    assert read_back(zero, encode_command(zero, 0.0, True, 2, 0)) == (0.0, True)
    # a layout made without a lifecycle requests mode 0 when idle
    plain = CommandLayout(codec)
    assert _field(codec, encode_command(plain, 0.0, False, 0), "mode_request") == 0.0


def test_the_enable_of_a_further_message(protocols):
    """Rule "Enable" in a further command message: the extra carries the enable (1 or 0) and the
    command counter; the read back takes the enable from it, not from the torque."""
    layout = _layout(protocols, "enable_apart")
    extra = protocols["enable_apart"].command_extra[0]
    on, off = encode_extras(layout, True, 3), encode_extras(layout, False, 3)
    assert _field(extra, on[0], "enable") == 1.0 and _field(extra, off[0], "enable") == 0.0
    assert _counter(extra, on[0]) == 3 and _counter(extra, encode_extras(layout, True, 19)[0]) == 3
    payload = encode_command(layout, 1.25, True, 5)
    assert read_back(layout, payload, encode_extras(layout, True, 5)) == (1.25, True)
    assert read_back(layout, payload, encode_extras(layout, False, 5)) == (1.25, False)
    assert read_back(layout, encode_command(layout, 0.0, False, 5), encode_extras(layout, True, 5)) == (0.0, True)


def test_the_mode_request_of_a_further_message(protocols):
    """Lifecycle units (sensodrive): the mode request in its own message is the enable: on reads
    back enabled (with 0 N·m too), another request or the idle one (no request) disabled; a
    request 0 is written as 0."""
    layout = _layout(protocols, "sensodrive")
    extra = protocols["sensodrive"].command_extra[0]
    payload = encode_command(layout, 1.5, True, 0)
    assert read_back(layout, payload, encode_extras(layout, True, 0, ON)) == (1.5, True)
    assert read_back(layout, payload, encode_extras(layout, True, 0, 0x12)) == (1.5, False)
    assert read_back(layout, payload, encode_extras(layout, True, 0)) == (1.5, False)
    assert read_back(layout, encode_command(layout, 0.0, False, 0), encode_extras(layout, False, 0, ON)) == (0.0, True)
    assert _field(extra, encode_extras(layout, False, 7)[0], "mode_request") == IDLE
    assert _field(extra, encode_extras(layout, False, 7, ON)[0], "mode_request") == ON
    zero = CommandLayout(protocols["sensodrive"].command, protocols["sensodrive"].command_extra, mode_on=0,
                         mode_idle=IDLE)
    assert _field(extra, encode_extras(zero, True, 7, 0)[0], "mode_request") == 0


@pytest.mark.parametrize("name", ["reference", "enable_apart", "sensodrive"])
def test_an_unreadable_command_reads_back_unreadable(protocols, name):
    """Read back: a command frame (or the further message with its enable) that fails its own
    check is unreadable: NaN and disabled, the checker's NON_FINITE."""
    layout = _layout(protocols, name)
    payload = encode_command(layout, 1.0, True, 4)
    extras = encode_extras(layout, True, 4, ON)
    if name == "enable_apart":
        bad = bytearray(extras[0])
        bad[7] ^= 0xFF
        torque, enable = read_back(layout, payload, (bytes(bad),))
        assert math.isnan(torque) and not enable
        short = read_back(layout, payload, (extras[0][:-1],))
        assert math.isnan(short[0]) and not short[1]
    short = read_back(layout, payload[:-1], extras)
    assert math.isnan(short[0]) and not short[1]
    if name == "reference":
        bad = bytearray(payload)
        bad[7] ^= 0xFF
        torque, enable = read_back(layout, bytes(bad))
        assert math.isnan(torque) and not enable


def test_a_zero_frame_must_read_back_zero_and_disabled(protocols):
    """Load-time rule: a layout whose zero, disabled command does not decode as exactly that (a
    unit whose idle request is its on request) is refused; every shipped kind passes."""
    for name in ("reference", "enable_first", "enable_apart"):
        assert zero_frame_reads_back(protocols[name].command, protocols[name].command_extra)
    senso = protocols["sensodrive"]
    assert zero_frame_reads_back(senso.command, senso.command_extra, ON, IDLE)
    assert not zero_frame_reads_back(senso.command, senso.command_extra, IDLE, IDLE)
    mode = protocols["mode_first"].command
    assert zero_frame_reads_back(mode, (), ON, IDLE)
    assert not zero_frame_reads_back(mode, (), IDLE, IDLE)
    assert zero_frame_reads_back(mode, (), 1)  # the idle request 0 by default is not the on request 1
    assert not zero_frame_reads_back(mode, (), 0)


# ---------------------------------------------------------------------------
# the phase


def test_the_first_command_starts_from_rest():
    """Limiter and checker from a fresh state (nothing sent yet): the first command grows from
    0 N·m at the rate limit, passes the check, carries counter 0, and one period is its dt."""
    layout = CommandLayout(params_for().protocol.command)
    fresh = CommandState()
    assert dt_since_command(CFG, fresh, 5.0) == DT
    new, cmd = command(CFG, layout, fresh, 5.0, _active(), _active(), 0, 5.0, DT, [])
    assert cmd.violation is Violation.OK and new.violations == 0
    assert cmd.torque == pytest.approx(5.0 * DT, abs=0.001) and cmd.enable
    assert _counter(params_for().protocol.command, cmd.payload) == 0 and new.counter == 1
    assert (new.sent, new.sent_t) == (cmd.torque, 5.0) and new.exact == pytest.approx(5.0 * DT)


def test_dt_is_the_time_since_the_last_command():
    """The rate limits are judged over the time since the last command, a late cycle's too."""
    assert dt_since_command(CFG, CommandState(sent_t=1.0), 1.05) == pytest.approx(0.05)
    assert dt_since_command(CFG, CommandState(sent_t=2.0), 2.0 + DT) == pytest.approx(DT)


def test_a_late_frame_grows_the_command_by_one_period_at_most(protocols):
    """Three periods since the last command (two skipped cycles): the limiter grows the command
    by one period's rate, so the checker's step bound holds at any loop rate its profile allows."""
    layout = _layout(protocols, "reference")
    state = CommandState(sent=1.0, exact=1.0, sent_t=1.0 - 3 * DT, counter=0)
    new, cmd = _run(layout, state, raw=3.0, sv=_active(), t=1.0, dt=3 * DT)
    assert cmd.torque == pytest.approx(1.0 + 5.0 * DT, abs=0.001) and cmd.violation is Violation.OK


def test_a_phase_result_holds_every_field(protocols):
    """The command phase's record: the frame as sent, its read back, the limiter's target and
    state, the check's verdict, the counter, the cycle's supervision."""
    layout = _layout(protocols, "reference")
    state = CommandState(sent=1.0, exact=1.0, sent_t=0.99, counter=6, violations=2)
    sv = _active()
    new, cmd = _run(layout, state, raw=3.0, sv=sv, t=1.0, dt=DT)
    grown = 1.0 + 5.0 * DT
    assert cmd.target == 3.0 and new.exact == pytest.approx(grown) and cmd.torque == pytest.approx(grown, abs=0.001)
    assert new.sent == cmd.torque and new.sent_t == 1.0 and new.counter == 7 and new.violations == 2
    assert cmd.enable is True and cmd.violation is Violation.OK and cmd.supervision is sv and cmd.extras == ()
    assert read_back(layout, cmd.payload) == (cmd.torque, True) and _counter(protocols["reference"].command,
                                                                             cmd.payload) == 6


def test_in_a_fault_the_command_is_zero_disabled_and_the_limiter_starts_over(protocols):
    """Rule "FAULT: zero torque at once": in a fault cycle the target, the limiter's state and
    the command are 0 N·m, disabled, not a violation of the check."""
    layout = _layout(protocols, "reference")
    new, cmd = _run(layout, CommandState(sent=2.0, exact=2.0, sent_t=0.99, counter=3), raw=4.0, sv=_fault(),
                    sv_prev=_active())
    assert (cmd.target, cmd.torque, cmd.enable, new.exact, new.sent) == (0.0, 0.0, False, 0.0, 0.0)
    assert cmd.violation is Violation.OK and new.violations == 0 and new.counter == 4
    assert read_back(layout, cmd.payload) == (0.0, False)


def test_enable_follows_the_torque_and_the_ramp_gain(protocols):
    """Rule "Enable": set while a torque is commanded or the ramp gain is above 0; a ramp-out
    that reached gain 0 still sends its decaying torque enabled; gain 0 and 0 N·m: disabled."""
    layout = _layout(protocols, "reference")
    _, engaged = _run(layout, raw=0.0, sv=_active(1.0))
    assert (engaged.torque, engaged.enable, engaged.violation) == (0.0, True, Violation.OK)
    _, half = _run(layout, raw=0.0, sv=_active(0.5))
    assert (half.torque, half.enable, half.violation) == (0.0, True, Violation.OK)
    _, fading = _run(layout, CommandState(sent=2.0, exact=2.0, sent_t=0.99), raw=3.0, sv=_idle(), sv_prev=_active())
    assert fading.torque == pytest.approx(2.0 - 20.0 * DT, abs=0.001) and fading.enable and fading.violation is Violation.OK
    _, idle = _run(layout, raw=3.0, sv=_idle())
    assert (idle.torque, idle.enable, idle.violation) == (0.0, False, Violation.OK)


def test_a_fading_command_never_grows(protocols):
    """Limiter, ramp-out (the gain falls): a target above the command is held at the command;
    with the gain steady the command grows toward its target."""
    layout = _layout(protocols, "reference")
    state = CommandState(sent=2.0, exact=2.0, sent_t=0.99)
    _, fading = _run(layout, state, raw=5.0, sv=_active(0.9), sv_prev=_active(1.0))
    assert fading.target == 2.0 and fading.torque == 2.0
    _, steady = _run(layout, state, raw=5.0, sv=_active(0.9), sv_prev=_active(0.9))
    assert steady.target == pytest.approx(4.5) and steady.torque == pytest.approx(2.0 + 5.0 * DT, abs=0.001)


def test_the_command_counter_and_a_failed_send(protocols):
    """Rule "command counter after a failed send": the counter advances each cycle; a command
    that never reached the bus (bit 0 of tx_failed) gives its counter to the next; a failed
    further message (bit 1) does not; without a counter there is nothing to count."""
    layout, codec = _layout(protocols, "reference"), protocols["reference"].command
    new, cmd = _run(layout, CommandState(sent_t=0.99, counter=5))
    assert (_counter(codec, cmd.payload), new.counter) == (5, 6)
    new, cmd = _run(layout, CommandState(sent_t=0.99, counter=5), tx_failed=1)
    assert (_counter(codec, cmd.payload), new.counter) == (4, 5)
    new, cmd = _run(layout, CommandState(sent_t=0.99, counter=0), tx_failed=1)
    assert (_counter(codec, cmd.payload), new.counter) == (15, 0)
    new, cmd = _run(layout, CommandState(sent_t=0.99, counter=5), tx_failed=2)
    assert (_counter(codec, cmd.payload), new.counter) == (5, 6)
    new, cmd = _run(layout, CommandState(sent_t=0.99, counter=15))
    assert (_counter(codec, cmd.payload), new.counter) == (15, 0)
    senso = _layout(protocols, "sensodrive")
    for failed in (0, 1):
        new, cmd = _run(senso, CommandState(sent_t=0.99), tx_failed=failed, request=ON)
        assert new.counter == 0 and cmd.violation is Violation.OK


def test_the_command_counter_runs_on_and_a_failed_send_gives_its_counter_to_the_next():
    """Rule "command counter after a failed send" (command.py)."""
    rig = Rig()
    counters = [decode_command(rig.run().command)[2] for _ in range(20)]
    assert counters == [i % 16 for i in range(20)]
    c = rig.run(tx_failed=1)  # command 19 (counter 3) never reached the bus: this one takes its counter
    assert decode_command(c.command)[2] == 3
    assert decode_command(rig.run().command)[2] == 4


def test_the_further_message_goes_out_with_the_command(protocols):
    """The further command message is sent each cycle with the phase's enable and the command
    counter; the read back of both is the command's enable."""
    layout = _layout(protocols, "enable_apart")
    extra = protocols["enable_apart"].command_extra[0]
    new, cmd = _run(layout, CommandState(sent=1.0, exact=1.0, sent_t=0.99, counter=9), raw=3.0)
    assert len(cmd.extras) == 1 and _field(extra, cmd.extras[0], "enable") == 1.0
    assert _counter(extra, cmd.extras[0]) == 9 and cmd.enable and cmd.violation is Violation.OK
    assert read_back(layout, cmd.payload, cmd.extras) == (cmd.torque, True)
    _, idle = _run(layout, raw=3.0, sv=_idle())
    assert _field(extra, idle.extras[0], "enable") == 0.0 and not idle.enable and idle.violation is Violation.OK


def test_a_lifecycle_units_request_is_its_enable(protocols):
    """Lifecycle units: the cycle's mode request goes out in the unit's message; the on request
    with a torque passes the check; in a standby (gain 0) the unit stays on at 0 N·m without
    a violation (also when its on request is 0)."""
    for name in ("sensodrive", "mode_first"):
        layout = _layout(protocols, name)
        _, cmd = _run(layout, CommandState(sent=1.0, exact=1.0, sent_t=0.99), raw=3.0, request=ON)
        assert cmd.enable and cmd.violation is Violation.OK and cmd.torque > 1.0
        assert read_back(layout, cmd.payload, cmd.extras) == (cmd.torque, True)
        _, standby = _run(layout, raw=0.0, sv=_idle(), request=ON)
        assert (standby.torque, standby.enable, standby.violation) == (0.0, True, Violation.OK)
    codec = protocols["mode_first"].command
    zero = CommandLayout(codec, mode_on=0, mode_idle=IDLE)
    _, standby = _run(zero, raw=0.0, sv=_idle(), request=0)
    assert (standby.enable, standby.violation) == (True, Violation.OK)
    assert _field(codec, standby.payload, "mode_request") == 0


def test_a_lifecycle_unit_left_on_in_a_fault_is_refused(protocols):
    """Rule "zero and disabled in a fault": a lifecycle unit's on request in a fault cycle reads
    back enabled at 0 N·m: the checker refuses it (ENABLED_WHEN_OFF), the fault OUTPUT_CHECK."""
    layout = _layout(protocols, "sensodrive")
    _, cmd = _run(layout, raw=1.0, sv=_fault(), request=ON)
    assert cmd.violation is Violation.ENABLED_WHEN_OFF and cmd.supervision.fault is Fault.OUTPUT_CHECK


@pytest.mark.parametrize("name", ["reference", "enable_apart", "sensodrive", "mode_first"])
def test_a_refused_command_goes_out_as_zero_disabled_and_latches_the_fault(protocols, name):
    """Rule "output check": a command the checker refuses (here above the envelope's bound) is
    replaced by 0 N·m disabled (every message of it), counted, reported as output_check_failed
    with the refused and the previous torque, and latches the fault OUTPUT_CHECK."""
    layout = _layout(protocols, name)
    events: list = []
    state = CommandState(sent=4.9, exact=4.9, sent_t=0.99, counter=3, violations=2)
    lifecycle = name in ("sensodrive", "mode_first")
    new, cmd = _run(layout, state, raw=9.0, cfg=LOOSE, events=events, request=ON if lifecycle else -1)
    assert cmd.violation is Violation.OVER_BOUND and cmd.target == 9.0
    assert (cmd.torque, cmd.enable, new.sent, new.exact) == (0.0, False, 0.0, 0.0)
    assert new.violations == 3 and new.sent_t == 1.0
    assert cmd.supervision.fault is Fault.OUTPUT_CHECK and cmd.supervision.state is State.FAULT
    assert events == [("output_check_failed", {"violation": "OVER_BOUND", "torque_nm": 9.0, "previous_nm": 4.9})]
    assert _field(protocols[name].command, cmd.payload, "torque_request") == 0.0
    assert len(cmd.extras) == len(layout.extras)
    if name == "reference":
        assert read_back(layout, cmd.payload) == (0.0, False) and (_counter(protocols[name].command, cmd.payload),
                                                                   new.counter) == (3, 4)
    if name == "enable_apart":
        extra = protocols[name].command_extra[0]
        assert _field(extra, cmd.extras[0], "enable") == 0.0 and _counter(extra, cmd.extras[0]) == 3
    # a lifecycle unit's frame keeps the lifecycle's request: switching the unit off is the lifecycle's
    if name == "mode_first":
        assert _field(protocols[name].command, cmd.payload, "mode_request") == ON
    if name == "sensodrive":
        assert _field(protocols[name].command_extra[0], cmd.extras[0], "mode_request") == ON


def test_an_engaged_zero_torque_with_the_gain_up_is_no_violation(protocols):
    """Rule ENABLED_WHEN_OFF judges only cycles with no guidance granted: with the ramp gain up,
    a zero torque still enabled is the normal state between guidance pushes."""
    for name in ("reference", "enable_first", "enable_apart"):
        new, cmd = _run(_layout(protocols, name), raw=0.0, sv=_active(1.0))
        assert (cmd.torque, cmd.enable, cmd.violation, new.violations) == (0.0, True, Violation.OK, 0)


# ---------------------------------------------------------------------------
# the send period: the command messages every N cycles (a command message's period_s)


SPARSE = CommandConfig(limits=LIM, envelope=ENV, period=DT, every=3)


def _cycles(layout, cfg: CommandConfig, cycles: int, raw: float = 5.0, sv_at=lambda k: _active(),
            tx_failed_at=lambda k: 0) -> list:
    """``cycles`` cycles of the command phase, called as the step calls it: (state, cmd) per cycle."""
    state, out = CommandState(), []
    prev = sv_at(0)
    for k in range(cycles):
        t = k * cfg.period
        sv = sv_at(k)
        state, cmd = command(cfg, layout, state, raw, sv, prev, tx_failed_at(k), t, dt_since_command(cfg, state, t),
                             [])
        prev = sv
        out.append((state, cmd))
    return out


def test_the_command_is_due_in_the_first_cycle_and_every_3rd_after(protocols):
    """Between due cycles the payloads are empty (nothing is sent), the state keeps the last sent
    frame and the cycle reports what the unit still holds."""
    active = _active()
    out = _cycles(_layout(protocols, "reference"), SPARSE, 12, sv_at=lambda k: active)
    assert [k for k, (_, cmd) in enumerate(out) if cmd.payload] == [0, 3, 6, 9]
    for k, (state, cmd) in enumerate(out):
        if k % 3:
            held, sent = out[k - k % 3]
            assert (cmd.payload, cmd.extras, cmd.violation) == (b"", (), Violation.OK)
            assert cmd.target == 5.0 and cmd.supervision is active  # the limiter's target, the cycle's supervision
            assert (cmd.torque, cmd.enable) == (held.sent, held.enabled) == (sent.torque, True)
            assert (state.sent_t, state.counter, state.exact) == (held.sent_t, held.counter, held.exact)
            assert state.cycle_t == pytest.approx(k * DT)
    # the refusals counted so far stay counted through a cycle that is not due
    counted = CommandState(sent=1.0, enabled=True, exact=1.0, sent_t=0.0, counter=4, violations=2)
    new, cmd = command(SPARSE, _layout(protocols, "reference"), counted, 1.0, active, active, 0, DT, DT, [])
    assert cmd.payload == b"" and (new.violations, new.counter, new.sent, new.enabled) == (2, 4, 1.0, True)


def test_further_command_messages_follow_the_commands_schedule(protocols):
    out = _cycles(_layout(protocols, "enable_apart"), SPARSE, 7)
    assert [len(cmd.extras) for _, cmd in out] == [1, 0, 0, 1, 0, 0, 1]
    assert all(cmd.enable for _, cmd in out)


def test_the_limiter_and_checker_take_the_time_between_sent_frames(protocols):
    """From rest toward 5 N·m: each sent frame grows by the rate limit over the 3 cycles since the
    last one (5 N·m/s · 0.025 s, past one loop period's 0.042 N·m), the first from rest as much,
    and the checker passes them; the supervisor's dt stays the loop's."""
    out = _cycles(_layout(protocols, "reference"), SPARSE, 30)
    sent = [(k * DT, cmd.torque) for k, (_, cmd) in enumerate(out) if cmd.payload]
    assert sent[0] == (0.0, pytest.approx(5.0 * 0.025, abs=0.001))
    steps = [(t1 - t0, b - a) for (t0, a), (t1, b) in zip(sent, sent[1:])]
    assert all(dt == pytest.approx(0.025) for dt, _ in steps)
    assert all(d == pytest.approx(5.0 * 0.025, abs=0.001) for _, d in steps)
    assert all(d <= ENV.rate_up * dt + ENV.resolution and d <= ENV.max_step for dt, d in steps)
    assert all(cmd.violation is Violation.OK for _, cmd in out)
    assert dt_since_command(SPARSE, out[-1][0], 30 * DT) == pytest.approx(DT)


def test_the_checker_judges_a_frame_over_the_time_since_the_last_sent_one(protocols):
    """A limiter without a rate limit: 3 cycles after the last sent frame, a growth within 5 N·m/s
    over 0.025 s passes, a faster one is refused (a zero, disabled frame instead)."""
    layout = _layout(protocols, "reference")
    loose = CommandConfig(limits=LOOSE.limits, envelope=ENV, period=DT, every=3)
    state = CommandState(sent=1.0, enabled=True, exact=1.0, sent_t=0.0, cycle_t=2 * DT)
    events: list = []
    _, cmd = command(loose, layout, state, 1.0 + 5.0 * 0.025 - 0.002, _active(), _active(), 0, 3 * DT, DT, events)
    assert cmd.violation is Violation.OK and cmd.torque == pytest.approx(1.123)
    _, cmd = command(loose, layout, state, 1.0 + 5.0 * 0.025 + 0.01, _active(), _active(), 0, 3 * DT, DT, events)
    assert cmd.violation is Violation.RATE and (cmd.torque, cmd.enable) == (0.0, False)
    assert [e[0] for e in events] == ["output_check_failed"]


def test_a_fault_between_due_cycles_zeroes_the_command_at_the_next_due_cycle(protocols):
    """The unit's spacing forbids sending sooner: the fault's cycles between report what the unit
    still holds, and the next due frame is zero and disabled."""
    layout = _layout(protocols, "reference")
    fault, active = _fault(), _active()
    out = _cycles(layout, SPARSE, 10, sv_at=lambda k: fault if k >= 4 else active)
    assert out[3][1].torque > 0.0
    for k in (4, 5):
        cmd = out[k][1]
        assert cmd.payload == b"" and (cmd.torque, cmd.enable) == (out[3][1].torque, True)
        assert cmd.supervision is fault and cmd.target == 0.0
    zero = out[6][1]
    assert zero.payload and (zero.torque, zero.enable) == (0.0, False)
    assert read_back(layout, zero.payload) == (0.0, False)
    assert [(cmd.torque, cmd.enable) for _, cmd in out[7:9]] == [(0.0, False)] * 2  # the unit's now


def test_a_failed_send_gives_its_counter_to_the_next_sent_command(protocols):
    """The failure is known in the cycle after the send, which is not due: the counter given back
    is kept until the next due cycle."""
    layout = _layout(protocols, "reference")
    out = _cycles(layout, SPARSE, 7, tx_failed_at=lambda k: 1 if k == 4 else 0)
    codec = protocols["reference"].command
    assert [_counter(codec, cmd.payload) for _, cmd in out if cmd.payload] == [0, 1, 1]


def test_every_cycle_is_due_with_the_loops_period(protocols):
    """every 1 (the loop's period) sends each time the phase is called, as before send periods
    (commissioning calls it on its own clock); every 3 from 3 periods after the last sent frame,
    and at once after skipped cycles."""
    assert (CFG.every, CFG.send_period) == (1, DT) and SPARSE.send_period == pytest.approx(3 * DT)
    assert due(CFG, CommandState(sent_t=1.0), 1.0 + DT / 2)
    assert due(SPARSE, CommandState(), 0.0)
    assert not due(SPARSE, CommandState(sent_t=1.0), 1.0 + 2 * DT)
    assert due(SPARSE, CommandState(sent_t=1.0), 1.0 + 3 * DT)
    assert due(SPARSE, CommandState(sent_t=1.0), 1.0 + 5 * DT)


def test_after_a_skipped_cycle_the_checker_judges_the_frame_over_both_periods(protocols):
    """The checker's dt is the time since the last sent frame, not one period: a limiter that
    let a frame grow by 1.5 periods' worth of the envelope's rate after a skipped cycle (two
    periods since the last frame) passes the checker; 2.5 periods' worth is refused."""
    layout = _layout(protocols, "reference")
    loose = CommandConfig(limits=LOOSE.limits, envelope=ENV, period=DT)
    state = CommandState(sent=1.0, enabled=True, exact=1.0, sent_t=0.0)
    _, cmd = command(loose, layout, state, 1.0 + 1.5 * ENV.rate_up * DT, _active(), _active(), 0, 2 * DT, 2 * DT, [])
    assert cmd.violation is Violation.OK and cmd.torque == pytest.approx(1.0 + 1.5 * ENV.rate_up * DT, abs=0.001)
    _, cmd = command(loose, layout, state, 1.0 + 2.5 * ENV.rate_up * DT, _active(), _active(), 0, 2 * DT, 2 * DT, [])
    assert cmd.violation is Violation.RATE
