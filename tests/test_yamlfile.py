"""The one YAML loader (hgs_runtime.configuration.yamlfile): numbers, duplicate and unknown keys, the error wording."""

from __future__ import annotations

import math

import pytest

from hgs_runtime.configuration.yamlfile import (
    ConfigError,
    Description,
    Reader,
    check_keys,
    integer,
    number,
    number_in_text,
    parse_value,
    parse_yaml,
    read_mapping,
    read_yaml,
)


class KindError(ConfigError):
    """A subclass as the course, plant and driver loaders have one."""


# ---------------------------------------------------------------------------
# numbers as people write them


@pytest.mark.parametrize("text, value", [
    ("1e9", 1e9), ("1E9", 1e9), ("1e-3", 1e-3), ("2.5e+3", 2500.0), ("1.5e3", 1500.0), ("1.e5", 1e5),
    ("+1.5", 1.5), (".5", 0.5), ("-.5", -0.5), ("+.5e1", 5.0), ("5.", 5.0), ("0.000_1", 1e-4),
    ("1_000", 1000), ("-3", -3), ("+7", 7), ("010", 10), ("0x1F", 31), ("0o17", 15), ("0b101", 5),
    (".inf", math.inf), ("-.inf", -math.inf), ("+.inf", math.inf),
])
def test_numbers_are_read_as_people_write_them(text, value):
    """A plain scalar that is a number in YAML 1.2 (or Python) notation is that number: an
    exponent without a dot or without a sign, a leading dot, a sign, underscores between
    digits; leading zeros are decimal (YAML 1.1 made ``1e9`` a string and ``010`` eight)."""
    got = parse_yaml(f"v: {text}\n", "f.yaml")["v"]
    assert got == value and type(got) is type(value)
    assert number_in_text(text, "f.csv", "v", allow_inf=True) == float(value)


def test_nan_is_a_float():
    assert math.isnan(parse_yaml("v: .nan\n", "f.yaml")["v"])


@pytest.mark.parametrize("text", ["1__0", "1_", "_1", "1:30", "e9", "1e1_0", "12abc", "nan", "inf", ".", "0x"])
def test_what_is_not_a_number_stays_a_string(text):
    """Doubled or trailing underscores, sexagesimal ``1:30`` and the bare words nan/inf are
    strings, as is anything quoted."""
    assert parse_yaml(f"v: {text}\n", "f.yaml")["v"] == text
    assert parse_yaml('v: "1e9"\n', "f.yaml")["v"] == "1e9"


def test_set_values_follow_the_same_rules():
    """``--set k=1e-3`` gives the number a file gives."""
    assert parse_value("1e-3", "--set", "a.b") == 1e-3
    assert parse_value("[1, 2e2]", "--set", "a.b") == [1, 200.0]
    assert parse_value("vcan0", "--set", "a.b") == "vcan0"


def test_invalid_yaml_in_a_set_value_is_a_config_error():
    with pytest.raises(ConfigError) as ei:
        parse_value("[1, 2", "--set", "live.cpu_affinity")
    e = ei.value
    assert (e.file, e.key) == ("--set", "live.cpu_affinity")
    assert str(e).startswith("--set: live.cpu_affinity: expected valid YAML (line 1, column 6), got invalid YAML: ")


# ---------------------------------------------------------------------------
# duplicate and unknown keys


@pytest.mark.parametrize("text, message", [
    ("a: 1\nb: 2\na: 3\n", "f.yaml: line 3: a: expected each key once, got duplicate key 'a' (first on line 1)"),
    ("x:\n  y: 1\n  y: 2\n", "f.yaml: line 3: x.y: expected each key once, got duplicate key 'y' (first on line 2)"),
    ("l:\n  - {a: 1}\n  - {a: 1, a: 2}\n",
     "f.yaml: line 3: l[1].a: expected each key once, got duplicate key 'a' (first on line 3)"),
])
def test_duplicate_keys_are_refused_with_file_line_and_key_path(text, message):
    """A key twice in one mapping is an error naming the file, the line of the second one and
    the full key path (PyYAML keeps the last value silently)."""
    with pytest.raises(ConfigError) as ei:
        parse_yaml(text, "f.yaml")
    assert str(ei.value) == message
    assert ei.value.line == int(message.split("line ")[1].split(":")[0])


def test_duplicate_key_error_has_the_callers_class():
    with pytest.raises(KindError):
        parse_yaml("a: 1\na: 2\n", "f.yaml", KindError)


