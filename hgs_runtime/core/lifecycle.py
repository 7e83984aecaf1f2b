"""The steering unit's lifecycle: switching a unit on and off by a sequence of mode requests.

Some units (a SENSO-Wheel, for one) apply no torque until the host has switched them on with a
sequence of mode requests, want a request in every cycle (it is also their poll / keep-alive),
answer each with their state, and must be switched off again at the end. This phase drives such
a unit; it is pure and clock-free like the step's other phases (time comes in as ``t``). A
profile describes the unit in its ``lifecycle:`` section
(:func:`hgs_runtime.configuration.unit_lifecycle.parse_lifecycle`)::

    lifecycle:
      switch_on: [0x10, 0x12, 0x14]   # mode requests, in order
      switch_off: [0x12, 0x10]
      clear_error: 0x1F               # optional: without it an error latches at once
      states: {ready: [0x10], on: [0x14], error: [0x18]}   # the unit's state values
      hold_s: 0.05                    # each request held at least this long (default 0.05)
      step_timeout_s: 0.5             # a request not answered this long after it began: a fault
      max_restarts: 3                 # errors cleared and drop-outs per run before one latches (default 3)
      idle: 0x10                      # optional: the request sent while off (default: the last switch_off one)

A request of a sequence may also be written ``{request: 0x12, answer: [0x10]}``. Without
``states`` of its own the section takes those of the profile's unit-state map (the caller passes
them: ``parse_lifecycle(..., states=(ready, on, error))``), so they are written once.

**When a request is answered.** Each request of a sequence is sent every cycle, held for at
least ``hold_s`` (so that the unit has seen it before the next one goes out), and answered by the
newest state feedback once the hold is over:

* the last request of ``switch_on``: by an ``on`` state;
* the last request of ``switch_off`` and ``clear_error``: by a ``ready`` state;
* any other request (SensoDrive's transition request 0x12, which has no state of its own): by any
  state that is not an ``error`` state — the unit is alive and has not refused it;
* a request written with ``answer:``: by one of those states.

No state feedback (``unit_state`` None: none yet, or the steering feed is stale) answers
nothing. A request still not answered ``step_timeout_s`` after it began is a fault
(``unit_timeout``).

**Rules**, in the order they are applied each cycle:

1. **Shutdown** (``shutdown``) always ends with the switch-off sequence, from any mode and even
   while ``want_on``: a unit in error is first sent ``clear_error`` (when the profile has one),
   then every ``switch_off`` request in turn. A request the unit does not answer in time is
   logged (``unit_timeout``) and the next one is sent, so a shutdown ends after at most
   ``(1 + len(switch_off)) · step_timeout_s``: then ``off_done`` is true (and stays so), and
   ``unit_off`` says whether the unit confirmed every step.
2. **Latched fault**: after a timeout, an error that cannot be cleared, or restarts used up, the
   phase sends ``idle`` and reports ``error`` until a fault-reset edge (``reset``), which also
   renews the restart budget.
3. **Unit error**: an ``error`` state (in any mode but clearing) is cleared — ``clear_error`` held
   until the unit reports ``ready`` — and counts as a restart; the unit is then switched on again
   while ``want_on``. Without ``clear_error``, or with ``max_restarts`` used up, it latches.
4. **Off**: the phase sends ``idle``; it switches the unit on when ``want_on`` and the unit reports
   ``ready``. A unit found ``on`` that the phase did not switch on is switched off.
5. **Switching on / off**: a sequence once begun is sent to its end (only a shutdown or an error
   interrupts it); then the phase is on (or off) and follows ``want_on`` from there (a switch-on
   that ends while ``want_on`` is withdrawn goes on to the switch-off at once).
6. **On**: the phase repeats the last switch-on request; it switches off when ``want_on`` is
   withdrawn. A unit that leaves its ``on`` state by itself (its own command timeout, say) has
   dropped out: that counts as a restart and the phase starts again from off.

Why an error is cleared rather than latched here: guidance itself is already latched elsewhere —
the watchdog reports the unit's error state as ``STEERING_UNIT_FAULT`` and the supervisor holds the
torque at 0 until the host's fault reset — so this phase only restores the unit's power state, and
the restart budget keeps a unit that fails again and again from being switched on without end.

**Output** each cycle: ``request`` (the mode request to send: there is one in every cycle),
``on`` (the phase is on and the unit reports ``on``: only then may torque be applied; otherwise
the step commands 0 N·m, disabled), ``error`` (the unit reports an error state, or a fault is
latched — kept through a shutdown, and set by a shutdown request that timed out), ``off_done``
(the shutdown has completed) and ``events`` for the log:
``unit_state`` (the feedback changed), ``unit_request`` (the request sent changed),
``unit_switching_on``, ``unit_on``, ``unit_switching_off``, ``unit_off``, ``unit_error``,
``unit_cleared``, ``unit_dropped``, ``unit_timeout``, ``unit_fault_reset``.

**Use** in the step, once per cycle, for a profile with a lifecycle: ``unit_state`` is the
steering sample's unit state (None while there is none or the feed is stale); ``want_on`` the
host's enable request, or the torque still ramping out (the previous cycle's ramp gain above 0,
so that a withdrawn request ramps the torque out before the unit is switched off); ``shutdown``
the shell's shutdown request once the torque has ramped out (that gain at 0); ``reset`` the
fault reset. The command then carries ``request`` in the unit's mode-request signal and is
0 N·m, disabled unless ``on``. The shell keeps cycling after a shutdown until
``off_done``, at most :meth:`LifecycleConfig.shutdown_bound_s` (plus the ramp-out).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any, Final

# a time reached within this counts as reached (nominal times k·T are sums of floats)
EPS: Final = 1e-9
MAX_CODE: Final = 2 ** 32 - 1  # a mode request or state value: a raw unsigned signal value


class LifecycleMode(IntEnum):
    """What the phase is doing."""

    OFF = 0
    SWITCHING_ON = 1
    ON = 2
    SWITCHING_OFF = 3
    CLEARING = 4
    FAULT = 5
    SHUTDOWN_CLEARING = 6
    SHUTTING_DOWN = 7
    DONE = 8


class LifecycleFault(IntEnum):
    """Why the phase latched."""

    NONE = 0
    TIMEOUT = 1  # a request not answered within step_timeout_s
    UNIT_ERROR = 2  # an error state and no clear_error
    RESTARTS = 3  # an error or a drop-out with max_restarts used up




class Step:
    """One mode request of a sequence and the states that answer it (None: any but an error state)."""

    def __init__(self, *, request: int, answer: frozenset | None) -> None:
        self.request: Final = request
        self.answer: Final = answer


class LifecycleConfig:
    """A unit's lifecycle, as its profile describes it (``configuration.unit_lifecycle``)."""

    def __init__(self, *, switch_on: tuple, switch_off: tuple, clear: Step | None, idle: int, ready: frozenset,
                 on: frozenset, error: frozenset, hold_s: float, step_timeout_s: float, max_restarts: int) -> None:
        self.switch_on: Final = switch_on  # tuple[Step, ...], non-empty
        self.switch_off: Final = switch_off  # tuple[Step, ...], non-empty
        self.clear: Final = clear  # None: an error latches
        self.idle: Final = idle  # the request sent while off
        self.ready: Final = ready  # state values
        self.on: Final = on
        self.error: Final = error
        self.hold_s: Final = hold_s  # s
        self.step_timeout_s: Final = step_timeout_s  # s
        self.max_restarts: Final = max_restarts

    def shutdown_bound_s(self) -> float:
        """The longest a shutdown can take (a clear and every switch-off request timed out), in s."""
        return (1 + len(self.switch_off)) * self.step_timeout_s

    def summary(self) -> dict:
        """The lifecycle as plain data, codes in hexadecimal (for ``hgs check-config``)."""
        return {"switch_on": [_step_text(s) for s in self.switch_on],
                "switch_off": [_step_text(s) for s in self.switch_off],
                "clear_error": _step_text(self.clear) if self.clear is not None else None,
                "idle": code_text(self.idle),
                "states": {"ready": _codes(self.ready), "on": _codes(self.on), "error": _codes(self.error)},
                "hold_s": self.hold_s, "step_timeout_s": self.step_timeout_s, "max_restarts": self.max_restarts}


