"""The command read back on layouts whose enable is not a signal of the torque's own message:
the enable in a further command message, a mode request in the torque's message, and a unit
profile (sensodrive) whose mode request, in its own message, is the enable."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from hgs_runtime.configuration.startup import start_up
from hgs_runtime.core.command import CommandLayout, encode_command, encode_extras, read_back, zero_frame_reads_back
from hgs_runtime.configuration.settings import config_dir, load_config
from hgs_runtime.configuration.params import build_params

from stepkit import ControlValues, Rig, reference_steering_inline

REFERENCE_DBC = config_dir().parent / "dbc" / "hgs_eps.dbc"
TORQUE_CMD_ENABLE = ' SG_ Enable : 16|1@1+ (1,0) [0|1] "" EPS\n'
# a further command message of the runtime's: the enable alone, with counter and CRC
ENABLE_MSG = ('\nBO_ 257 HGS_Enable: 8 HGS\n SG_ Enable : 0|1@1+ (1,0) [0|1] "" EPS\n'
              ' SG_ Counter : 52|4@1+ (1,0) [0|15] "" EPS\n SG_ CRC : 56|8@1+ (1,0) [0|255] "" EPS\n')
# the torque message with a mode request byte in place of the enable bit
MODE_SIG = ' SG_ ModeRequest : 24|8@1+ (1,0) [0|255] "" EPS\n'


def _params(tmp_path: Path, dbc_edit, command: dict, messages: dict):
    raw = yaml.safe_load((config_dir() / "default.yaml").read_text())
    (tmp_path / "eps.dbc").write_text(dbc_edit(REFERENCE_DBC.read_text()))
    raw["protocol"]["dbc"] = str(tmp_path / "eps.dbc")
    # the reference unit mapped inline (as its profile maps it), the command as the test gives it
    sig, msg = reference_steering_inline(raw)
    sig["command"] = command
    msg.update(messages)
    path = tmp_path / "layout.yaml"
    path.write_text(yaml.safe_dump(raw))
    return build_params(load_config(path))


def _enable_apart(dbc: str) -> str:
    """HGS_TorqueCommand keeps its torque (the enable bit left unmapped); HGS_Enable carries the enable."""
    return dbc.replace(' SG_ CRC : 56|8@1+ (1,0) [0|255] "" EPS\n\nBO_ 272',
                       ' SG_ CRC : 56|8@1+ (1,0) [0|255] "" EPS\n' + ENABLE_MSG + '\nBO_ 272', 1)


@pytest.fixture(scope="module")
def enable_apart(tmp_path_factory):
    dbc = REFERENCE_DBC.read_text()
    assert ' SG_ CRC : 56|8@1+ (1,0) [0|255] "" EPS\n\nBO_ 272' in dbc
    return _params(tmp_path_factory.mktemp("enable-apart"), _enable_apart,
                   {"torque_request": "HGS_TorqueCommand.TorqueRequest", "enable": "HGS_Enable.Enable"},
                   {"HGS_TorqueCommand": {"counter": "Counter", "crc": "CRC"},
                    "HGS_Enable": {"counter": "Counter", "crc": "CRC"}})


def _layout(params, **lifecycle) -> CommandLayout:
    return CommandLayout(params.protocol.command, params.protocol.command_extra, **lifecycle)


def test_the_enable_of_a_further_message_is_written_there(enable_apart):
    """Rule "Enable" in a further command message: the extra message carries the enable the
    phase decided (1 enabled, 0 disabled); the torque's message carries no enable at all."""
    layout = _layout(enable_apart)
    assert layout.enable_i < 0 and layout.mode_i < 0 and layout.enable_part == 0
    extra = enable_apart.protocol.command_extra[0]
    on, off = encode_extras(layout, True, 3), encode_extras(layout, False, 3)
    assert extra.check(on[0], 8)[1][extra.logical.index("enable")] == 1.0
    assert extra.check(off[0], 8)[1][extra.logical.index("enable")] == 0.0
    assert extra.check(on[0], 8)[2] == 3  # the command counter, in the extra's own counter


def test_a_frame_whose_extra_message_reads_back_enabled_or_disabled_is_judged_so(enable_apart):
    """Read back "as a receiver decodes it": the enable comes from the extra message, not from the
    torque (a disabled extra with a torque is disabled, an enabled one with 0 N·m is enabled)."""
    layout = _layout(enable_apart)
    payload = encode_command(layout, 1.25, True, 5)
    assert read_back(layout, payload, encode_extras(layout, True, 5)) == (1.25, True)
    assert read_back(layout, payload, encode_extras(layout, False, 5)) == (1.25, False)
    zero = encode_command(layout, 0.0, False, 5)
    assert read_back(layout, zero, encode_extras(layout, True, 5)) == (0.0, True)
    assert zero_frame_reads_back(enable_apart.protocol.command, enable_apart.protocol.command_extra)


