"""The commissioning routine: the steps, in order, against the connected (or emulated) unit.

1. **Hands off**: the operator confirms that the wheel is free.
2. **Feeds and zero offset** (:data:`FEED_WINDOW_S`, no torque): every input message's
   rate and integrity, and the driver-torque sensor's mean.
3. **Torque pulses** (only when the steering unit is heard and ready; a unit with a
   lifecycle is switched on first by the lifecycle phase, and off again after them):
   :data:`PULSES` pulses of alternating sign, :data:`AMPLITUDE_NM`, ramped by the limiter
   at the config's rates and held to at most 0.5 N·m by the output checker (see
   :mod:`.link`); any fault or key press aborts them. From them: the command latency
   (the unit's echoed motor torque; for a unit that echoes none, the dead time that fits
   the wheel's response best, plus the motor's time constant) and the wheel's response
   against the plant model's.
4. **Wheel-angle sign**: the operator turns the wheel to the left. This is the step that finds
   a unit with every sign reversed: its torque pulses turn the measured angle the commanded way
   (command and angle reversed together), so only a turn whose direction is known tells; when
   the response check passed, a reversed angle is reported as every sign reversed.

An interrupt (``KeyboardInterrupt``: Ctrl-C, or the signal the command line turns into one)
ends the routine where it is: the playing program is aborted (the torque cut to 0 at once), the
link stops with its zero, disabled frame, and the report is written with the checks done so far,
marked ``interrupted`` (and never passed).

The checks are :mod:`.checks`; the report is :mod:`.report`. On the built-in
emulated unit (``sim.emulate``) the emulator runs in this process with the hands-off
driver, and the operator's turn to the left is the emulated driver's.
"""

from __future__ import annotations

import math
import time
from datetime import datetime, timezone

from ..core.checker import Envelope
from ..configuration.simfiles import PlantParams
from ..configuration.startup import StartUp
from ..configuration.settings import check_emulation
from ..canbus.adapters import open_bus
from ..sim.emulator import start_embedded_emulator
from ..sim.node import Injection
from .checks import (
    Check,
    Thresholds,
    check_feeds,
    check_latency,
    check_response_latency,
    check_response,
    check_wheel_sign,
    check_zero_offset,
    echo_gain,
    expected_response,
    fitted_dead_time,
    step_latencies,
)
from .link import Bounds, Link, Program, pulse_train
from .operator import ConsoleOperator, EmulatedOperator
from .report import DEFAULT_ROOT, config_hash, unit_name, write_report

MAX_PULSE_NM = 0.5  # no commissioning command is larger, whatever the config's limits
AMPLITUDE_NM = 0.5
PULSES = 4
HOLD_S = 0.6
PAUSE_S = 0.6
SETTLE_S = 0.5  # before the feeds are measured: the wheel at rest, the link's first frames in
FEED_WINDOW_S = 2.0
TURN_WAIT_S = 10.0  # for the operator to turn the wheel
MAX_WHEEL_DEG = 30.0  # a pulse that turns the wheel further is aborted
ECHO_MARGIN_NM = 0.25  # an echoed torque above the pulse by more than this aborts
MAX_FIT_DELAY_S = 0.15  # the longest dead time fitted to the wheel's response (a unit without an echo)
SILENCE_FACTOR = 2  # times the staleness limit without a valid steering frame aborts (the emulated
# unit's own command timeout, 50 ms, is two staleness limits: it cuts the torque by itself then)


class Outcome:
    """What the routine found, and where its report is."""

    def __init__(self, *, report: dict, folder) -> None:
        self.report = report
        self.folder = folder

    @property
    def passed(self) -> bool:
        return bool(self.report["passed"])

    @property
    def interrupted(self) -> bool:
        return self.report["interrupted"] is not None


class Findings:
    """What the steps found so far, kept as they go: an interrupted routine reports it."""

    def __init__(self) -> None:
        self.checks: list[Check] = []
        self.expected: tuple = ()  # the expected wheel response (the plot's), once the pulses made it
        self.step = "the start"  # the step under way, as the interruption's sentence names it


def interrupt_signal(e: KeyboardInterrupt) -> str:
    """The signal an interrupt stands for: the name the command line's handler gives it, else SIGINT."""
    return str(e.args[0]) if e.args else "SIGINT"


def commission_limits(params):
    """The runtime's limits with the bound lowered to :data:`MAX_PULSE_NM`."""
    lim = params.config.command.limits
    return lim._replace(max_torque=min(MAX_PULSE_NM, lim.max_torque))


def commission_envelope(params) -> Envelope:
    """The steering unit's envelope (what the step's checker holds), tightened to :data:`MAX_PULSE_NM`:
    the checker refuses any commissioning frame beyond the pulse bound, whatever the limiter did."""
    env = params.config.command.envelope
    return env.tightened(max_torque=MAX_PULSE_NM)