class LifecycleState:
    """The phase's state between cycles."""

    def __init__(self, *, mode: LifecycleMode = LifecycleMode.OFF, step: int = 0, since: float = 0.0, restarts: int = 0,
                 fault: LifecycleFault = LifecycleFault.NONE, confirmed: bool = True, reset_prev: bool = False,
                 last_state: int | None = None, last_request: int | None = None) -> None:
        self.mode: Final = mode
        self.step: Final = step  # index of the request being sent in the mode's sequence
        self.since: Final = since  # s: when that request (or the mode) began
        self.restarts: Final = restarts  # errors cleared and drop-outs since the start or the last reset
        self.fault: Final = fault  # latched (LifecycleFault.NONE: none)
        self.confirmed: Final = confirmed  # the shutdown so far without a timeout
        self.reset_prev: Final = reset_prev  # for the reset edge
        self.last_state: Final = last_state  # the previous cycle's feedback (for the unit_state event)
        self.last_request: Final = last_request  # the previous cycle's request (for the unit_request event)


class LifecycleOutput:
    """What the phase says this cycle."""

    def __init__(self, *, request: int, on: bool, error: bool, off_done: bool, events: tuple) -> None:
        self.request: Final = request  # the mode request to send this cycle
        self.on: Final = on  # torque may be applied
        self.error: Final = error  # the unit reports an error, or a fault is latched
        self.off_done: Final = off_done  # the shutdown's switch-off sequence has ended
        self.events: Final = events  # ((event, {fields}), ...)