def test_a_merged_key_overridden_is_not_a_duplicate():
    data = parse_yaml("base: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\n", "f.yaml")
    assert data["c"] == {"x": 3, "y": 2}


def test_the_same_key_in_different_mappings_is_fine():
    assert parse_yaml("a: {k: 1}\nb: {k: 2}\nl: [{k: 1}, {k: 2}]\n", "f.yaml")["b"] == {"k": 2}


def test_unknown_keys_name_the_full_key_path_and_the_known_keys():
    with pytest.raises(ConfigError) as ei:
        check_keys({"k1": 1, "k9": 2}, ["k1", "a1"], "f.yaml", "guidance.gains")
    assert str(ei.value) == "f.yaml: guidance.gains.k9: expected a known key (one of: k1, a1), got an unknown key"
    assert ei.value.key == "guidance.gains.k9"


# ---------------------------------------------------------------------------
# files


def test_missing_file(tmp_path):
    with pytest.raises(KindError) as ei:
        read_yaml(tmp_path / "nope.yaml", KindError)
    assert str(ei.value) == f"{tmp_path / 'nope.yaml'}: <top level>: expected an existing file, got file not found"


def test_invalid_yaml_names_line_and_column(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("a: 1\nb: [1, 2\n", encoding="utf-8")
    with pytest.raises(ConfigError) as ei:
        read_yaml(p)
    assert ei.value.expected == "valid YAML (line 3, column 1)"
    assert "got invalid YAML: " in str(ei.value)


def test_top_level_must_be_a_mapping_and_an_empty_file_is_an_empty_one(tmp_path):
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"<top level>: expected a mapping at the top level, got 'list'"):
        read_mapping(p)
    p.write_text("", encoding="utf-8")
    assert read_mapping(p) == {}


# ---------------------------------------------------------------------------
# values


@pytest.mark.parametrize("value, message", [
    (math.nan, "f: k: expected a finite number (not NaN or infinite), got nan (not a number)"),
    (math.inf, "f: k: expected a finite number (not NaN or infinite), got inf"),
    (-math.inf, "f: k: expected a finite number (not NaN or infinite), got -inf"),
    ("nan", "f: k: expected a finite number (not NaN or infinite), got 'nan'"),
    ("-Infinity", "f: k: expected a finite number (not NaN or infinite), got '-Infinity'"),
    ("abc", "f: k: expected a number, got 'abc'"),
    (True, "f: k: expected a number, got True"),
    (None, "f: k: expected a number, got null"),
])
def test_a_finite_number_refuses_nan_and_infinities_saying_so(value, message):
    """NaN and the infinities, however they are written, are refused with "a finite number"."""
    with pytest.raises(ConfigError) as ei:
        number(value, "f", "k")
    assert str(ei.value) == message


@pytest.mark.parametrize("limits, value, expected", [
    ({"lo": 0.0, "lo_open": True}, -5, "a positive number"),
    ({"lo": 0.0}, -1, "a non-negative number"),
    ({"lo": 0.0, "hi": 10.0}, 1e9, "a number in [0, 10]"),
    ({"lo": 0.0, "hi": 1e5, "lo_open": True}, 0, "a number in (0, 100000]"),
    ({"lo": 2.0}, 1, "a number >= 2"),
    ({"hi": 2.0, "hi_open": True}, 2, "a number < 2"),
    ({"lo": 0.0, "hi": 10.0}, math.nan, "a finite number in [0, 10]"),
    ({"lo": 0.0, "lo_open": True}, math.inf, "a finite positive number"),
    ({"lo": 0.0, "lo_open": True, "allow_inf": True}, math.nan, "a positive number or .inf"),
    ({"lo": 0.0, "lo_open": True, "allow_inf": True}, -math.inf, "a positive number or .inf"),
])
def test_number_ranges_are_named(limits, value, expected):
    with pytest.raises(ConfigError) as ei:
        number(value, "f", "k", **limits)
    assert ei.value.expected == expected


def test_number_takes_ints_floats_numpy_and_infinity_where_allowed():
    np = pytest.importorskip("numpy")
    assert number(3, "f", "k") == 3.0 and type(number(3, "f", "k")) is float
    assert number(np.float64(2.5), "f", "k") == 2.5
    assert number(math.inf, "f", "k", lo=0.0, lo_open=True, allow_inf=True) == math.inf
    assert number(10**400, "f", "k", allow_inf=True) == math.inf


