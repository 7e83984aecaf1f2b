"""The standing invariant fuzz: the step driven as the live loop drives it, with random and
adversarial inputs, every outgoing command frame checked on its bytes (tests/fuzzkit.py),
for every shipped steering-unit profile."""

from __future__ import annotations

import pytest

from hgs_runtime import _accel
from hgs_runtime.core.checker import Envelope
from hgs_runtime.core.command import CommandConfig
from hgs_runtime.configuration.params import build_params
from hgs_runtime.core.step import StepParams
from hgs_runtime.core.supervisor import State

from fuzzkit import NEAR_BOUND, profile_config, run_fuzz, unit_profiles

# The normal run: 10⁵ cycles per profile on the compiled build; the pure-Python pass of the fast
# suite (run for coverage) steps 10⁵ cycles over all the profiles, the first 2·10⁴ (at least) of
# each profile's run (the same seed)
UNITS = unit_profiles()
NORMAL_CYCLES = 100_000 if _accel.VARIANT == "compiled" else max(20_000, -(-100_000 // len(UNITS)))
SLOW_SEEDS = (101, 102, 103, 104, 105)  # 5 × 2·10⁵ = 10⁶ cycles per profile
SLOW_CYCLES = 200_000
# The run's liveness, not a safety rule (a safety rule bounds what goes out from above): the run
# must reach the cases whose rules it checks, or they pass vacuously. So guidance is granted
# (ACTIVE), faults happen (FAULT: torque 0 and disabled), sends fail, and the torque reaches the
# bound it is held to: NEAR_BOUND (95 %) of the profile's bound (the config's, within the unit's
# envelope) in at least REACHED of the cycles; the fuzzer's pulls ask for more than the bound, so
# the limiter's clamp is where |T| ≤ bound is tried.
REACHED = 0.002


@pytest.mark.parametrize("unit", UNITS)
def test_invariants_hold_under_adversarial_inputs(unit):
    cfg = profile_config(unit)
    stats = run_fuzz(cfg, seed=14, cycles=NORMAL_CYCLES)
    assert stats.cycles == NORMAL_CYCLES
    assert stats.states.get(int(State.ACTIVE), 0) > 0.02 * NORMAL_CYCLES
    assert stats.states.get(int(State.FAULT), 0) > 0.02 * NORMAL_CYCLES
    assert stats.failed_sends > 0
    bound = cfg.limits.max_torque_nm
    assert stats.max_abs_torque >= NEAR_BOUND * bound, f"torque reached {stats.max_abs_torque} of {bound} N·m"
    assert stats.near_bound >= REACHED * NORMAL_CYCLES, (
        f"{stats.near_bound} cycles at {NEAR_BOUND:.0%} of the bound {bound} N·m")


@pytest.mark.slow
@pytest.mark.parametrize("unit", UNITS)
@pytest.mark.parametrize("seed", SLOW_SEEDS)
def test_invariants_hold_for_a_million_cycles(unit, seed):
    assert run_fuzz(profile_config(unit), seed=seed, cycles=SLOW_CYCLES).cycles == SLOW_CYCLES


def _loosened(cfg, *, max_torque: float, rate: float | None = None) -> StepParams:
    """The step of ``cfg`` with its limiter and its checker's envelope both loosened alike: the
    bound ``max_torque``, and with ``rate`` the rates up and down at ``rate`` and no ramps."""
    good = build_params(cfg)
    c = good.config
    lim = c.command.limits
    loose = lim._replace(max_torque=max_torque)
    if rate is not None:
        loose = loose._replace(rate_up=rate, rate_down=rate, ramp_in_s=0.0, ramp_out_s=0.0)
    env = Envelope(max_torque=max_torque, rate_up=loose.rate_up, rate_down=loose.rate_down,
                   min_ramp_in_s=loose.ramp_in_s, min_ramp_out_s=loose.ramp_out_s, resolution=lim.resolution)
    fields = {name: getattr(c, name) for name in ("period", "feeds", "lane", "host", "watchdog", "ramps",
                                                  "status_every", "initial_preset", "lifecycle")}
    return StepParams(type(c)(**fields, command=CommandConfig(limits=loose, envelope=env, period=c.period)),
                      good.protocol, good.course)


def test_the_fuzz_catches_a_limiter_and_checker_that_let_a_jump_through():
    """The fuzz judges by the config's limits, not the step's: a step whose limiter and checker
    were both loosened (1e9 N·m/s) is caught by the rate invariant."""
    cfg = profile_config(UNITS[0])
    broken = _loosened(cfg, max_torque=cfg.limits.max_torque_nm, rate=1e9)
    with pytest.raises(AssertionError, match="rate: "):
        run_fuzz(cfg, seed=14, cycles=NORMAL_CYCLES, params=broken)


def test_the_fuzz_catches_a_limiter_and_checker_that_let_more_than_the_bound_through():
    """The torque reaches the bound in every profile's run (the liveness above), so a step whose
    limiter and checker both allow 10 % more than the profile's bound is caught by |T| ≤ bound."""
    cfg = profile_config(UNITS[0])
    broken = _loosened(cfg, max_torque=1.1 * cfg.limits.max_torque_nm)
    with pytest.raises(AssertionError, match=r"\|torque\| .* over "):
        run_fuzz(cfg, seed=14, cycles=NORMAL_CYCLES, params=broken)
