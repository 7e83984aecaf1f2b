"""Configuration loading, presets, overrides and every class of bad config (hgs_runtime.configuration.settings)."""

from __future__ import annotations

import copy
import dataclasses
import math
import shutil
from pathlib import Path

import pytest
import yaml

from hgs_runtime.configuration import settings as C
from hgs_runtime.configuration.settings import ConfigError, load_config, parse_override, resolve_course_path

REPO = Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO / "config"
DEFAULT_YAML = CONFIG_DIR / "default.yaml"
DBC_PATH = REPO / "dbc" / "hgs_eps.dbc"

# Gains per preset from the thesis (digest table, sec. 2.5.2 / 3.2.2.3)
THESIS_GAINS = {
    "manual": (0.0, 1.9, 0.05, 38.0, 1.9),
    "hg-normal": (0.25, 1.9, 0.05, 38.0, 1.9),
    "hg-strong": (0.5, 1.9, 0.05, 38.0, 1.9),
    "automated": (1.0, 1.9, 0.05, 38.0, 1.9),
    "study2-normal": (0.25, 3.2, 0.08, 20.0, 0.50),
    "study2-strong": (0.5, 3.2, 0.08, 20.0, 0.50),
}

COURSE_TEXT = """\
name: tiny
lane_width_m: 3.6
lanes: 2
ego_lane: 1
speed_kmh: 60
start: {x_m: 0, y_m: 0, heading_deg: 0}
segments:
  - {type: straight, length_m: 500}
"""


def gains_tuple(cfg):
    g = cfg.guidance.gains
    return (g.k1, g.a1, g.a2, g.a3, g.a4)


@pytest.fixture
def course_file(tmp_path):
    p = tmp_path / "courses_here" / "tiny.yaml"
    p.parent.mkdir()
    p.write_text(COURSE_TEXT, encoding="utf-8")
    return p


@pytest.fixture
def base(course_file):
    """default.yaml as a dict, with absolute DBC and course paths so it can live anywhere."""
    data = yaml.safe_load(DEFAULT_YAML.read_text(encoding="utf-8"))
    data["protocol"]["dbc"] = str(DBC_PATH)
    data["course"] = str(course_file)
    return data