class _Next:
    """The mode part of the next state."""

    def __init__(self, *, mode: LifecycleMode, step: int, since: float, restarts: int, fault: LifecycleFault,
                 confirmed: bool) -> None:
        self.mode: Final = mode
        self.step: Final = step
        self.since: Final = since
        self.restarts: Final = restarts
        self.fault: Final = fault
        self.confirmed: Final = confirmed


def code_text(value: int) -> str:
    """A mode request or state value as the log and the tables show it: ``0x12``."""
    return f"0x{value:02X}"


def _codes(values: frozenset) -> list:
    return [code_text(v) for v in sorted(values)]


def _step_text(s: Step) -> Any:
    return code_text(s.request) if s.answer is None else {"request": code_text(s.request), "answer": _codes(s.answer)}


# ---------------------------------------------------------------------------
# the phase


def _sequence(cfg: LifecycleConfig, mode: LifecycleMode) -> tuple:
    """The requests a mode sends in turn (empty: a mode that sends a single request)."""
    if mode is LifecycleMode.SWITCHING_ON:
        return cfg.switch_on
    if mode is LifecycleMode.SWITCHING_OFF or mode is LifecycleMode.SHUTTING_DOWN:
        return cfg.switch_off
    if (mode is LifecycleMode.CLEARING or mode is LifecycleMode.SHUTDOWN_CLEARING) and cfg.clear is not None:
        return (cfg.clear,)
    return ()


def _request(cfg: LifecycleConfig, mode: LifecycleMode, step: int) -> int:
    """The mode request a mode sends."""
    if mode is LifecycleMode.ON:
        return cfg.switch_on[-1].request
    seq = _sequence(cfg, mode)
    return seq[step].request if seq else cfg.idle


def answered(cfg: LifecycleConfig, s: Step, unit_state: int | None, started: float, t: float) -> bool:
    """The unit has answered request ``s`` (begun at ``started``) by time ``t`` (module text)."""
    if unit_state is None or t - started < cfg.hold_s - EPS:
        return False
    if s.answer is None:
        return unit_state not in cfg.error
    return unit_state in s.answer


def timed_out(cfg: LifecycleConfig, started: float, t: float) -> bool:
    return t - started >= cfg.step_timeout_s - EPS


def _go(st: LifecycleState, mode: LifecycleMode, t: float, *, restarts: int = -1,
        fault: LifecycleFault = LifecycleFault.NONE, confirmed: bool = True) -> _Next:
    """A new mode, begun at ``t`` with its first request (``restarts`` -1: unchanged)."""
    return _Next(mode=mode, step=0, since=t, restarts=st.restarts if restarts < 0 else restarts, fault=fault,
                 confirmed=confirmed)


def _stay(st: LifecycleState) -> _Next:
    return _Next(mode=st.mode, step=st.step, since=st.since, restarts=st.restarts, fault=st.fault,
                 confirmed=st.confirmed)


def _latch(st: LifecycleState, fault: LifecycleFault, t: float) -> _Next:
    return _go(st, LifecycleMode.FAULT, t, fault=fault)


def _shutdown_begins(cfg: LifecycleConfig, st: LifecycleState, unit_state: int | None, t: float,
                     events: list) -> _Next:
    clear_first = cfg.clear is not None and unit_state is not None and unit_state in cfg.error
    events.append(("unit_switching_off", {"reason": "shutdown", "clear_error_first": clear_first}))
    return _go(st, LifecycleMode.SHUTDOWN_CLEARING if clear_first else LifecycleMode.SHUTTING_DOWN, t, fault=st.fault)


