"""Course files (YAML, or a CSV polyline) to a :class:`~hgs_runtime.course.Course`.

Read with the project's one YAML loader (:mod:`.yamlfile`): unknown and
duplicate keys are errors, numbers such as ``1e3`` are numbers.

Course file (YAML)
------------------
Lengths are metres, angles degrees (``heading_deg``, ``angle_deg``: the only place
where degrees are accepted), speed km/h.  ::

    name: chapter4               # optional, default: file stem
    description: >-              # optional free text; state the assumptions here
      ...
    lane_width_m: 3.6            # required, > 0
    lanes: 2                     # optional int >= 1, default 1
    ego_lane: 1                  # optional, 1-based from the LEFT road edge, default 1
    shoulder_left_m: 0.0         # optional paved shoulder outside the left lane edge
    shoulder_right_m: 0.0        # optional, same on the right
    speed_kmh: 60                # optional nominal speed (simulator defaults)
    max_offset_m: 50             # optional, |offset| above this -> status FAR (.inf: never)
    start: {x_m: 0, y_m: 0, heading_deg: 0}   # optional, each key defaults to 0
    segments:                    # the reference line (ego-lane centreline)
      - {type: straight, length_m: 1000}
      - {type: clothoid, length_m: 50, radius_end_m: 200, turn: left}
      - {type: arc, length_m: 314, radius_m: 200, turn: left}    # or angle_deg: 90
      - {type: clothoid, length_m: 50, radius_end_m: .inf}     # or straight_end: true
      - {type: straight, length_m: 500, note: "free text"}     # note: any segment
    parts:                       # optional named parts, strictly increasing start_m
      - {name: part1, start_m: 0}          # a part ends where the next one starts
      - {name: part2, start_m: 4000}

Instead of ``segments`` a file may give ``polyline: track.csv`` (path relative to the
YAML file; ``start`` is then not allowed) plus the optional polyline settings
``curvature_window_m`` (5), ``straight_min_radius_m`` (2000: sections with a larger
radius count as straight) and ``min_section_m`` (10: shorter runs are merged into
their neighbour).  ``turn`` is ``left`` or ``right``; a clothoid needs ``turn`` when
its end radius is finite and must not have it when it ends straight.

``load_course("track.csv")`` reads a polyline directly (:mod:`.course_csv`); lane settings come
from a sibling ``track.yaml`` whose ``polyline`` names that CSV (other sibling files are
ignored), and keyword arguments override them.

Every problem raises :class:`~hgs_runtime.course.CourseError` (a ``ConfigError``) whose message names
the file, the key path (``segments[3].radius_m``, ``line 7, column y_m``) and what was
expected, e.g. ``study1.yaml: segments[3].radius_m: expected a positive number, got -5``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..core.conventions import deg_to_rad, kmh_to_mps
from ..course.geometry import Arc, Clothoid, Course, Straight
from ..course.validation import CourseError, integer_words
from .course_csv import read_polyline_csv
from .yamlfile import Reader, read_yaml

_TOP_KEYS = (
    "name", "description", "lane_width_m", "lanes", "ego_lane", "shoulder_left_m", "shoulder_right_m",
    "speed_kmh", "max_offset_m", "start", "segments", "polyline", "curvature_window_m",
    "straight_min_radius_m", "min_section_m", "parts",
)
_POLY_KEYS = ("curvature_window_m", "straight_min_radius_m", "min_section_m")
_SEG_KEYS = {
    "straight": ("type", "length_m", "note"),
    "arc": ("type", "length_m", "angle_deg", "radius_m", "turn", "note"),
    "clothoid": ("type", "length_m", "radius_end_m", "straight_end", "turn", "note"),
}
_POSITIVE: dict[str, Any] = {"lo": 0.0, "lo_open": True}
_NONNEGATIVE: dict[str, Any] = {"lo": 0.0}


def load_course(path: str | Path, **overrides: Any) -> Course:
    """Load a course from a ``.yaml``/``.yml`` file or a ``.csv`` polyline.

    ``overrides`` are :class:`Course` keyword arguments in SI (``lane_width``,
    ``lanes``, ``ego_lane``, ``name``, ``speed`` m/s, ``max_offset``, ...); they take
    precedence over the file.  Raises :class:`CourseError` for every problem.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return _course_from_yaml(p, overrides)
    if suffix == ".csv":
        if not p.is_file():
            raise CourseError(p, "", problem="file not found")
        sibling = _sibling_yaml(p)
        if sibling is not None:
            return _course_from_yaml(sibling, overrides)
        x, y = read_polyline_csv(p)
        return Course.from_polyline(x, y, **{"name": p.stem, "source": str(p), **overrides})
    if not p.exists():
        raise CourseError(p, "", problem="file not found")
    raise CourseError(p, "", "a .yaml, .yml or .csv file", p.suffix or "no suffix")


def _sibling_yaml(csv_path: Path) -> Path | None:
    """``track.yaml`` (or ``.yml``) beside ``track.csv`` when its ``polyline`` names that CSV;
    an unreadable sibling is ignored (it may belong to something else)."""
    for sib in (csv_path.with_suffix(".yaml"), csv_path.with_suffix(".yml")):
        if not sib.is_file():
            continue
        try:
            data = read_yaml(sib, CourseError)
        except CourseError:
            continue
        ref = data.get("polyline") if isinstance(data, dict) else None
        if isinstance(ref, str) and (sib.parent / ref).resolve() == csv_path.resolve():
            return sib
    return None