def write_cfg(folder: Path, data, name="cfg.yaml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def assert_config_error(ei, file, key, expected_part=None):
    e = ei.value
    assert e.file == str(file)
    assert e.key == key
    msg = str(e)
    assert msg.startswith(f"{file}: {key}: expected ")
    if expected_part is not None:
        assert expected_part in e.expected, e.expected


# ---------------------------------------------------------------------------
# the shipped config


def test_load_default_config():
    cfg = load_config()
    assert cfg.source == str(DEFAULT_YAML)
    assert Path(cfg.base_dir) == DEFAULT_YAML.resolve().parent
    assert cfg.rate_hz == 120.0
    assert cfg.period_s == pytest.approx(1 / 120)
    assert cfg.preset == "hg-normal"
    assert gains_tuple(cfg) == pytest.approx(THESIS_GAINS["hg-normal"])
    assert cfg.limits.max_torque_nm == 5.0  # the thesis' 5 N·m bound
    assert cfg.lane_errors.near_time_s == 0.3 and cfg.lane_errors.far_time_s == 0.7
    assert Path(cfg.protocol.dbc).is_absolute()
    assert Path(cfg.protocol.dbc) == DBC_PATH.resolve()
    assert cfg.course == "chapter4"
    assert resolve_course_path(cfg) == CONFIG_DIR / "courses" / "chapter4.yaml"
    assert resolve_course_path(cfg).exists()
    assert "steering" not in cfg.protocol.signals  # the steering unit is mapped by its profile
    assert Path(cfg.unit) == (CONFIG_DIR / "units" / "reference.yaml").resolve()
    assert cfg.watchdog.lane_change_rearm_s is None
    assert cfg.live.cpu_affinity is None
    # the sim paths are resolved against config/
    assert Path(cfg.sim.plant) == (CONFIG_DIR / "plant.yaml").resolve()


def test_default_path_argument_is_the_same():
    assert load_config(DEFAULT_YAML) == load_config(str(DEFAULT_YAML))
    assert load_config(DEFAULT_YAML).to_dict() == load_config().to_dict()


def test_config_is_frozen():
    cfg = load_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.rate_hz = 100.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.limits.max_torque_nm = 100.0  # type: ignore[misc]


def test_to_dict_and_path():
    cfg = load_config()
    d = cfg.to_dict()
    assert "base_dir" not in d
    assert d["limits"]["max_torque_nm"] == 5.0
    assert cfg.path("x.yaml") == Path(cfg.base_dir) / "x.yaml"
    assert cfg.path("/abs/x.yaml") == Path("/abs/x.yaml")
    assert "max_torque_nm: 5.0" in C.to_yaml(cfg)


# ---------------------------------------------------------------------------
# presets


@pytest.mark.parametrize("name", sorted(THESIS_GAINS))
def test_each_preset_sets_its_gains(name):
    cfg = load_config(preset=name)
    assert cfg.preset == name
    assert gains_tuple(cfg) == pytest.approx(THESIS_GAINS[name])
    # only the gains change; the rest is the base file
    assert cfg.limits == load_config().limits


def test_presets_differ():
    seen = {name: gains_tuple(load_config(preset=name)) for name in THESIS_GAINS}
    assert len(set(seen.values())) == len(seen)


def test_preset_argument_beats_file_preset(base, tmp_path):
    base["preset"] = "hg-strong"
    p = write_cfg(tmp_path, base)
    assert load_config(p).guidance.gains.k1 == 0.5
    assert load_config(p, preset="automated").guidance.gains.k1 == 1.0


def test_no_preset_keeps_file_gains(base, tmp_path):
    base.pop("preset")
    base["guidance"]["gains"]["k1"] = 0.33
    cfg = load_config(write_cfg(tmp_path, base))
    assert cfg.preset is None and cfg.guidance.gains.k1 == 0.33


def test_local_preset_folder_is_preferred(base, tmp_path):
    write_cfg(tmp_path / "presets", {"guidance": {"gains": {"k1": 0.3}}}, "hg-normal.yaml")
    cfg = load_config(write_cfg(tmp_path, base))
    assert cfg.guidance.gains.k1 == 0.3
    assert cfg.guidance.gains.a3 == 38.0  # merged, not replaced


def test_preset_paths_resolve_against_preset_folder(base, tmp_path):
    other = tmp_path / "dbc2" / "other.dbc"
    other.parent.mkdir()
    shutil.copy(DBC_PATH, other)
    write_cfg(tmp_path / "presets", {"protocol": {"dbc": "../dbc2/other.dbc"}}, "rig.yaml")
    cfg = load_config(write_cfg(tmp_path, base), preset="rig")
    assert Path(cfg.protocol.dbc) == other.resolve()
    assert cfg.preset == "rig"


KNOWN_PRESETS = "a preset name (one of: automated, hg-normal, hg-strong, manual, study2-normal, study2-strong)"


def test_unknown_preset_name(base, tmp_path):
    """A preset given as the --preset argument is the command line's error, not the config
    file's (which has a preset of its own, fine): it names --preset, lists the presets there are
    and suggests the closest."""
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, preset="hg-nomal")
    e = ei.value
    assert (e.file, e.key, e.expected) == ("command line", "--preset", KNOWN_PRESETS)
    assert str(e) == f"command line: --preset: expected {KNOWN_PRESETS}, got 'hg-nomal' (did you mean 'hg-normal'?)"
    assert str(p) not in str(e)


def test_unknown_preset_far_from_any_gets_no_suggestion(base, tmp_path):
    with pytest.raises(ConfigError) as ei:
        load_config(write_cfg(tmp_path, base), preset="zzz")
    assert str(ei.value) == f"command line: --preset: expected {KNOWN_PRESETS}, got 'zzz'"


def test_unknown_preset_error_names_the_file(base, tmp_path):
    base["preset"] = "hg-nomal"
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_config_error(ei, p, "preset")
    assert str(ei.value) == f"{p}: preset: expected {KNOWN_PRESETS}, got 'hg-nomal' (did you mean 'hg-normal'?)"