def test_integers_are_integers():
    """An integer field takes only integers (not 2.0, not 1e3, not true)."""
    assert integer(7, "f", "k", lo=1, hi=10) == 7
    for bad in (2.0, 1e3, True, "3"):
        with pytest.raises(ConfigError, match="expected an integer in"):
            integer(bad, "f", "k", lo=1, hi=10000)
    with pytest.raises(ConfigError, match=r"expected an integer >= 1, got 0"):
        integer(0, "f", "k", lo=1)


# ---------------------------------------------------------------------------
# the error


def test_error_wording_forms():
    assert str(ConfigError("f.yaml", "a.b", "a string", 5)) == "f.yaml: a.b: expected a string, got 5"
    assert str(ConfigError("f.yaml", "a.b", "a string")) == "f.yaml: a.b: expected a string"
    assert str(ConfigError("f.yaml", "a", "a number", problem="missing required key")) == \
        "f.yaml: a: missing required key (expected a number)"
    assert str(ConfigError(None, "", "x", Description("y"))) == "<config>: <top level>: expected x, got y"
    e = ConfigError("f.yaml", "a", "each key once", Description("duplicate key 'a'"), line=4)
    assert str(e) == "f.yaml: line 4: a: expected each key once, got duplicate key 'a'"
    assert isinstance(e, ValueError)


def test_restated_keeps_the_class_and_the_other_parts():
    e = KindError("f.yaml", "k", "a number", "x", line=3).restated(expected="a number (or null)")
    assert type(e) is KindError
    assert str(e) == "f.yaml: line 3: k: expected a number (or null), got 'x'"


def test_long_containers_are_described_not_dumped():
    e = ConfigError("f", "k", "a number", list(range(100)))
    assert str(e) == "f: k: expected a number, got a list of 100 items"
    assert str(ConfigError("f", "k", "a number", {"a": 1})) == "f: k: expected a number, got {'a': 1}"


# ---------------------------------------------------------------------------
# Reader


def test_reader_takes_values_and_refuses_the_rest():
    r = Reader("f.yaml", {"a": 1e-3, "n": 3, "s": {"b": True}, "extra": 1}, KindError)
    assert r.take_float("a", 0.0, 1.0) == 1e-3
    assert r.take_int("n", 1, 5) == 3
    assert r.take_number("missing", 0.0, 1.0, default=None) is None
    s = r.section("s")
    assert s.take_bool("b") is True
    s.finish()
    with pytest.raises(KindError) as ei:
        r.finish()
    assert str(ei.value) == "f.yaml: extra: expected a known key (one of: a, n, missing, s), got an unknown key"


def test_reader_missing_keys_and_sections():
    r = Reader("f.yaml", {"sec": {}}, KindError)
    with pytest.raises(KindError) as ei:
        r.section("sec").take_float("x", 0.0, 1.0)
    assert str(ei.value) == "f.yaml: sec.x: missing required key (expected a number in [0, 1])"
    with pytest.raises(KindError) as ei:
        r.section("other")
    assert str(ei.value) == "f.yaml: other: missing required section (expected a mapping)"


def test_reader_null_where_allowed_and_its_wording():
    r = Reader("f.yaml", {"t": None, "u": "soon", "v": math.nan})
    assert r.take_number("t", 0.0, 10.0, allow_none=True) is None
    with pytest.raises(ConfigError, match=r"u: expected a number in \[0, 10\] or null, got 'soon'"):
        r.take_number("u", 0.0, 10.0, allow_none=True)
    with pytest.raises(ConfigError, match=r"v: expected a finite number in \[0, 10\] or null, got nan"):
        r.take_number("v", 0.0, 10.0, allow_none=True)


def test_reader_needs_a_mapping_with_string_keys():
    with pytest.raises(ConfigError, match=r"f.yaml: s: expected a mapping of keys to values, got 5"):
        Reader("f.yaml", {"s": 5}).section("s")
    with pytest.raises(ConfigError, match=r"f.yaml: 1: expected a string key, got 1"):
        Reader("f.yaml", {1: 2})


def test_reader_items_and_choices():
    with pytest.raises(ConfigError, match=r"segs\[1\]: expected a mapping of keys to values, got 3"):
        Reader("f.yaml", {"segs": [{"type": "arc"}, 3]}).items("segs")
    items = Reader("f.yaml", {"segs": [{"type": "arc"}]}).items("segs")
    with pytest.raises(ConfigError, match=r"segs\[0\].type: expected 'left' or 'right', got 'arc'"):
        items[0].take_choice("type", ("left", "right"))
    with pytest.raises(ConfigError, match=r"segs: expected a non-empty list of mappings, got \[\]"):
        Reader("f.yaml", {"segs": []}).items("segs", non_empty=True)