def test_a_frame_whose_extra_message_is_unreadable_is_judged_unreadable(enable_apart):
    """Read back: an extra message that fails its own check (CRC spoilt) makes the whole command
    unreadable (NaN, disabled), though the torque's message is good."""
    layout = _layout(enable_apart)
    payload = encode_command(layout, 1.25, True, 5)
    extra = bytearray(encode_extras(layout, True, 5)[0])
    extra[7] ^= 0xFF
    torque, enable = read_back(layout, payload, (bytes(extra),))
    assert math.isnan(torque) and not enable


def test_the_step_sends_the_enable_in_the_further_message(enable_apart):
    """The step's command on this layout: the extra message goes out each cycle, and the phase's
    own read back of it is the command's enable (active guidance: enabled, with a torque)."""
    rig = Rig(params=enable_apart)
    rig.control = ControlValues(enable_request=1, preset=1)
    rig.vehicle.offset = 0.8
    c = rig.settle(0.5)
    layout = _layout(enable_apart)
    extras = c.outputs.extra
    assert len(extras) == 1
    torque, enable = read_back(layout, c.command, extras)
    assert enable == c.enable and torque == c.torque
    assert c.torque != 0.0 and c.enable


@pytest.fixture(scope="module")
def mode_in_torque(tmp_path_factory):
    return _params(tmp_path_factory.mktemp("mode-in-torque"),
                   lambda dbc: dbc.replace(TORQUE_CMD_ENABLE, TORQUE_CMD_ENABLE + MODE_SIG, 1),
                   {"torque_request": "HGS_TorqueCommand.TorqueRequest",
                    "mode_request": "HGS_TorqueCommand.ModeRequest"},
                   {"HGS_TorqueCommand": {"counter": "Counter", "crc": "CRC"}})


def test_a_mode_request_in_the_torque_message_is_the_enable(mode_in_torque):
    """Lifecycle units: the mode request written into the torque's message is the one asked for
    (the idle request when none is), and the frame reads back enabled exactly when it is the on request."""
    layout = _layout(mode_in_torque, mode_on=0x14, mode_idle=0x10)
    assert layout.mode_i >= 0 and layout.enable_i < 0 and layout.extras == ()
    cmd = mode_in_torque.protocol.command
    on = encode_command(layout, 0.5, True, 2, 0x14)
    assert cmd.check(on, 8)[1][cmd.logical.index("mode_request")] == 0x14
    assert read_back(layout, on) == (0.5, True)
    assert read_back(layout, encode_command(layout, 0.5, True, 2, 0x12)) == (0.5, False)  # switching on: not yet
    idle = encode_command(layout, 0.0, False, 2)
    assert cmd.check(idle, 8)[1][cmd.logical.index("mode_request")] == 0x10
    assert read_back(layout, idle) == (0.0, False)
    assert zero_frame_reads_back(cmd, (), 0x14, 0x10)
    assert not zero_frame_reads_back(cmd, (), 0x10, 0x10)  # a unit whose idle request is its on request


def test_sensodrive_reads_its_enable_back_from_the_mode_request_message():
    """--set unit=sensodrive: the enable is "the mode request (in SENSO_ModeRequest, not the
    torque's message) is 0x14"; another request, or the idle 0x10, reads back disabled."""
    params = build_params(load_config(overrides=["unit=sensodrive"]))
    p = params.protocol
    layout = CommandLayout(p.command, p.command_extra, mode_on=0x14, mode_idle=0x10)
    assert layout.enable_i < 0 and layout.mode_i < 0 and layout.enable_part < 0 and layout.mode_part == 0
    payload = encode_command(layout, 1.5, True, 0)
    assert read_back(layout, payload, encode_extras(layout, True, 0, 0x14)) == (1.5, True)
    assert read_back(layout, payload, encode_extras(layout, True, 0, 0x12)) == (1.5, False)
    assert read_back(layout, payload, encode_extras(layout, False, 0)) == (1.5, False)
    extra = p.command_extra[0]
    assert extra.check(encode_extras(layout, False, 0)[0], 8)[1][extra.logical.index("mode_request")] == 0x10


def test_a_steering_feed_of_two_messages_has_no_sample_until_both_have_sent():
    """Feeds, several steering messages: the combined sample is None until every message has sent
    one (honda-lkas without STEERING_SENSORS: never a steering sample, the feed goes stale)."""
    from hgs_runtime.sim.node import build_node
    from unitkit import step_frames as _step_frames
    cfg, params = build_params_of("honda-lkas")
    node = build_node(start_up(cfg, simulated=True, params=params))
    sensors = params.protocol.steering_parts[1].frame_id

    def frames(k):
        return [f for f in node.frames(k * params.period) if f.arbitration_id != sensors]

    _, outs = _step_frames(params, frames, cycles=3)
    assert all(not math.isfinite(rec.steering_age_s) for _, rec in outs)  # no sample: no age
    _, full = _step_frames(params, lambda k: node.frames(k * params.period), cycles=3)
    assert math.isfinite(full[-1][1].steering_age_s)  # both messages sent: a sample, dated


def build_params_of(unit: str):
    cfg = load_config(overrides=[f"unit={unit}"])
    return cfg, build_params(cfg)