def test_unknown_preset_error_names_the_base_file_that_sets_it(base, tmp_path):
    """A preset set in a base file is that file's error, not the file built on it."""
    base["preset"] = "hg-stong"
    parent = write_cfg(tmp_path, base, "parent.yaml")
    child = write_cfg(tmp_path, {"base": "parent.yaml", "rate_hz": 120}, "child.yaml")
    with pytest.raises(ConfigError) as ei:
        load_config(child)
    e = ei.value
    assert (Path(e.file).resolve(), e.key) == (parent.resolve(), "preset")
    assert "did you mean 'hg-strong'?" in str(e)


@pytest.mark.parametrize(
    "preset_data, key, expected_part",
    [
        ({"guidance": {"gains": {"k1": -1}}}, "guidance.gains.k1", "a number in [0, 10]"),
        ({"guidance": {"gainz": {"k1": 1}}}, "guidance.gainz", "a known key"),
        ({"limits": {"max_torque_nm": "big"}}, "limits.max_torque_nm", "a number"),
        ({"preset": "hg-strong"}, "preset", "no nested preset"),
        (["not", "a", "mapping"], "<top level>", "a mapping at the top level"),
    ],
)
def test_bad_preset_file_is_named(base, tmp_path, preset_data, key, expected_part):
    pp = write_cfg(tmp_path / "presets", preset_data, "broken.yaml")
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, preset="broken")
    assert_config_error(ei, pp, key, expected_part)


# ---------------------------------------------------------------------------
# paths


def test_relative_paths_resolve_against_config_folder(base, tmp_path, course_file, monkeypatch):
    cfg_dir = tmp_path / "rig" / "conf"
    (tmp_path / "rig" / "dbc").mkdir(parents=True)
    shutil.copy(DBC_PATH, tmp_path / "rig" / "dbc" / "eps.dbc")
    (cfg_dir / "tracks").mkdir(parents=True)
    shutil.copy(course_file, cfg_dir / "tracks" / "tiny.yaml")
    base["protocol"]["dbc"] = "../dbc/eps.dbc"
    base["course"] = "tracks/tiny.yaml"
    p = write_cfg(cfg_dir, base)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    cfg = load_config(p)
    assert Path(cfg.protocol.dbc) == (tmp_path / "rig" / "dbc" / "eps.dbc").resolve()
    assert resolve_course_path(cfg) == (cfg_dir / "tracks" / "tiny.yaml").resolve()


def test_bare_course_name_means_shipped_course(base, tmp_path):
    base["course"] = "study1"
    cfg = load_config(write_cfg(tmp_path, base))
    assert cfg.course == "study1"
    assert resolve_course_path(cfg) == CONFIG_DIR / "courses" / "study1.yaml"


def test_default_dbc_path_does_not_depend_on_cwd(tmp_path, course_file, monkeypatch):
    (tmp_path / "dbc").mkdir()
    shutil.copy(DBC_PATH, tmp_path / "dbc" / "hgs_eps.dbc")
    p = write_cfg(tmp_path / "cfg", {"course": str(course_file)})
    deep = tmp_path / "a" / "b"
    deep.mkdir(parents=True)
    monkeypatch.chdir(deep)  # ../dbc/hgs_eps.dbc does not exist from here
    cfg = load_config(p)
    assert Path(cfg.protocol.dbc).is_absolute() and Path(cfg.protocol.dbc).exists()


# ---------------------------------------------------------------------------
# bad configs


def _set(path, value):
    def f(d):
        node = d
        for k in path[:-1]:
            node = node.setdefault(k, {})
        node[path[-1]] = value
    return f