def _shutting_down(cfg: LifecycleConfig, st: LifecycleState, unit_state: int | None, t: float,
                   events: list) -> _Next:
    """One cycle of the shutdown: a request answered or timed out, the next one is sent."""
    seq = _sequence(cfg, st.mode)
    s = seq[st.step]
    confirmed, fault = st.confirmed, st.fault
    if not answered(cfg, s, unit_state, st.since, t):
        if not timed_out(cfg, st.since, t):
            return _stay(st)
        confirmed = False
        fault = fault if fault is not LifecycleFault.NONE else LifecycleFault.TIMEOUT
        events.append(("unit_timeout", {"request": code_text(s.request), "during": "shutdown"}))
    if st.step + 1 < len(seq):
        return _Next(mode=st.mode, step=st.step + 1, since=t, restarts=st.restarts, fault=fault, confirmed=confirmed)
    if st.mode is LifecycleMode.SHUTDOWN_CLEARING:
        return _Next(mode=LifecycleMode.SHUTTING_DOWN, step=0, since=t, restarts=st.restarts, fault=fault,
                     confirmed=confirmed)
    events.append(("unit_off", {"confirmed": confirmed, "reason": "shutdown"}))
    return _Next(mode=LifecycleMode.DONE, step=0, since=t, restarts=st.restarts, fault=fault, confirmed=confirmed)


def _restart_or_latch(cfg: LifecycleConfig, st: LifecycleState, mode: LifecycleMode, t: float) -> _Next:
    """Count a restart into ``mode``, or latch when the budget is used up."""
    if st.restarts >= cfg.max_restarts:
        return _latch(st, LifecycleFault.RESTARTS, t)
    return _go(st, mode, t, restarts=st.restarts + 1)


def _unit_error(cfg: LifecycleConfig, st: LifecycleState, unit_state: int, t: float, events: list) -> _Next:
    if cfg.clear is None:
        nxt = _latch(st, LifecycleFault.UNIT_ERROR, t)
    else:
        nxt = _restart_or_latch(cfg, st, LifecycleMode.CLEARING, t)
    events.append(("unit_error", {"state": code_text(unit_state), "then": "clear" if nxt.mode is LifecycleMode.CLEARING
                                  else "fault", "restarts": st.restarts, "mode": st.mode.name}))
    return nxt


def _in_sequence(cfg: LifecycleConfig, st: LifecycleState, unit_state: int | None, want_on: bool, t: float,
                 events: list) -> _Next:
    """One cycle of switching on, off or clearing: the request answered, timed out, or held."""
    seq = _sequence(cfg, st.mode)
    s = seq[st.step]
    last = len(seq) - 1
    if st.mode is LifecycleMode.SWITCHING_ON and not want_on and st.step == last:
        # withdrawn (a fault, say) while the on request is held: off at once, so a cycle
        # without guidance never sends the on request (the output checker's ENABLED_WHEN_OFF)
        events.append(("unit_switching_off", {"reason": "released"}))
        return _go(st, LifecycleMode.SWITCHING_OFF, t)
    if answered(cfg, s, unit_state, st.since, t):
        if st.mode is LifecycleMode.SWITCHING_ON and not want_on and st.step + 1 == last:
            events.append(("unit_switching_off", {"reason": "released"}))
            return _go(st, LifecycleMode.SWITCHING_OFF, t)
        if st.step + 1 < len(seq):
            return _Next(mode=st.mode, step=st.step + 1, since=t, restarts=st.restarts, fault=st.fault,
                         confirmed=st.confirmed)
        if st.mode is LifecycleMode.SWITCHING_ON:
            events.append(("unit_on", {}))  # (want_on withdrawn: already switched off above)
            return _go(st, LifecycleMode.ON, t)
        events.append(("unit_cleared", {}) if st.mode is LifecycleMode.CLEARING else ("unit_off", {"confirmed": True,
                                                                                       "reason": "released"}))
        return _go(st, LifecycleMode.OFF, t)
    if timed_out(cfg, st.since, t):
        events.append(("unit_timeout", {"request": code_text(s.request), "during": st.mode.name}))
        return _latch(st, LifecycleFault.TIMEOUT, t)
    return _stay(st)


def _off(cfg: LifecycleConfig, st: LifecycleState, unit_state: int | None, want_on: bool, t: float,
         events: list) -> _Next:
    if unit_state is None:
        return _stay(st)
    if unit_state in cfg.on:
        events.append(("unit_switching_off", {"reason": "found on"}))
        return _go(st, LifecycleMode.SWITCHING_OFF, t)
    if want_on and unit_state in cfg.ready:
        events.append(("unit_switching_on", {}))
        return _go(st, LifecycleMode.SWITCHING_ON, t)
    return _stay(st)


