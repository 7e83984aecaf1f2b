"""Per-message send periods of the runtime's outgoing command messages (``period_s`` on a
command message): sent every N cycles, other periods refused at start-up, the envelope's rates
judged against the command's own rate, in the lock-step simulation, the step, the live loop and
the replay of a log recorded so. The command phase's own rules (the schedule, limiter and checker
over the time between sent frames, a fault between due cycles): tests/test_command.py."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml

from hgs_runtime.configuration.settings import config_dir, load_config
from hgs_runtime.configuration.startup import start_up
from hgs_runtime.core.step import CycleInputs, initial_state, step
from hgs_runtime.core.supervisor import Fault, State
from hgs_runtime.recording.trial import record_sim
from hgs_runtime.replay import load_trial_config, read_log, replay
from hgs_runtime.sim.lockstep import simulate
from hgs_runtime.sim.node import Injection, build_node
from hgs_runtime.values import ConfigError

T = 1.0 / 120.0
CMD = "HGS_TorqueCommand"
PULSE = ("sim.pulse=true", "sim.pulse_start_s=1")  # the driver drifts off at 1 s: guidance torque to send


def write_unit(tmp_path: Path, name: str = "reference", periods: dict | None = None, **envelope) -> Path:
    """A copy of shipped profile ``name`` in ``tmp_path`` with ``period_s`` set per message and
    ``envelope`` keys replaced."""
    src = config_dir() / "units" / f"{name}.yaml"
    data = yaml.safe_load(src.read_text(encoding="utf-8"))
    dbc = data["dbc"]
    data["dbc"] = str((src.parent / dbc).resolve()) if isinstance(dbc, str) else [
        str((src.parent / d).resolve()) for d in dbc]
    if data.get("runtime_dbc"):
        data["runtime_dbc"] = str((src.parent / data["runtime_dbc"]).resolve())
    messages = data.setdefault("messages", {})
    for message, period in (periods or {}).items():
        messages.setdefault(message, {})["period_s"] = period
    data["envelope"].update(envelope)
    path = tmp_path / f"{name}-periods.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def boot_of(path: Path, *more: str):
    return start_up(load_config(overrides=[f"unit={path}", *more]), simulated=True)


def refused(path: Path, *more: str) -> ConfigError:
    with pytest.raises(ConfigError) as ei:
        boot_of(path, *more)
    return ei.value


def decode_final(proto, msg) -> tuple[float, bool]:
    """(torque, enable) of a command frame on the bus."""
    codec = proto.command
    values = codec.check(bytes(msg.data), msg.dlc)[1]
    return values[codec.logical.index("torque_request")], bool(values[codec.logical.index("enable")])


def sent_cycles(frames, frame_id: int) -> list[int]:
    """The cycles in which the runtime sent a frame of ``frame_id`` (lock-step times are k·T)."""
    return [round(f.timestamp / T) for f in frames if not f.is_rx and f.arbitration_id == frame_id]


# ---------------------------------------------------------------------------
# the lock-step simulation


def test_a_command_every_3_cycles_goes_out_every_3rd_cycle_and_the_status_every_cycle(tmp_path):
    boot = boot_of(write_unit(tmp_path, periods={CMD: 0.025}), *PULSE)
    params = boot.params
    assert (params.config.command.every, params.config.command.send_period) == (3, pytest.approx(0.025))
    res = simulate(params, build_node(boot), duration_s=4.0, keep_frames=True)
    n = len(res.records)
    cmd_id = params.protocol.command.frame_id
    assert sent_cycles(res.frames, cmd_id) == list(range(0, n, 3))
    assert sent_cycles(res.frames, params.protocol.status.frame_id) == list(range(n))
    # guidance is on and torque reaches the unit: the sparse command drives the wheel
    assert any(r.state == State.ACTIVE for r in res.records)
    assert max(abs(r.guidance_torque_nm) for r in res.records) > 0.1


def test_further_command_messages_share_the_commands_schedule(tmp_path):
    """SensoDrive's mode request beside its torque: both every 3rd cycle, and the unit is switched
    on and guided as with a command every cycle."""
    path = write_unit(tmp_path, "sensodrive", periods={"SENSO_Torque": 0.025, "SENSO_ModeRequest": 0.025})
    boot = boot_of(path, *PULSE)
    params = boot.params
    res = simulate(params, build_node(boot), duration_s=4.0, keep_frames=True)
    n = len(res.records)
    expected = list(range(0, n, 3))
    assert sent_cycles(res.frames, params.protocol.command.frame_id) == expected
    assert sent_cycles(res.frames, params.protocol.command_extra[0].frame_id) == expected
    assert any(r.state == State.ACTIVE and r.guidance_torque_nm != 0.0 for r in res.records)


def test_further_command_messages_at_another_period_are_refused(tmp_path):
    path = write_unit(tmp_path, "sensodrive", periods={"SENSO_Torque": 0.025})
    e = refused(path)
    assert (e.file, e.key) == (str(path), "messages.SENSO_ModeRequest.period_s")
    assert "the period of the command message SENSO_Torque: 0.025 (every 3 cycles)" in str(e)
    assert "sent together" in str(e)


# ---------------------------------------------------------------------------
# which periods are taken


def test_a_period_that_is_no_whole_multiple_of_the_loops_is_refused(tmp_path):
    path = write_unit(tmp_path, periods={CMD: 0.03})
    e = refused(path)
    assert (e.file, e.key) == (str(path), f"messages.{CMD}.period_s")
    assert "0.025 (every 3 cycles) or 0.03333 (every 4)" in str(e) and "got 0.03" in str(e)
    assert "0.008333 s at rate_hz 120" in str(e)


def test_a_period_shorter_than_the_loops_is_refused(tmp_path):
    path = write_unit(tmp_path, periods={CMD: 0.004})
    e = refused(path)
    assert (e.file, e.key) == (str(path), f"messages.{CMD}.period_s")
    assert "0.008333 (every cycle) or 0.01667 (every 2)" in str(e)


@pytest.mark.parametrize("period, every", [(0.0, 1), (T, 1), (2 * T, 2), (0.025, 3), (0.03333, 4), (0.1, 12)])
def test_the_loops_period_and_its_whole_multiples_are_taken(tmp_path, period, every):
    """0 and the loop's own period send every cycle; a multiple given to four figures (as the
    refusal prints them) is that multiple."""
    assert boot_of(write_unit(tmp_path, periods={CMD: period})).params.config.command.every == every


def test_the_period_follows_the_loop_rate(tmp_path):
    """The same 0.03 s is every 3 cycles of a 100 Hz loop (refused at 120 Hz above)."""
    path = write_unit(tmp_path, periods={CMD: 0.03})
    assert boot_of(path, "rate_hz=100").params.config.command.every == 3


def test_the_envelopes_rates_judge_the_commands_own_rate(tmp_path):
    """A 10 Hz command against min_rate_hz 20 is refused at start-up (the loop's 120 Hz would
    pass); a 40 Hz command against max_rate_hz 50 is taken though the loop runs at 120 Hz."""
    slow = write_unit(tmp_path, periods={CMD: 0.1}, min_rate_hz=20, max_rate_hz=200)
    e = refused(slow)
    assert (e.file, e.key) == (str(slow), f"messages.{CMD}.period_s")
    assert "a command period of 0.005 to 0.05 s (min_rate_hz 20 to max_rate_hz 200)" in str(e)
    assert "got 0.1 s (10 Hz)" in str(e)
    capped = write_unit(tmp_path, periods={CMD: 0.025}, max_rate_hz=50)
    assert boot_of(capped).params.config.command.every == 3
    e = refused(write_unit(tmp_path, max_rate_hz=50))  # no period_s: the command goes out at the loop's rate
    assert e.key == "rate_hz" and "10 to 50 Hz" in str(e)


def test_the_limiters_growth_is_judged_over_the_commands_period(tmp_path):
    """max_step_nm 0.1 takes 5 N·m/s at 120 Hz (0.042 N·m a frame) but not every 3 cycles
    (0.125 N·m a frame)."""
    assert boot_of(write_unit(tmp_path, max_step_nm=0.1)).params.config.command.every == 1
    e = refused(write_unit(tmp_path, periods={CMD: 0.025}, max_step_nm=0.1))
    assert e.key == "limits.rate_up_nm_per_s"
    assert "at most 4 N·m/s at a command period of 0.025 s" in str(e)


# ---------------------------------------------------------------------------
# the step and the replay


def test_a_fault_in_a_not_due_cycle_through_the_step(tmp_path):
    """A bus error in cycle 301 (not due: 300 is) faults at once, the command goes out zero and
    disabled at cycle 303, and the status reports the fault in every cycle between."""
    boot = boot_of(write_unit(tmp_path, periods={CMD: 0.025}), *PULSE)
    params = boot.params
    node = build_node(boot)
    state = initial_state(params)
    outs = []
    for k in range(306):
        t = k * T
        state, out, rec = step(params, state, CycleInputs(k, node.frames(t), bus_error=k == 301), t)
        if out.command:
            node.receive(params.protocol.command.frame_id, out.command, params.protocol.command.length, t)
        node.advance(T)
        outs.append((out, rec))
    before, _ = outs[300]
    assert before.command and before.torque != 0.0
    for k in (301, 302):
        out, rec = outs[k]
        assert out.command == b"" and rec.state == State.FAULT and out.status is not None
        assert (rec.guidance_torque_nm, rec.enable) == (before.torque, True)  # what the unit still holds
    out, rec = outs[303]
    assert out.command and (out.torque, out.enable) == (0.0, False) and rec.state == State.FAULT


def test_the_replay_of_a_sparse_command_log_reproduces_every_command(tmp_path):
    """A simulated trial with the command every 3 cycles, recorded as the shells record it (a
    status without a command in the cycles between), replays with no difference."""
    path = write_unit(tmp_path, periods={CMD: 0.025})
    cfg = load_config(overrides=[f"unit={path}", *PULSE])
    boot = start_up(cfg, simulated=True)
    inj = [Injection.parse(s) for s in ("crc@3:0.3", "unit-fault@4.5:0.2")]
    res = simulate(boot.params, build_node(boot, injections=inj), duration_s=6.0, keep_frames=True)
    folder = tmp_path / "trial"
    record_sim(folder, cfg, boot.params, res, argv=["test"])
    rparams = start_up(load_trial_config(folder / "config.yaml"), simulated=False).params
    assert rparams.config.command.every == 3
    rp = replay(rparams, read_log(folder / "frames.blf"))
    compare = rp.report["compare"]
    n = len(res.records)
    assert compare["compared_commands"] == len(range(0, n, 3))
    assert compare["differing_commands"] == 0 and compare["identical"]
    assert [k for k, c in enumerate(rp.commands) if c] == list(range(0, n, 3))  # b"": not due
    assert [r.guidance_torque_nm for r in rp.records] == [r.guidance_torque_nm for r in res.records]
    assert [r.fault for r in rp.records] == [r.fault for r in res.records]
    assert rp.report["cycles"]["tx_failed_cycles"] == 0  # a cycle without a command was not due: no failed send
    assert any(r.fault for r in res.records)  # the injections made the replay judge a fault
    assert max(abs(r.guidance_torque_nm) for r in res.records) > 0.1


def test_the_replay_keeps_a_failed_command_send_of_a_due_cycle(tmp_path):
    """A due cycle's command missing from the log (its send failed) still gives the next cycle
    tx_failed, as live: the next due command reuses its counter and the step faults SEND_FAILED."""
    path = write_unit(tmp_path, periods={CMD: 0.025})
    cfg = load_config(overrides=[f"unit={path}"])
    boot = start_up(cfg, simulated=True)
    res = simulate(boot.params, build_node(boot), duration_s=2.0, keep_frames=True)
    cmd_id = boot.params.protocol.command.frame_id
    lost = 90  # a due cycle
    res.frames = [f for f in res.frames
                  if f.is_rx or f.arbitration_id != cmd_id or round(f.timestamp / T) != lost]
    folder = tmp_path / "trial"
    record_sim(folder, cfg, boot.params, res, argv=["test"])
    rparams = start_up(load_trial_config(folder / "config.yaml"), simulated=False).params
    rp = replay(rparams, read_log(folder / "frames.blf"))
    faults = [r.fault for r in rp.records]
    assert faults[lost] == 0 and faults[lost + 1] == Fault.SEND_FAILED
    assert rp.report["cycles"]["tx_failed_cycles"] == 1
    assert all(f == 0 for f in faults[:lost + 1])


# ---------------------------------------------------------------------------
# the live loop


def test_the_live_loop_sends_the_command_every_3rd_cycle_and_spaces_the_final_frame(tmp_path):
    """On the virtual bus against the fake unit: a command frame in the cycles the step made
    one (3 cycles apart, more only after skipped cycles), a status every cycle, nothing sent
    in between, and the final zero frame no sooner than the command's period after the last."""
    from livekit import FakeUnit, LoopRunner, Observer, make_config, new_channel, wait_until

    from hgs_runtime.canbus.adapters import open_bus

    channel = new_channel()
    cfg = make_config(channel, f"unit={write_unit(tmp_path, periods={CMD: 0.025})}", "limits.ramp_in_s=0.25",
                      "watchdog.deadline_misses_to_fault=120", "watchdog.stale_periods=12")
    params = start_up(cfg, simulated=False).params
    proto = params.protocol
    obs = Observer(channel)
    runner = LoopRunner(cfg, params, bus=open_bus(cfg.bus, proto))
    fake = FakeUnit(channel, params).start()
    try:
        runner.start(5.0)
        assert wait_until(lambda: len(runner.records) >= 120, 5.0)
        runner.loop.request_shutdown()
        runner.join(timeout=5.0)
        time.sleep(0.05)
    finally:
        runner.close()
        fake.stop()
        obs.close()
    records, outputs = runner.records, runner.outputs
    due = [r.cycle for r, out in zip(records, outputs) if out.command]
    assert due[0] == records[0].cycle
    gaps = [b - a for a, b in zip(due, due[1:])]
    assert min(gaps) >= 3 and gaps.count(3) >= 0.9 * len(gaps)
    assert all(out.extra == () for out in outputs if not out.command)
    commands = obs.frames(proto.command.frame_id)
    assert len(commands) == len(due) + 1  # and the final zero frame
    assert len(obs.frames(proto.status.frame_id)) == len(records)
    final, last = commands[-1], commands[-2]
    assert decode_final(proto, final) == (0.0, False)
    assert final.timestamp - last.timestamp >= 0.025 - 0.003