BAD = [
    # unknown keys
    ("unknown top key", _set(["colour"], "red"), "colour", "a known key"),
    ("unknown nested key", _set(["limits", "max_torque"], 5.0), "limits.max_torque", "a known key"),
    ("unknown deep key", _set(["guidance", "gains", "k5"], 1.0), "guidance.gains.k5", "a known key"),
    # wrong types
    ("string for number", _set(["limits", "max_torque_nm"], "five"), "limits.max_torque_nm", "a number"),
    ("bool for number", _set(["rate_hz"], True), "rate_hz", "a number"),
    ("float for integer", _set(["watchdog", "invalid_window_frames"], 2.5), "watchdog.invalid_window_frames",
     "an integer"),
    ("string for bool", _set(["bus", "fd"], "yes"), "bus.fd", "true or false"),
    ("number for string", _set(["protocol", "dbc"], 0), "protocol.dbc", "a string"),
    ("list for channel", _set(["bus", "channel"], [0]), "bus.channel", "a string or an integer"),
    ("bool for channel", _set(["bus", "channel"], True), "bus.channel", "a string or an integer"),
    ("unknown interface", _set(["bus", "interface"], "pcan-usb"), "bus.interface",
     "a python-can interface (one of: canalystii"),
    ("bad literal", _set(["live", "gc"], "sometimes"), "live.gc", "one of"),
    ("bad list item", _set(["protocol", "unit_state_ready"], [1, "two"]), "protocol.unit_state_ready[1]",
     "an integer"),
    ("scalar for list", _set(["control", "presets"], "manual"), "control.presets", "a list"),
    ("scalar for section", _set(["limits"], 5), "limits", "a mapping"),
    ("scalar for mapping", _set(["protocol", "messages"], "EPS_Status"), "protocol.messages", "a mapping"),
    ("nan", _set(["limits", "ramp_out_s"], math.nan), "limits.ramp_out_s", "a finite number in [0, 30]"),
    ("bad optional", _set(["watchdog", "lane_change_rearm_s"], "soon"), "watchdog.lane_change_rearm_s",
     "a positive number or null"),
    # out of range
    ("negative ramp", _set(["limits", "ramp_in_s"], -1.0), "limits.ramp_in_s", "a number in [0, 30]"),
    ("zero max torque", _set(["limits", "max_torque_nm"], 0), "limits.max_torque_nm", "a number in (0, 20]"),
    ("huge max torque", _set(["limits", "max_torque_nm"], 25.0), "limits.max_torque_nm", "a number in (0, 20]"),
    ("zero rate", _set(["rate_hz"], 0), "rate_hz", "a number in (0, 1000]"),
    ("counter step", _set(["protocol", "max_counter_step"], 8), "protocol.max_counter_step", "an integer in [1, 7]"),
    ("zero rearm", _set(["watchdog", "lane_change_rearm_s"], 0.0), "watchdog.lane_change_rearm_s", "a positive number or null"),
    ("gain too big", lambda d: (d.pop("preset"), _set(["guidance", "gains", "k1"], 11)(d)), "guidance.gains.k1",
     "a number in [0, 10]"),
    ("priority", _set(["live", "sched_fifo_priority"], 100), "live.sched_fifo_priority", "an integer in [1, 99]"),
    # cross-field
    ("rate_down too low", _set(["limits", "rate_down_nm_per_s"], 5.0), "limits.rate_down_nm_per_s",
     "min(ramp_out_s, live.shutdown_ramp_s) = 10"),
    ("far before near", _set(["lane_errors", "far_time_s"], 0.2), "lane_errors.far_time_s", "near_time_s"),
    ("invalid frames", _set(["watchdog", "invalid_frames_to_fault"], 11), "watchdog.invalid_frames_to_fault",
     "invalid_window_frames"),
    ("deadline misses", _set(["watchdog", "deadline_misses_to_fault"], 121), "watchdog.deadline_misses_to_fault",
     "deadline_miss_window_cycles"),
    # files
    ("missing dbc", _set(["protocol", "dbc"], "/nonexistent/hgs.dbc"), "protocol.dbc", "an existing DBC file"),
    ("missing relative dbc", _set(["protocol", "dbc"], "nope.dbc"), "protocol.dbc", "an existing DBC file"),
    ("missing course", _set(["course"], "/nonexistent/course.yaml"), "course", "an existing course file"),
    ("missing shipped course", _set(["course"], "nosuchcourse"), "course", "an existing course file"),
]


@pytest.mark.parametrize("what, mutate, key, expected_part", BAD, ids=[b[0] for b in BAD])
def test_bad_config(base, tmp_path, what, mutate, key, expected_part):
    data = copy.deepcopy(base)
    mutate(data)
    p = write_cfg(tmp_path, data)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_config_error(ei, p, key, expected_part)