def _course_from_yaml(path: Path, overrides: dict) -> Course:
    r = Reader.from_file(path, CourseError)
    r.only(_TOP_KEYS)
    kw = _layout(r, path.stem)
    if r.has("segments") == r.has("polyline"):
        raise CourseError(path, "", "exactly one of the keys segments or polyline")
    try:
        if r.has("polyline"):
            x, y, poly = _polyline(r, path)
            return Course.from_polyline(x, y, **{**kw, **poly, **overrides})
        segments, start = _segments(r)
        return Course(segments, **{**kw, "start": start, **overrides})
    except CourseError as e:
        raise _rename_part_errors(e) from None


def _layout(r: Reader, stem: str) -> dict[str, Any]:
    """The Course keywords every course file has: name, lanes, shoulders, speed, parts."""
    lanes = r.take_int("lanes", lo=1, expected=integer_words(1), default=1)
    kw: dict[str, Any] = {
        "source": r.file,
        "name": r.take_str("name", default=stem),
        "description": r.take_str("description", default=""),
        "lane_width": r.take_float("lane_width_m", **_POSITIVE),
        "lanes": lanes,
        "ego_lane": r.take_int("ego_lane", lo=1, hi=lanes, expected=integer_words(1, lanes), default=1),
        "shoulder_left": r.take_float("shoulder_left_m", **_NONNEGATIVE, default=0.0),
        "shoulder_right": r.take_float("shoulder_right_m", **_NONNEGATIVE, default=0.0),
        "parts": [(p.take_str("name"), p.take_float("start_m", **_NONNEGATIVE)) for p in _part_readers(r)],
    }
    if r.has("speed_kmh"):
        kw["speed"] = kmh_to_mps(r.take_float("speed_kmh", **_POSITIVE))
    if r.has("max_offset_m"):
        kw["max_offset"] = r.take_float("max_offset_m", **_POSITIVE, allow_inf=True)
    return kw


def _part_readers(r: Reader) -> list[Reader]:
    parts = r.items("parts", default=[])
    for p in parts:
        p.only(("name", "start_m"))
    return parts


def _rename_part_errors(e: CourseError) -> CourseError:
    # Course reports part keys as parts[i].start; the file spells them start_m.
    if e.key.startswith("parts[") and e.key.endswith(".start"):
        return e.restated(key=e.key + "_m")
    return e


def _polyline(r: Reader, path: Path) -> tuple[list[float], list[float], dict[str, Any]]:
    """The points of the CSV the file names and the polyline keywords of Course.from_polyline."""
    if r.has("start"):
        raise r.fail("start", problem="not allowed with polyline (the CSV gives absolute points)")
    csv_name = r.take_str("polyline")
    csv_path = Path(csv_name) if Path(csv_name).is_absolute() else path.parent / csv_name
    kw: dict[str, Any] = {}
    if r.has("curvature_window_m"):
        kw["curvature_window"] = r.take_float("curvature_window_m", **_POSITIVE)
    if r.has("straight_min_radius_m"):
        kw["straight_min_radius"] = r.take_float("straight_min_radius_m", **_POSITIVE, allow_inf=True)
    if r.has("min_section_m"):
        kw["min_section"] = r.take_float("min_section_m", **_NONNEGATIVE)
    x, y = read_polyline_csv(csv_path)
    return x, y, kw


def _segments(r: Reader) -> tuple[list[Straight | Arc | Clothoid], tuple[float, float, float]]:
    """The segments of the file and its start pose (x m, y m, heading rad)."""
    for k in _POLY_KEYS:
        if r.has(k):
            raise r.fail(k, problem="only allowed with polyline")
    segments = [_segment(s) for s in r.items("segments", non_empty=True)]
    start = r.section("start", default=None)
    if start is None:
        return segments, (0.0, 0.0, 0.0)
    start.only(("x_m", "y_m", "heading_deg"))
    return segments, (start.take_float("x_m", default=0.0), start.take_float("y_m", default=0.0),
                      deg_to_rad(start.take_float("heading_deg", default=0.0)))


def _segment(s: Reader) -> Straight | Arc | Clothoid:
    typ = s.take_choice("type", tuple(_SEG_KEYS))
    s.only(_SEG_KEYS[typ])
    if s.has("note"):
        s.take_str("note")
    if typ == "straight":
        return Straight(s.take_float("length_m", **_POSITIVE))
    if typ == "arc":
        return _arc(s)
    return _clothoid(s)


def _turn(s: Reader) -> float:
    return 1.0 if s.take_choice("turn", ("left", "right")) == "left" else -1.0


def _arc(s: Reader) -> Arc:
    radius = s.take_float("radius_m", **_POSITIVE)
    sign = _turn(s)
    if s.has("length_m") == s.has("angle_deg"):
        raise s.fail("", "exactly one of length_m or angle_deg")
    if s.has("length_m"):
        length = s.take_float("length_m", **_POSITIVE)
    else:
        length = radius * deg_to_rad(s.take_float("angle_deg", **_POSITIVE))
    return Arc(length, sign / radius)


def _clothoid(s: Reader) -> Clothoid:
    length = s.take_float("length_m", **_POSITIVE)
    if s.has("radius_end_m") == s.has("straight_end"):
        raise s.fail("", "exactly one of radius_end_m or straight_end")
    if s.has("straight_end"):
        if s.take("straight_end", "true") is not True:
            raise s.fail("straight_end", "true", s.take("straight_end", "true"))
        radius = math.inf
    else:
        radius = s.take_float("radius_end_m", **_POSITIVE, allow_inf=True)
    if math.isinf(radius):
        if s.has("turn"):
            raise s.fail("turn", problem="not allowed when the clothoid ends straight")
        return Clothoid(length, 0.0)
    return Clothoid(length, _turn(s) / radius)
