"""The standing invariant fuzz: the step driven as the live loop drives it, with random and
adversarial inputs, every outgoing command frame checked on its bytes (tests/fuzzkit.py),
for every shipped steering-unit profile."""

from __future__ import annotations

import pytest

from hgs_runtime import _accel
from hgs_runtime.checker import Envelope
from hgs_runtime.command import CommandConfig
from hgs_runtime.limits import Limits
from hgs_runtime.runtime import build_params
from hgs_runtime.step import StepParams
from hgs_runtime.supervisor import State

from fuzzkit import profile_config, run_fuzz, unit_profiles

# 5·10⁴ cycles per profile on the compiled build (the suite's normal run); the pure-Python pass
# of the fast suite steps 12 000 of them per profile (the same seed, so it checks the same start
# of each run; about 10 s a profile)
NORMAL_CYCLES = 50_000 if _accel.VARIANT == "compiled" else 12_000
SLOW_SEEDS = (101, 102, 103, 104, 105)  # 5 × 2·10⁵ = 10⁶ cycles
SLOW_CYCLES = 200_000


@pytest.mark.parametrize("unit", unit_profiles())
def test_invariants_hold_under_adversarial_inputs(unit):
    stats = run_fuzz(profile_config(unit), seed=14, cycles=NORMAL_CYCLES)
    assert stats.cycles == NORMAL_CYCLES
    # the run is not trivially safe: guidance was granted and pushed, and faults happened
    assert stats.states.get(int(State.ACTIVE), 0) > 0.02 * NORMAL_CYCLES
    assert stats.states.get(int(State.FAULT), 0) > 0.02 * NORMAL_CYCLES
    assert stats.max_abs_torque > 0.5 and stats.failed_sends > 0


@pytest.mark.slow
@pytest.mark.parametrize("unit", unit_profiles())
@pytest.mark.parametrize("seed", SLOW_SEEDS)
def test_invariants_hold_for_a_million_cycles(unit, seed):
    assert run_fuzz(profile_config(unit), seed=seed, cycles=SLOW_CYCLES).cycles == SLOW_CYCLES


def test_the_fuzz_catches_a_limiter_and_checker_that_let_a_jump_through():
    """The fuzz judges by the config's limits, not the step's: a step whose limiter and checker
    were both loosened (1e9 N·m/s) is caught by the rate invariant."""
    cfg = profile_config(unit_profiles()[0])
    good = build_params(cfg)
    c = good.config
    loose = Limits(max_torque=5.0, rate_up=1e9, rate_down=1e9, ramp_in_s=0.0, ramp_out_s=0.0, resolution=0.001)
    env = Envelope(max_torque=5.0, rate_up=1e9, rate_down=1e9, min_ramp_in_s=0.0, min_ramp_out_s=0.0,
                   resolution=0.001)
    fields = {name: getattr(c, name) for name in ("period", "feeds", "lane", "host", "watchdog", "ramps",
                                                  "status_every", "initial_preset")}
    broken = StepParams(type(c)(**fields, command=CommandConfig(limits=loose, envelope=env, period=c.period)),
                        good.protocol, good.course)
    with pytest.raises(AssertionError, match="rate: "):
        run_fuzz(cfg, seed=14, cycles=NORMAL_CYCLES, params=broken)