def test_rate_down_cross_field_boundary(base, tmp_path):
    base["limits"].update(max_torque_nm=5.0, ramp_out_s=0.5, rate_down_nm_per_s=10.0)
    assert load_config(write_cfg(tmp_path, base)).limits.rate_down_nm_per_s == 10.0
    base["limits"]["rate_down_nm_per_s"] = 9.99
    with pytest.raises(ConfigError):
        load_config(write_cfg(tmp_path, base))
    # a zero ramp-out (an immediate cut) is outside the steering unit's envelope (min_ramp_out_s)
    base["limits"]["ramp_out_s"] = 0.0
    base["limits"]["rate_down_nm_per_s"] = 10.0
    with pytest.raises(ConfigError) as ei:
        load_config(write_cfg(tmp_path, base))
    assert ei.value.key == "limits.ramp_out_s" and "min_ramp_out_s 0.25" in str(ei.value)


def test_missing_file_names_are_reported(base, tmp_path):
    base["protocol"]["dbc"] = "nope.dbc"
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert str((tmp_path / "nope.dbc").resolve()) in str(ei.value)
    base["protocol"]["dbc"] = str(DBC_PATH)
    base["course"] = "nosuchcourse"
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert str(CONFIG_DIR / "courses" / "nosuchcourse.yaml") in str(ei.value)


def test_int_accepted_for_float_and_null_for_optional(base, tmp_path):
    base["limits"]["max_torque_nm"] = 4
    base["watchdog"]["lane_change_rearm_s"] = 3
    base["bus"]["bitrate"] = None
    cfg = load_config(write_cfg(tmp_path, base))
    assert cfg.limits.max_torque_nm == 4.0 and isinstance(cfg.limits.max_torque_nm, float)
    assert cfg.watchdog.lane_change_rearm_s == 3.0
    assert cfg.bus.bitrate is None


def test_missing_config_file(tmp_path):
    p = tmp_path / "absent.yaml"
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_config_error(ei, p, "<top level>", "an existing file")