def _on(cfg: LifecycleConfig, st: LifecycleState, unit_state: int | None, want_on: bool, t: float,
        events: list) -> _Next:
    if not want_on:
        events.append(("unit_switching_off", {"reason": "released"}))
        return _go(st, LifecycleMode.SWITCHING_OFF, t)
    if unit_state is None or unit_state in cfg.on:
        return _stay(st)
    nxt = _restart_or_latch(cfg, st, LifecycleMode.OFF, t)
    events.append(("unit_dropped", {"state": code_text(unit_state), "then": "off" if nxt.mode is LifecycleMode.OFF
                                    else "fault", "restarts": st.restarts}))
    return nxt


def _next(cfg: LifecycleConfig, st: LifecycleState, unit_state: int | None, want_on: bool, shutdown: bool,
          reset_edge: bool, t: float, events: list) -> _Next:
    """The rules of the module text, in their order."""
    mode = st.mode
    if mode is LifecycleMode.DONE:
        return _stay(st)
    if mode is LifecycleMode.SHUTDOWN_CLEARING or mode is LifecycleMode.SHUTTING_DOWN:
        return _shutting_down(cfg, st, unit_state, t, events)
    if shutdown:
        return _shutdown_begins(cfg, st, unit_state, t, events)
    if mode is LifecycleMode.FAULT:
        if not reset_edge:
            return _stay(st)
        events.append(("unit_fault_reset", {"fault": st.fault.name}))
        return _go(st, LifecycleMode.OFF, t, restarts=0)
    if unit_state is not None and unit_state in cfg.error and mode is not LifecycleMode.CLEARING:
        return _unit_error(cfg, st, unit_state, t, events)
    if mode is LifecycleMode.OFF:
        return _off(cfg, st, unit_state, want_on, t, events)
    if mode is LifecycleMode.ON:
        return _on(cfg, st, unit_state, want_on, t, events)
    return _in_sequence(cfg, st, unit_state, want_on, t, events)


def _steady_on(cfg: LifecycleConfig, state: LifecycleState, unit_state: int | None, want_on: bool, shutdown: bool,
               reset: bool) -> bool:
    """On, still wanted, and nothing new (the same on-state feedback, no shutdown, no reset change):
    the rules keep everything as it is, so the common cycle is kept short."""
    return (state.mode is LifecycleMode.ON and want_on and not shutdown and reset == state.reset_prev
            and unit_state is not None and unit_state == state.last_state and unit_state in cfg.on)


def lifecycle(cfg: LifecycleConfig, state: LifecycleState, *, unit_state: int | None, want_on: bool,
              shutdown: bool, t: float, reset: bool = False) -> tuple[LifecycleState, LifecycleOutput]:
    """One cycle of the lifecycle phase (see the module text). Pure.

    ``unit_state``: the newest valid state feedback (None: none, or the steering feed is stale);
    ``want_on``: guidance is wanted; ``shutdown``: switch the unit off now (the torque has ramped
    out); ``reset``: the fault-reset request (its rising edge clears a latched fault)."""
    if _steady_on(cfg, state, unit_state, want_on, shutdown, reset):
        return state, LifecycleOutput(request=cfg.switch_on[-1].request, on=True, error=False, off_done=False,
                                      events=())
    events: list = []
    if unit_state != state.last_state:
        events.append(("unit_state", {"from": None if state.last_state is None else code_text(state.last_state),
                                      "to": None if unit_state is None else code_text(unit_state)}))
    nxt = _next(cfg, state, unit_state, want_on, shutdown, reset and not state.reset_prev, t, events)
    request = _request(cfg, nxt.mode, nxt.step)
    if request != state.last_request:
        events.append(("unit_request", {"request": code_text(request), "mode": nxt.mode.name, "step": nxt.step}))
    new = LifecycleState(mode=nxt.mode, step=nxt.step, since=nxt.since, restarts=nxt.restarts, fault=nxt.fault,
                         confirmed=nxt.confirmed, reset_prev=reset, last_state=unit_state, last_request=request)
    unit_error = unit_state is not None and unit_state in cfg.error
    on = nxt.mode is LifecycleMode.ON and unit_state is not None and unit_state in cfg.on
    out = LifecycleOutput(request=request, on=on, error=unit_error or nxt.fault is not LifecycleFault.NONE,
                          off_done=nxt.mode is LifecycleMode.DONE, events=tuple(events))
    return new, out
