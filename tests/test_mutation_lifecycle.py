"""The unit lifecycle (hgs_runtime.core.lifecycle): the rules the mutation run showed untested.

The phase is driven directly, cycle by cycle, with the SensoDrive profile's section at 120 Hz
(a hold of 0.05 s is 6 cycles, a timeout of 0.5 s 60); each test names the rule of the module
text ("Rules", "When a request is answered", "Output") it holds.
"""

from __future__ import annotations

import copy

import pytest

from hgs_runtime.configuration.unit_lifecycle import parse_lifecycle
from hgs_runtime.core.lifecycle import (EPS, LifecycleFault, LifecycleMode, LifecycleState, answered, lifecycle,
                                        timed_out)
from hgs_runtime.configuration.yamlfile import ConfigError
from test_lifecycle import ERROR, ON, READY, SENSODRIVE, TRANSITION, profile

DT = 1.0 / 120.0
HOLD = 6
TIMEOUT = 60


class Phase:
    """The phase alone, fed the feedback each cycle by the test; t = k·T."""

    def __init__(self, cfg=None, state=None, k=0):
        self.cfg = cfg if cfg is not None else profile()
        self.state = state if state is not None else LifecycleState()
        self.k = k
        self.outs = []

    def cycle(self, unit_state, *, want_on=True, shutdown=False, reset=False):
        self.state, out = lifecycle(self.cfg, self.state, unit_state=unit_state, want_on=want_on, shutdown=shutdown,
                                    t=self.k * DT, reset=reset)
        self.k += 1
        self.outs.append(out)
        return out

    def run(self, n, unit_state, **kw):
        return [self.cycle(unit_state, **kw) for _ in range(n)]

    def events(self, name):
        return [f for o in self.outs for e, f in o.events if e == name]


def switched_on(phase):
    """Feed the states a sound unit answers until the phase is on."""
    for _ in range(200):
        request = phase.outs[-1].request if phase.outs else READY
        out = phase.cycle(ON if request == ON and phase.state.mode is not LifecycleMode.OFF else READY)
        if out.on:
            return out
    raise AssertionError("not on")


# ---------------------------------------------------------------------------
# the profile's section read back


def test_summary_gives_every_key_codes_in_hexadecimal():
    """hgs check-config's view of the section: each key, requests and states as 0x.. codes, a
    request with an answer of its own as a mapping, no clear_error as None."""
    cfg = profile(switch_off=[{"request": 0x12, "answer": [0x12, 0x10]}, 0x10], idle=0x11, max_restarts=2,
                  states={"ready": [0x10], "on": [0x15, 0x14], "error": [0x18, 0x19]})
    assert cfg.summary() == {
        "switch_on": ["0x10", "0x12", {"request": "0x14", "answer": ["0x14", "0x15"]}],
        "switch_off": [{"request": "0x12", "answer": ["0x10", "0x12"]}, {"request": "0x10", "answer": ["0x10"]}],
        "clear_error": {"request": "0x1F", "answer": ["0x10"]},
        "idle": "0x11",
        "states": {"ready": ["0x10"], "on": ["0x14", "0x15"], "error": ["0x18", "0x19"]},
        "hold_s": 0.05, "step_timeout_s": 0.5, "max_restarts": 2}
    assert profile(clear_error=None).summary()["clear_error"] is None


def test_the_shutdown_bound_counts_a_clear_and_each_switch_off_request():
    assert profile().shutdown_bound_s() == 1.5
    assert profile(switch_off=[0x12, 0x11, 0x10], step_timeout_s=0.25, hold_s=0.1).shutdown_bound_s() == 1.0


def test_parse_defaults_and_explicit_nulls():
    """idle defaults to the last switch_off request; clear_error null means none (errors latch);
    hold_s 0.05 and max_restarts 3 by default; a state list may be empty only for error."""
    cfg = profile(switch_off=[0x13, 0x11], hold_s=None)
    assert (cfg.idle, cfg.hold_s, cfg.max_restarts) == (0x11, 0.05, 3)
    spec = {**copy.deepcopy(SENSODRIVE), "clear_error": None}
    assert parse_lifecycle(spec, "lifecycle", "unit.yaml").clear is None
    assert profile(states={"ready": 0x10, "on": 0x14, "error": []}).error == frozenset()
    assert profile(step_timeout_s=0.2, hold_s=0.1999).hold_s == 0.1999


@pytest.mark.parametrize("states,message", [
    ({"ready": True, "on": [0x14]}, "lifecycle.states.ready: expected an integer in [0, 0xFFFFFFFF] or a non-empty "
                                    "list of them, got True"),
    ({"ready": [0x10], "on": [0x14], "error": "x"}, "lifecycle.states.error: expected an integer in [0, 0xFFFFFFFF] "
                                                     "or a list of them, got 'x'"),
    ({"ready": [0x10], "on": [0x14], "error": 2 ** 32}, "lifecycle.states.error[0]: expected an integer in "
                                                         "[0, 0xFFFFFFFF], got 4294967296"),
])
def test_state_values_are_raw_unsigned_codes(states, message):
    """A state is an integer code in [0, 2**32 - 1] or a list of them (a boolean is no code)."""
    with pytest.raises(ConfigError) as e:
        profile(states=states)
    assert str(e.value) == "unit.yaml: " + message