def test_bad_yaml_syntax(base, tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("rate_hz: 120\nlimits: {max_torque_nm: 5\nbus: [\n", encoding="utf-8")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_config_error(ei, p, "<top level>", "valid YAML")
    assert "line" in ei.value.expected


def test_tab_indentation_is_bad_yaml(tmp_path):
    p = tmp_path / "tabs.yaml"
    p.write_text("limits:\n\tmax_torque_nm: 5\n", encoding="utf-8")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_config_error(ei, p, "<top level>", "valid YAML (line 2")


@pytest.mark.parametrize("text, got", [("- a\n- b\n", "list"), ("42\n", "int"), ("just a string\n", "str")])
def test_non_mapping_top_level(tmp_path, text, got):
    p = tmp_path / "list.yaml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_config_error(ei, p, "<top level>", "a mapping at the top level")
    assert repr(got) in str(ei.value)


def test_from_mapping_without_file():
    with pytest.raises(ConfigError) as ei:
        C.from_mapping(C.LimitsSection, {"max_torque_nm": -1})
    assert ei.value.file == "<config>"
    assert ei.value.key == "max_torque_nm"
    assert str(ei.value) == "<config>: max_torque_nm: expected a number in (0, 20], got -1"


# ---------------------------------------------------------------------------
# --set overrides


@pytest.mark.parametrize(
    "text, keys, value",
    [
        ("limits.max_torque_nm=4", ["limits", "max_torque_nm"], 4),
        (" limits.ramp_in_s = 0.5", ["limits", "ramp_in_s"], 0.5),
        ("bus.channel=vcan0", ["bus", "channel"], "vcan0"),
        ("watchdog.lane_change_rearm_s=null", ["watchdog", "lane_change_rearm_s"], None),
        ("live.cpu_affinity=[2, 3]", ["live", "cpu_affinity"], [2, 3]),
        ("bus.fd=true", ["bus", "fd"], True),
        ("course=a=b.yaml", ["course"], "a=b.yaml"),  # split at the first '=' only
    ],
)
def test_parse_override(text, keys, value):
    assert parse_override(text) == (keys, value)


def test_parse_override_without_equals():
    with pytest.raises(ConfigError) as ei:
        parse_override("limits.max_torque_nm")
    assert ei.value.file == "--set"
    assert ei.value.key == "limits.max_torque_nm"
    assert "key.path=value" in str(ei.value)
    with pytest.raises(ConfigError):
        load_config(overrides=["limits.max_torque_nm"])


def test_overrides_take_effect(base, tmp_path):
    p = write_cfg(tmp_path, base)
    cfg = load_config(p, overrides=["limits.max_torque_nm=4", "watchdog.lane_change_rearm_s=2.5",
                                    "bus.channel=vcan0", "live.cpu_affinity=[1]"])
    assert cfg.limits.max_torque_nm == 4.0
    assert cfg.watchdog.lane_change_rearm_s == 2.5
    assert cfg.bus.channel == "vcan0"
    assert cfg.live.cpu_affinity == [1]
    # everything else untouched, and nothing leaks into the next load
    assert cfg.limits.rate_up_nm_per_s == 5.0
    assert load_config(p).limits.max_torque_nm == 5.0


def test_override_beats_preset(base, tmp_path):
    p = write_cfg(tmp_path, base)
    cfg = load_config(p, preset="hg-strong", overrides=["guidance.gains.k1=0.4"])
    assert cfg.guidance.gains.k1 == 0.4
    assert cfg.guidance.gains.a3 == 38.0


def test_override_creates_missing_sections(base, tmp_path):
    base.pop("watchdog")
    p = write_cfg(tmp_path, base)
    cfg = load_config(p, overrides=["watchdog.min_speed_mps=5"])
    assert cfg.watchdog.min_speed_mps == 5.0
    assert cfg.watchdog.stale_periods == 3.0  # the built-in default


@pytest.mark.parametrize(
    "override, key, expected_part",
    [
        ("limits.max_torque_nm=abc", "limits.max_torque_nm", "a number"),
        ("limits.bogus=1", "limits.bogus", "a known key"),
        ("limits.max_torque_nm=0", "limits.max_torque_nm", "a number in (0, 20]"),
        ("live.gc=never", "live.gc", "one of"),
    ],
)
def test_bad_override_is_reported(base, tmp_path, override, key, expected_part):
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, overrides=[override])
    assert_config_error(ei, f"{p} (with --set)", key, expected_part)


def test_override_cross_field_error(base, tmp_path):
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, overrides=["limits.rate_down_nm_per_s=1"])
    assert ei.value.key == "limits.rate_down_nm_per_s"
    assert ei.value.file.startswith(str(p))


def test_override_of_preset_is_consistent(base, tmp_path):
    p = write_cfg(tmp_path, base)
    try:
        cfg = load_config(p, overrides=["preset=hg-strong"])
    except ConfigError:
        return  # refusing it is fine too
    assert cfg.preset == "hg-strong"
    assert gains_tuple(cfg) == pytest.approx(THESIS_GAINS["hg-strong"])


def test_preset_argument_beats_set_preset(base, tmp_path):
    p = write_cfg(tmp_path, base)
    cfg = load_config(p, preset="automated", overrides=["preset=hg-strong"])
    assert cfg.preset == "automated" and cfg.guidance.gains.k1 == 1.0


def test_set_unknown_preset(base, tmp_path):
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, overrides=["preset=hg-strnog"])
    assert (ei.value.file, ei.value.key) == ("--set", "preset")
    assert str(ei.value) == f"--set: preset: expected {KNOWN_PRESETS}, got 'hg-strnog' (did you mean 'hg-strong'?)"


# ---------------------------------------------------------------------------
# numbers as people write them, duplicate keys, the wording (hgs_runtime.configuration.yamlfile)


def test_set_1e9_is_a_number_refused_by_its_range(base, tmp_path):
    """``--set guidance.gains.k1=1e9`` is read as the number 1e9 (YAML 1.1 made it the string
    '1e9', refused as "expected a number") and refused by the range check, naming the range."""
    base.pop("preset")
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, overrides=["guidance.gains.k1=1e9"])
    assert_config_error(ei, f"{p} (with --set)", "guidance.gains.k1", "a number in [0, 10]")
    assert ei.value.got == 1e9
    assert str(ei.value).endswith("guidance.gains.k1: expected a number in [0, 10], got 1000000000.0")