def commission_link(bus, params) -> Link:
    """The commissioning link on ``bus`` (not started): the pulse-bound limits and envelope, the
    step's command layout and the unit's lifecycle, the feeds' staleness limits, and the
    routine's bounds on the echo, the wheel and the unit's silence."""
    feeds = params.config.feeds
    return Link(bus=bus, protocol=params.protocol, period=params.period, limits=commission_limits(params),
                envelope=commission_envelope(params), stale_after=feeds.stale_after,
                bounds=Bounds(max_echo_nm=AMPLITUDE_NM + ECHO_MARGIN_NM, max_wheel_rad=math.radians(MAX_WHEEL_DEG),
                              max_silence_s=SILENCE_FACTOR * feeds.stale_after),
                layout=params.tables.command, lifecycle=params.config.lifecycle, steering_slack=feeds.steering_slack,
                every=params.config.command.every)


def run_commission(boot: StartUp, console: ConsoleOperator, *, injections: list[Injection] | None = None,
                   root=DEFAULT_ROOT, thresholds: Thresholds | None = None) -> Outcome:
    """Run the routine on the config's bus (starting the emulated unit when the config asks);
    ``boot`` is a simulating :class:`~hgs_runtime.configuration.startup.StartUp` (the plant model
    gives the expected wheel response)."""
    cfg, params = boot.config, boot.params
    plant = boot.plant
    if plant is None:
        raise ValueError("the commissioning routine needs a start-up with the plant file (start_up(..., plant=True))")
    check_emulation(cfg)
    th = thresholds or Thresholds()
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    emulator = (start_embedded_emulator(boot, injections=list(injections or []), condition="hands-off")
                if cfg.sim.emulate else None)
    operator = EmulatedOperator(node=emulator.emulator.node, console=console) if emulator else console
    link = None
    found = Findings()
    stopped: str | None = "the routine did not start"
    interrupted: str | None = None
    try:
        bus = open_bus(cfg.bus, params.protocol)
        try:
            link = commission_link(bus, params).start()
            stopped = _steps(link, operator, cfg, params, plant, th, found)
        except KeyboardInterrupt as e:
            interrupted = interrupt_signal(e)
            stopped = f"interrupted by {interrupted} during {found.step}"
            if link is not None:
                link.abort(stopped)  # the torque to 0 at once, before the link stops
        finally:
            if link is not None:
                link.stop()
            bus.shutdown()
    finally:
        if emulator is not None:
            emulator.stop()
    report = _report(cfg, link, found.checks, stopped, th, started, injections or [], interrupted)
    return Outcome(report=report, folder=write_report(cfg, report, _traces(link, found.expected), root))


def _steps(link: Link, operator, cfg, params, plant_params: PlantParams, th: Thresholds,
           found: Findings) -> str | None:
    """The routine's steps (module text), their checks and the expected wheel response kept in
    ``found`` as they go; why the routine stopped early (None: it did not)."""
    found.step = "the hands-off confirmation"
    if not operator.confirm("Hands off: is the steering wheel free to turn (nobody touching it)?"):
        return "the operator did not confirm that the wheel is free"
    found.step = "the feed measurement (no torque)"
    time.sleep(SETTLE_S)
    link.judge.reset()
    t_a = time.time()
    time.sleep(FEED_WINDOW_S)
    stats, t_b = link.judge.stats, time.time()
    link.judge.reset()
    found.checks += [check_feeds(stats, cfg.rate_hz, params.config.feeds.stale_after, th),
                     check_zero_offset([r for r in list(link.steering) if t_a <= r.t <= t_b], th)]
    newest = link.newest()
    if newest is None or time.time() - newest.t > params.config.feeds.stale_after:
        return f"no torque applied: no valid {params.protocol.steering.name} frames"
    found.step = "the switch-on of the steering unit"
    refused = link.switch_on()  # a unit with a lifecycle: switched on by the lifecycle phase
    if refused:
        return f"no torque applied: {refused}"
    newest = link.newest()
    if newest is None or newest.unit_state not in params.protocol.unit_state_ready:
        state = newest.unit_state if newest is not None else "none"
        return f"no torque applied: the steering unit is not ready (unit state {state})"
    found.step = "the torque pulses"
    pulses, stopped, found.expected = _pulses(link, operator, params, plant_params, th)
    found.checks += pulses
    found.step = "the switch-off of the steering unit"
    if not link.switch_off() and not stopped:
        stopped = "the steering unit did not confirm that it switched off"
    if stopped:
        return stopped
    found.step = "the wheel-angle sign check"
    response = next((c for c in found.checks if c.name == "response"), None)
    found.checks.append(_turn_left(link, operator, th, response_passed=response is not None and response.passed))
    return None


