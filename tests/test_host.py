"""The experiment host's request (hgs_runtime/core/host.py, docs/design.md "Where each rule lives":
"enable request, control timeout, fault reset, preset choice"): the request read from the control
feed, and a preset index through the step."""

from __future__ import annotations

import pytest

from hgs_runtime.core.feeds import ControlSample, Feed
from hgs_runtime.core.guidance import Gains
from hgs_runtime.core.host import HostConfig, gains_in_force, read_host

from stepkit import ControlValues, Rig

NAMES = ("manual", "hg-normal", "hg-strong", "automated")
OWN = Gains(k1=0.3, a1=1.0, a2=0.0, a3=0.0, a4=0.0)
PRESETS = tuple(Gains(k1=0.1 * (i + 1), a1=1.0, a2=0.0, a3=0.0, a4=0.0) for i in range(4))


def _cfg(enable_on_start: bool = True, timeout: float = 1.0) -> HostConfig:
    return HostConfig(enable_on_start=enable_on_start, control_timeout=timeout, gains=OWN, preset_gains=PRESETS,
                      preset_names=NAMES)


def _control(enable=True, reset=False, preset=None, t=10.0) -> Feed:
    return Feed(sample=ControlSample(enable_request=enable, fault_reset=reset, preset=preset), t=t)


@pytest.mark.parametrize("on_start", [True, False])
def test_without_a_control_sample_the_config_decides_and_no_reset_is_asked(on_start):
    req = read_host(_cfg(on_start), Feed(), 2, False, 10.0, [])
    assert req.requested is on_start and req.reset is False
    assert req.preset == 2 and req.gains is PRESETS[2]


@pytest.mark.parametrize("feed", [Feed(sample=None, t=5.0),
                                  Feed(sample=ControlSample(enable_request=False, fault_reset=True, preset=0))])
def test_a_feed_without_both_a_sample_and_its_time_is_no_control_sample(feed):
    """A sample counts only with the time it was taken (the control timeout is judged on it)."""
    req = read_host(_cfg(True), feed, 1, False, 10.0, [])
    assert (req.requested, req.reset, req.preset) == (True, False, 1)


@pytest.mark.parametrize("on_start", [True, False])
@pytest.mark.parametrize("enable", [True, False])
def test_the_control_messages_enable_request_overrides_the_config(on_start, enable):
    req = read_host(_cfg(on_start), _control(enable=enable), 1, False, 10.5, [])
    assert req.requested is enable


@pytest.mark.parametrize("on_start", [True, False])
def test_a_control_message_without_an_enable_request_leaves_the_config_in_charge(on_start):
    control = Feed(sample=ControlSample(enable_request=None, fault_reset=None, preset=None), t=10.0)
    req = read_host(_cfg(on_start), control, 1, False, 10.5, [])
    assert req.requested is on_start and req.reset is False


def test_a_silent_host_withdraws_its_request_judged_from_its_last_sample():
    """"A control stream silent for longer than watchdog.control_timeout_s withdraws the request"."""
    cfg = _cfg(True, timeout=1.0)
    assert read_host(cfg, _control(t=10.0), 1, False, 10.5, []).requested is True
    assert read_host(cfg, _control(t=10.0), 1, False, 11.0, []).requested is True
    assert read_host(cfg, _control(t=10.0), 1, False, 11.25, []).requested is False


@pytest.mark.parametrize("host, operator, expected", [
    (True, False, True), (False, True, True), (True, True, True), (False, False, False), (None, True, True),
    (None, False, False)])
def test_a_fault_reset_is_the_hosts_or_the_operators(host, operator, expected):
    req = read_host(_cfg(), _control(reset=host), 1, operator, 10.5, [])
    assert req.reset is expected


def test_a_preset_index_chooses_the_gains_and_a_change_is_an_event():
    events: list = []
    req = read_host(_cfg(), _control(preset=0), 2, False, 10.5, events)
    assert req.preset == 0 and req.gains is PRESETS[0]
    assert events == [("preset_changed", {"preset": "manual"})]
    events = []
    req = read_host(_cfg(), _control(preset=2), 2, False, 10.5, events)  # the one in force: no event
    assert req.preset == 2 and req.gains is PRESETS[2] and events == []


@pytest.mark.parametrize("index", [None, -1, 4, 15])
def test_no_preset_index_or_one_outside_the_list_keeps_the_preset_in_force(index):
    events: list = []
    req = read_host(_cfg(), _control(preset=index), 3, False, 10.5, events)
    assert req.preset == 3 and req.gains is PRESETS[3] and events == []
    req = read_host(_cfg(), _control(preset=index), -1, False, 10.5, events)
    assert req.preset == -1 and req.gains is OWN and events == []


def test_the_gains_of_a_preset_index():
    cfg = _cfg()
    assert [gains_in_force(cfg, i) for i in range(4)] == list(PRESETS)
    assert gains_in_force(cfg, -1) is OWN


def test_preset_minus_one_runs_the_configs_own_gains_not_the_last_preset():
    cfg = _cfg()
    assert gains_in_force(cfg, -1) is cfg.gains and gains_in_force(cfg, 0) is cfg.preset_gains[0]
    assert read_host(cfg, Feed(), -1, False, 0.0, []).gains is cfg.gains


@pytest.mark.parametrize("index", [4, 5, 15])
def test_a_preset_index_past_the_list_keeps_the_preset_in_force(index):
    cfg = _cfg()
    control = Feed(sample=ControlSample(enable_request=True, fault_reset=False, preset=index), t=0.0)
    events: list = []
    req = read_host(cfg, control, 2, False, 0.0, events)
    assert req.preset == 2 and req.gains is cfg.preset_gains[2] and events == []


def test_preset_index_3_is_the_last_one_taken():
    cfg = _cfg()
    control = Feed(sample=ControlSample(enable_request=True, fault_reset=False, preset=3), t=0.0)
    events: list = []
    assert read_host(cfg, control, 0, False, 0.0, events).preset == 3
    assert events == [("preset_changed", {"preset": "automated"})]


def test_a_control_frame_with_preset_15_does_not_stop_the_step():
    rig = Rig()
    rig.control = ControlValues(enable_request=1, preset=15)
    c = rig.run_for(0.2)[-1]
    assert c.record.preset == rig.params.config.initial_preset


def test_the_control_timeout_is_judged_strictly_after_the_last_sample():
    cfg = _cfg()
    control = Feed(sample=ControlSample(enable_request=True, fault_reset=False, preset=None), t=0.0)
    assert read_host(cfg, control, 0, False, 1.0, []).requested  # exactly the timeout: still requested
    assert not read_host(cfg, control, 0, False, 1.0 + 1e-9, []).requested