@pytest.mark.parametrize("text, value", [("1e-3", 1e-3), ("2e-3", 2e-3), ("+1.5e-3", 1.5e-3), (".5e-3", 5e-4)])
def test_exponent_numbers_in_a_file_and_in_set(base, tmp_path, text, value):
    """``1e-3``, ``+1.5e-3``, ``.5e-3`` are numbers in a config file and in ``--set`` (YAML 1.1
    made them strings: "expected a number, got '1e-3'")."""
    data = {k: v for k, v in base.items() if k != "live"}
    p = tmp_path / "cfg.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False) + f"live:\n  spin_s: {text}\n", encoding="utf-8")
    assert load_config(p).live.spin_s == value
    assert load_config(write_cfg(tmp_path, base, "b.yaml"), overrides=[f"live.spin_s={text}"]).live.spin_s == value


@pytest.mark.parametrize("value, got", [("nan", "'nan'"), (".nan", "nan (not a number)"), (".inf", "inf"),
                                        ("-.inf", "-inf"), ("inf", "'inf'")])
def test_nan_and_inf_are_refused_as_not_finite(base, tmp_path, value, got):
    """NaN and the infinities (``.nan``/``.inf`` or the bare words) where a finite number is
    expected are refused with "a finite ... number", naming its range (before: "expected a number, got 'nan'", and
    an infinite gain passed the range check ``>= 0``)."""
    base.pop("preset")
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, overrides=[f"guidance.gains.a1={value}"])
    assert str(ei.value) == (f"{p} (with --set): guidance.gains.a1: expected a finite non-negative "
                             f"number, got {got}")


def test_nan_in_an_optional_number_is_refused_as_not_finite(base, tmp_path):
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, overrides=["watchdog.lane_change_rearm_s=.nan"])
    assert ei.value.expected == "a finite positive number or null"


def test_duplicate_key_in_a_config_file(base, tmp_path):
    """A key given twice is an error naming the file, the line and the key path (it was
    silently the last value)."""
    p = tmp_path / "cfg.yaml"
    p.write_text(yaml.safe_dump(base, sort_keys=False) + "rate_hz: 100\n", encoding="utf-8")
    line = len(p.read_text().splitlines())
    first = 1 + next(i for i, t in enumerate(p.read_text().splitlines()) if t.startswith("rate_hz:"))
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert str(ei.value) == (f"{p}: line {line}: rate_hz: expected each key once, got duplicate key 'rate_hz' "
                             f"(first on line {first})")


def test_duplicate_nested_key_in_a_preset_file(base, tmp_path):
    (tmp_path / "presets").mkdir()
    pp = tmp_path / "presets" / "twice.yaml"
    pp.write_text("guidance:\n  gains:\n    k1: 0.5\n    k1: 0.6\n", encoding="utf-8")
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p, preset="twice")
    assert (ei.value.file, ei.value.key, ei.value.line) == (str(pp), "guidance.gains.k1", 4)


def test_unknown_key_wording(base, tmp_path):
    """An unknown key reads "expected a known key (one of: ...), got an unknown key" (it read
    "got 'unknown key'", as if that were the value)."""
    base["guidance"]["gains"]["k9"] = 1.0
    p = write_cfg(tmp_path, base)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert str(ei.value) == (f"{p}: guidance.gains.k9: expected a known key (one of: k1, a1, a2, a3, a4), "
                             "got an unknown key")


def test_invalid_yaml_in_set_is_a_config_error(base, tmp_path):
    """A ``--set`` value that is not valid YAML is a config error naming --set and the key (it
    was a YAML exception, a traceback from the CLI)."""
    with pytest.raises(ConfigError) as ei:
        load_config(write_cfg(tmp_path, base), overrides=["live.cpu_affinity=[1, 2"])
    assert (ei.value.file, ei.value.key) == ("--set", "live.cpu_affinity")
    assert "expected valid YAML" in str(ei.value)