def test_a_bare_on_key_read_as_true_is_on_but_not_beside_an_on_key():
    """YAML 1.1 reads `on:` as true: such a key is taken as `on`; a section with both a true key
    and an `on` key keeps them apart (the true key is then refused, not merged)."""
    cfg = profile(states={"ready": [0x10], True: [0x14], "error": [0x18]})
    assert cfg.on == frozenset({ON})
    with pytest.raises(ConfigError) as e:
        profile(states={"ready": [0x10], True: [0x15], "on": [0x14]})
    assert str(e.value) == "unit.yaml: lifecycle.states.True: expected a string key, got True"


# ---------------------------------------------------------------------------
# the phase: events and their fields


def test_the_request_event_names_the_mode_and_the_step():
    """unit_request (the request sent changed) says the new request, the mode and the step of its
    sequence; unit_state says the feedback's change."""
    p = Phase()
    first = p.cycle(None)
    assert first.events == (("unit_request", {"request": "0x10", "mode": "OFF", "step": 0}),)
    out = p.cycle(READY)
    assert out.events == (("unit_state", {"from": None, "to": "0x10"}), ("unit_switching_on", {}))
    p.run(HOLD - 1, READY)
    out = p.cycle(READY)
    assert out.events == (("unit_request", {"request": "0x12", "mode": "SWITCHING_ON", "step": 1}),)
    out = p.cycle(None)
    assert out.events == (("unit_state", {"from": "0x10", "to": None}),)


def test_a_drop_out_with_the_budget_used_up_says_fault():
    """A unit that leaves on with no restart left: unit_dropped says 'fault', and the phase latches
    RESTARTS; with restarts left it says 'off'."""
    p = Phase(profile(max_restarts=0))
    switched_on(p)
    out = p.cycle(READY)
    assert ("unit_dropped", {"state": "0x10", "then": "fault", "restarts": 0}) in out.events
    assert p.state.fault is LifecycleFault.RESTARTS and out.error and out.request == READY
    q = Phase(profile(max_restarts=1))
    switched_on(q)
    out = q.cycle(0x42)
    assert ("unit_dropped", {"state": "0x42", "then": "off", "restarts": 0}) in out.events
    assert q.state.mode is LifecycleMode.OFF and q.state.restarts == 1 and not out.error


def test_an_error_without_clear_error_says_fault():
    p = Phase(profile(clear_error=None))
    switched_on(p)
    out = p.cycle(ERROR)
    assert ("unit_error", {"state": "0x18", "then": "fault", "restarts": 0, "mode": "ON"}) in out.events
    assert p.state.fault is LifecycleFault.UNIT_ERROR and out.error and not out.on


# ---------------------------------------------------------------------------
# shutdown (rule 1)


def test_shutdown_of_a_unit_in_error_without_clear_error_goes_straight_to_switch_off():
    """With no clear_error the shutdown of a unit in error is the switch-off sequence alone."""
    p = Phase(profile(clear_error=None), LifecycleState(mode=LifecycleMode.ON, last_state=ON, last_request=ON))
    out = p.cycle(ERROR, shutdown=True)
    assert ("unit_switching_off", {"reason": "shutdown", "clear_error_first": False}) in out.events
    assert p.state.mode is LifecycleMode.SHUTTING_DOWN and out.request == TRANSITION and out.error


def test_shutdown_without_feedback_does_not_clear_first():
    p = Phase(state=LifecycleState(mode=LifecycleMode.ON, last_state=ON, last_request=ON))
    out = p.cycle(None, shutdown=True)
    assert ("unit_switching_off", {"reason": "shutdown", "clear_error_first": False}) in out.events
    assert p.state.mode is LifecycleMode.SHUTTING_DOWN


def test_a_latched_fault_keeps_its_cause_through_a_shutdown_that_times_out():
    """A fault latched before the shutdown (restarts used up) stays the reported cause when a
    shutdown request then times out; the shutdown still ends, unconfirmed."""
    p = Phase(state=LifecycleState(mode=LifecycleMode.FAULT, fault=LifecycleFault.RESTARTS, last_state=READY,
                                   last_request=READY))
    p.cycle(READY, shutdown=True)
    assert p.state.mode is LifecycleMode.SHUTTING_DOWN and p.state.fault is LifecycleFault.RESTARTS
    outs = p.run(2 * TIMEOUT, None, shutdown=True)
    assert outs[-1].off_done and p.state.fault is LifecycleFault.RESTARTS and all(o.error for o in outs)
    assert p.events("unit_off") == [{"confirmed": False, "reason": "shutdown"}]