def _pulses(link: Link, operator, params, plant_params: PlantParams, th: Thresholds) -> tuple[list[Check], str | None, tuple]:
    """The torque pulses, and the latency and response checks made of them."""
    operator.say(f"Torque pulses of ±{AMPLITUDE_NM:.1f} N·m for {PULSES * (HOLD_S + PAUSE_S):.1f} s "
                 "(any key aborts).")
    program = Program(name="pulses", duration_s=PULSES * (HOLD_S + PAUSE_S),
                      target=pulse_train(AMPLITUDE_NM, PULSES, HOLD_S, PAUSE_S))
    with operator.watching_keys() as poll:
        played = link.play(program, on_wait=poll)
    if played.aborted:
        return ([Check(name="pulses", passed=False, message=f"torque pulses aborted: {played.aborted}",
                       figures={"after_s": played.end_t - played.start_t})],
                f"torque pulses aborted: {played.aborted}", ())
    time.sleep(0.1)  # the last echoes
    commands = [c for c in list(link.commands) if played.start_t <= c.t <= played.end_t]
    steering = [r for r in list(link.steering) if played.start_t <= r.t <= played.end_t + 0.1]
    tau = plant_params.motor_time_constant
    if "motor_torque" in link.mapped:
        latency = check_latency(commands, steering, th)
        lat = sorted(step_latencies(commands, steering))
        dead_time = max(0.0, lat[len(lat) // 2] - tau) if lat else 0.0
    else:  # no echo: the dead time that fits the wheel's response best
        dead_time = fitted_dead_time(plant_params, commands, steering, played.start_t, played.end_t, params.period,
                                     link.speed, MAX_FIT_DELAY_S)
        latency = check_response_latency(dead_time, tau, params.period, th)
    resp = expected_response(plant_params, commands, steering, played.start_t, played.end_t, params.period,
                             link.speed, dead_time)
    response = check_response(resp, AMPLITUDE_NM, echo_gain(commands, steering, 0.1), th)
    phi0 = steering[0].wheel_angle if steering else 0.0  # the expected curve starts from the wheel's angle
    expected = ([played.start_t + t for t in resp.t], [phi0 + e for e in resp.expected])
    return [latency, response], None, expected


def _turn_left(link: Link, operator, th: Thresholds, *, response_passed: bool) -> Check:
    """Ask for a turn to the left and watch the wheel until it was turned and let go (or a time-out)."""
    first = link.newest()
    phi0 = first.wheel_angle if first is not None else 0.0
    t_a = time.time()
    operator.turn_left()
    peak, reached = 0.0, None
    while time.time() - t_a < TURN_WAIT_S:
        time.sleep(0.02)
        now = link.newest()
        if now is None:
            continue
        dev = now.wheel_angle - phi0
        peak = max(peak, abs(dev))
        if reached is None and peak >= 2.0 * th.min_turn_rad:
            reached = time.time()
        if reached is not None and (abs(dev) < 0.5 * peak or time.time() - reached > 3.0):
            break
    return check_wheel_sign([r for r in list(link.steering) if r.t >= t_a], th, response_passed=response_passed)


def _report(cfg, link: Link | None, checks: list[Check], stopped: str | None, th: Thresholds, started: str,
            injections: list[Injection], interrupted: str | None = None) -> dict:
    failed = [c for c in checks if not c.passed]
    commands = link.commands if link is not None else []
    return {
        "passed": not failed and stopped is None and bool(checks),
        "unit": unit_name(cfg),
        "config_hash": config_hash(cfg),
        "config": cfg.source,
        "bus": {"interface": cfg.bus.interface, "channel": cfg.bus.channel},
        "emulated": bool(cfg.sim.emulate),
        "injections": [injection_text(i) for i in injections],
        "started_utc": started,
        "finished_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "first_problem": failed[0].message if failed else stopped,
        "stopped": stopped,
        "interrupted": interrupted,  # the signal that ended the routine early (None: none did)
        "checks": [c.to_dict() for c in checks],
        "thresholds": th.figures(),
        "unit_lifecycle": [{"event": e[0], **e[1]} for e in link.unit_events] if link is not None else [],
        "commands": {"sent": len(commands), "max_abs_nm": max((abs(c.torque) for c in commands), default=0.0),
                     "last_nm": commands[-1].torque if commands else 0.0,
                     "final_zero_frame_sent": link.final_frame_sent if link is not None else False,
                     "checker_refusals": link.violations if link is not None else 0,
                     "bound_nm": MAX_PULSE_NM},
    }


def injection_text(inj: Injection) -> str:
    """An injection as ``--inject`` takes it."""
    dur = "" if math.isinf(inj.duration_s) else f"{inj.duration_s:g}"
    val = "" if inj.value is None else f"{inj.value:g}"
    return f"{inj.kind}@{inj.start_s:g}:{dur}:{val}".rstrip(":")


def _traces(link: Link | None, expected: tuple) -> dict:
    """The series of the plot, in seconds from the first command."""
    if link is None:
        return {"command_t": [], "command_nm": [], "steering_t": [], "motor_torque_nm": [], "wheel_angle_rad": [],
                "driver_torque_nm": []}
    commands, steering = list(link.commands), list(link.steering)
    t0 = commands[0].t if commands else (steering[0].t if steering else 0.0)
    out = {"command_t": [c.t - t0 for c in commands], "command_nm": [c.torque for c in commands],
           "steering_t": [r.t - t0 for r in steering], "motor_torque_nm": [r.motor_torque for r in steering],
           "wheel_angle_rad": [r.wheel_angle for r in steering], "driver_torque_nm": [r.driver_torque for r in steering]}
    if expected:
        out["expected_t"] = [t - t0 for t in expected[0]]
        out["expected_rad"] = list(expected[1])
    return out