@pytest.mark.parametrize("period, needed", [(0.05, 7), (1 / 30, 5)])
def test_one_steering_message_slower_than_the_staleness_limit_is_refused(tmp_path, period, needed):
    """A unit whose one steering message comes every ``period`` would fault the steering feed
    at every gap between its frames (the loop sees them up to floor(P / T) + 1 cycles apart):
    refused at start-up, naming watchdog.stale_periods, the least that fits and where the
    period is declared; at that many, it starts."""
    unit = write_unit(tmp_path, periods={"EPS_Status": period})
    e = refused(unit)
    assert e.key == "watchdog.stale_periods" and e.got == 3.0
    assert e.expected.startswith(f"at least {needed} for the steering message EPS_Status, which comes every "
                                 f"{period:.4g} s ({unit}: messages.EPS_Status.period_s;")
    assert boot_of(unit, f"watchdog.stale_periods={needed}").params.protocol.steering.period == period
    assert boot_of(write_unit(tmp_path, periods={"EPS_Status": 0.02})).params  # 50 Hz: seen at most 3 cycles apart


def test_the_emulated_unit_waits_two_of_a_slow_commands_periods(tmp_path):
    """A command every 12 cycles (10 Hz) is slower than the emulated unit's 50 ms command
    timeout: the unit waits two of its periods instead, and the sim guides without a timeout."""
    boot = boot_of(write_unit(tmp_path, periods={CMD: 0.1}, min_rate_hz=10), *PULSE, "limits.rate_up_nm_per_s=2")
    node = build_node(boot)
    assert node.command_timeout_s == pytest.approx(0.2)
    res = simulate(boot.params, node, 4.0)
    assert node.counters.timeouts == 0
    assert max(abs(r.guidance_torque_nm) for r in res.records) > 0.05