def test_set_with_an_empty_key_part(base, tmp_path):
    with pytest.raises(ConfigError, match=r"--set: limits\.\.max_torque_nm: expected a dotted key path"):
        load_config(write_cfg(tmp_path, base), overrides=["limits..max_torque_nm=4"])


def test_no_doubled_expected_in_config_errors(base, tmp_path):
    """No config message says "expected" twice in a row or puts a sentence after it."""
    cases = [["limits.max_torque_nm=abc"], ["limits.bogus=1"], ["guidance.gains.k1=1e9"], ["bus.fd=maybe"],
             ["live.gc=never"], ["watchdog.lane_change_rearm_s=soon"], ["protocol.unit_state_ready=[1, x]"]]
    p = write_cfg(tmp_path, base)
    for overrides in cases:
        with pytest.raises(ConfigError) as ei:
            load_config(p, overrides=overrides)
        msg = str(ei.value).removeprefix(ei.value.file)
        assert msg.count("expected") == 1 and "expected expected" not in msg, msg
        assert ": expected " in msg and "got 'unknown key'" not in msg, msg


# ---------------------------------------------------------------------------
# base files


def test_base_file_is_merged_under(base, tmp_path):
    parent = write_cfg(tmp_path / "common", base, "parent.yaml")
    child = write_cfg(tmp_path / "rig", {"base": "../common/parent.yaml", "limits": {"max_torque_nm": 4.0},
                                         "bus": {"channel": "vcan0"}}, "child.yaml")
    cfg = load_config(child)
    assert cfg.limits.max_torque_nm == 4.0
    assert cfg.limits.rate_up_nm_per_s == 5.0  # from the parent
    assert cfg.bus.channel == "vcan0" and cfg.bus.interface == "virtual"
    assert Path(cfg.base).resolve() == parent.resolve()
    assert cfg.source == str(child)


def test_base_relative_paths_resolve_against_the_base_folder(base, tmp_path, course_file):
    common = tmp_path / "common"
    common.mkdir()
    shutil.copy(DBC_PATH, common / "eps.dbc")
    base["protocol"]["dbc"] = "eps.dbc"
    write_cfg(common, base, "parent.yaml")
    child = write_cfg(tmp_path / "rig", {"base": "../common/parent.yaml"}, "child.yaml")
    cfg = load_config(child)
    assert Path(cfg.protocol.dbc) == (common / "eps.dbc").resolve()


def test_missing_base_file(tmp_path):
    child = write_cfg(tmp_path, {"base": "nope.yaml"}, "child.yaml")
    with pytest.raises(ConfigError) as ei:
        load_config(child)
    assert_config_error(ei, child.resolve(), "base", "an existing config file")


def test_base_cycle(tmp_path):
    a = write_cfg(tmp_path, {"base": "b.yaml"}, "a.yaml")
    write_cfg(tmp_path, {"base": "a.yaml"}, "b.yaml")
    with pytest.raises(ConfigError) as ei:
        load_config(a)
    assert ei.value.key == "base" and "no cycle" in ei.value.expected


def test_base_must_be_a_string(tmp_path):
    a = write_cfg(tmp_path, {"base": 3}, "a.yaml")
    with pytest.raises(ConfigError) as ei:
        load_config(a)
    assert_config_error(ei, a.resolve(), "base", "a string")


def test_error_in_base_file_is_reported(base, tmp_path):
    base["limits"]["ramp_in_s"] = "slow"
    write_cfg(tmp_path / "common", base, "parent.yaml")
    child = write_cfg(tmp_path / "rig", {"base": "../common/parent.yaml"}, "child.yaml")
    with pytest.raises(ConfigError) as ei:
        load_config(child)
    assert ei.value.key == "limits.ramp_in_s"
    assert "a number" in ei.value.expected


def test_error_in_base_file_names_the_base_file(base, tmp_path):
    base["limits"]["ramp_in_s"] = "slow"
    parent = write_cfg(tmp_path / "common", base, "parent.yaml")
    child = write_cfg(tmp_path / "rig", {"base": "../common/parent.yaml"}, "child.yaml")
    with pytest.raises(ConfigError) as ei:
        load_config(child)
    assert Path(ei.value.file).resolve() == parent.resolve()
    assert ei.value.key == "limits.ramp_in_s"