def test_a_clear_timed_out_in_a_shutdown_leaves_it_unconfirmed():
    """The clear of a shutdown not answered: unit_timeout, then the switch-off sequence all the
    same; answered from there on, the shutdown ends unconfirmed (one step was not)."""
    p = Phase(state=LifecycleState(mode=LifecycleMode.ON, last_state=ON, last_request=ON))
    p.cycle(ERROR, shutdown=True)
    assert p.state.mode is LifecycleMode.SHUTDOWN_CLEARING
    p.run(TIMEOUT, ERROR, shutdown=True)
    assert p.state.mode is LifecycleMode.SHUTTING_DOWN and p.state.step == 0
    assert p.events("unit_timeout") == [{"request": "0x1F", "during": "shutdown"}]
    assert p.state.fault is LifecycleFault.TIMEOUT and not p.state.confirmed
    p.run(HOLD, READY, shutdown=True)
    out = p.cycle(READY, shutdown=True)
    assert p.state.step == 1 and out.request == READY
    while not out.off_done:
        out = p.cycle(READY, shutdown=True)
    assert p.events("unit_off") == [{"confirmed": False, "reason": "shutdown"}]


def test_a_done_shutdown_stays_done_whatever_comes():
    p = Phase(state=LifecycleState(mode=LifecycleMode.DONE, last_state=READY, last_request=READY))
    for fb, kw in ((ON, {}), (ERROR, {"reset": True}), (READY, {"shutdown": True}), (None, {"want_on": False})):
        out = p.cycle(fb, **kw)
        assert out.off_done and out.request == READY and not out.on and p.state.mode is LifecycleMode.DONE


def test_a_latched_fault_begins_at_its_cycle():
    """The phase's state says when its mode began (since): a fault latched by a unit error, a
    timeout or restarts used up begins in the cycle it latched."""
    p = Phase(profile(clear_error=None))
    switched_on(p)
    p.cycle(ERROR)
    assert p.state.mode is LifecycleMode.FAULT and p.state.since == (p.k - 1) * DT
    q = Phase()
    q.cycle(READY)
    q.run(TIMEOUT, None)  # the first switch-on request never answered
    assert q.state.mode is LifecycleMode.FAULT and q.state.fault is LifecycleFault.TIMEOUT
    assert q.state.since == TIMEOUT * DT
    r = Phase(profile(max_restarts=0))
    switched_on(r)
    r.cycle(READY)  # dropped out of on, no restart left
    assert r.state.fault is LifecycleFault.RESTARTS and r.state.since == (r.k - 1) * DT


def test_the_restart_count_is_kept_through_a_shutdown():
    """The state's restart count (errors cleared and drop-outs since the start or the last reset)
    is carried through every step of a shutdown, a clear first included, to its end."""
    p = Phase(state=LifecycleState(mode=LifecycleMode.ON, restarts=2, last_state=ON, last_request=ON))
    out = p.cycle(ERROR, shutdown=True)
    counts = [p.state.restarts]
    feedback = ERROR
    while not out.off_done:
        feedback = READY if p.k > HOLD else ERROR
        out = p.cycle(feedback, shutdown=True)
        counts.append(p.state.restarts)
    assert p.state.mode is LifecycleMode.DONE and p.state.confirmed
    assert len(counts) > 3 * HOLD and set(counts) == {2}


def test_a_finished_shutdown_begins_at_its_cycle_at_step_0():
    """The state of a finished shutdown: mode DONE, begun (since) in the cycle it finished, at the
    first step (DONE sends a single request: idle)."""
    p = Phase(state=LifecycleState(mode=LifecycleMode.ON, last_state=ON, last_request=ON))
    out = p.cycle(ON, shutdown=True)
    while not out.off_done:
        out = p.cycle(READY, shutdown=True)
    assert p.state.mode is LifecycleMode.DONE and p.state.step == 0 and p.state.since == (p.k - 1) * DT


@pytest.mark.parametrize("answered", [False, True], ids=["held", "answered"])
def test_a_switch_on_withdrawn_at_its_on_request_logs_the_switch_off(answered):
    """Rule 5: guidance withdrawn while the on request is held (or just as the request before it
    is answered) switches off at once, and the log says so: unit_switching_off, reason released."""
    p = Phase()
    p.cycle(READY)
    while not (p.state.mode is LifecycleMode.SWITCHING_ON and p.state.step == (1 if answered else 2)):
        p.cycle(READY)
    if answered:
        p.run(HOLD - 1, READY)
    out = p.cycle(READY, want_on=False)
    assert p.state.mode is LifecycleMode.SWITCHING_OFF and out.request == TRANSITION
    assert ("unit_switching_off", {"reason": "released"}) in out.events


def test_the_hold_and_the_timeout_are_reached_within_eps():
    """A time within EPS of the hold (or the timeout) counts as reached, exactly at the edge too
    (nominal times k·T are sums of floats)."""
    cfg = profile()
    last_on = cfg.switch_on[-1]
    assert answered(cfg, last_on, ON, 0.0, 0.05 - EPS)
    assert timed_out(cfg, 0.0, 0.5 - EPS)
