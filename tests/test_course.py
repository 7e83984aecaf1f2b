"""Tests of hgs_runtime.course: geometry, projection, statuses, files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hgs_runtime.core.conventions import DEG, KMH, wrap_angle
from hgs_runtime.course import (
    Arc,
    Clothoid,
    Course,
    CourseError,
    CourseStatus,
    Projection,
    Straight,
)
from hgs_runtime.configuration.course_file import load_course
from hgs_runtime._accel import pure_python_only

COURSES = Path(__file__).resolve().parents[1] / "config" / "courses"


def point_at(course: Course, s: float, offset: float) -> tuple[float, float]:
    x, y, h, _ = course.pose_at(s)
    return x - offset * math.sin(h), y + offset * math.cos(h)


def reconstruct(course: Course, pr: Projection) -> tuple[float, float]:
    x, y, h, _ = course.pose_at(pr.station, extrapolate=True)
    return x - pr.offset * math.sin(h), y + pr.offset * math.cos(h)


def numeric_pose(k_of_s, length: float, start=(0.0, 0.0, 0.0), n: int = 200_000):
    """Independent reference: integrate heading and position with the trapezoid rule."""
    s = np.linspace(0.0, length, n + 1)
    k = k_of_s(s)
    ds = s[1] - s[0]
    h = start[2] + np.concatenate(([0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * ds)))
    c, sn = np.cos(h), np.sin(h)
    x = start[0] + np.concatenate(([0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * ds)))
    y = start[1] + np.concatenate(([0.0], np.cumsum(0.5 * (sn[1:] + sn[:-1]) * ds)))
    return s, x, y, h


# ---------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------


def test_straight_pose_and_projection():
    h0 = 30 * DEG
    c = Course([Straight(100.0)], start=(10.0, 5.0, h0))
    assert c.length == 100.0
    x, y, h, k = c.pose_at(40.0)
    assert (x, y) == pytest.approx((10 + 40 * math.cos(h0), 5 + 40 * math.sin(h0)), abs=1e-12)
    assert h == pytest.approx(h0) and k == 0.0
    px, py = point_at(c, 40.0, -2.5)
    pr = c.project(px, py)
    assert isinstance(pr, Projection)
    assert pr.station == pytest.approx(40.0, abs=1e-9)
    assert pr.offset == pytest.approx(-2.5, abs=1e-9)
    assert pr.heading == pytest.approx(h0) and pr.curvature == 0.0
    assert pr.status is CourseStatus.ON_COURSE
    # clamping of pose_at
    assert c.pose_at(-5.0)[:2] == pytest.approx((10.0, 5.0))
    assert c.pose_at(1e6)[:2] == pytest.approx(c.pose_at(100.0)[:2])


@pytest.mark.parametrize("turn", [1.0, -1.0])
def test_arc_pose_on_circle_equation(turn):
    R = 50.0
    c = Course([Arc(200.0, turn / R)])  # ~229 deg: split into pieces internally
    for s in np.linspace(0.0, 200.0, 41):
        x, y, h, k = c.pose_at(float(s))
        # centre at (0, turn*R); the point lies on the circle at angle s/R
        assert math.hypot(x, y - turn * R) == pytest.approx(R, abs=1e-9)
        assert x == pytest.approx(R * math.sin(s / R), abs=1e-9)
        assert y == pytest.approx(turn * (R - R * math.cos(s / R)), abs=1e-9)
        assert h == pytest.approx(wrap_angle(turn * s / R), abs=1e-12)
        assert k == pytest.approx(turn / R)


@pytest.mark.parametrize("turn", [1.0, -1.0])
def test_arc_projection_of_known_points(turn):
    R = 80.0
    c = Course([Straight(20.0), Arc(150.0, turn / R), Straight(20.0)])
    cy = turn * R  # circle centre (20, cy)
    for theta in np.linspace(0.05, 150.0 / R - 0.05, 12):
        for d in (-3.0, 0.0, 1.7, 10.0):  # d: offset, + left
            # a point at distance R - turn*d from the centre, angle theta along the arc
            r = R - turn * d
            px = 20.0 + r * math.sin(theta)
            py = cy - turn * r * math.cos(theta)
            pr = c.project(px, py)
            assert pr.station == pytest.approx(20.0 + R * theta, abs=1e-9)
            assert pr.offset == pytest.approx(d, abs=1e-9)
            assert pr.curvature == pytest.approx(turn / R)
            assert pr.heading == pytest.approx(turn * theta, abs=1e-12)
            assert pr.status is CourseStatus.ON_COURSE


def test_clothoid_curvature_linear_and_heading_integral():
    L, k1 = 80.0, 1.0 / 100.0
    c = Course([Straight(10.0), Clothoid(L, k1), Clothoid(40.0, -1.0 / 150.0)])
    for s in np.linspace(0.0, L, 17):
        _, _, h, k = c.pose_at(10.0 + float(s))
        assert k == pytest.approx(k1 * s / L, abs=1e-15)
        assert h == pytest.approx(0.5 * k1 * s * s / L, abs=1e-12)
    # second clothoid starts from the first one's end curvature
    _, _, h_end1, _ = c.pose_at(10.0 + L)
    for s in np.linspace(0.0, 40.0, 9):
        rate = (-1.0 / 150.0 - k1) / 40.0
        _, _, h, k = c.pose_at(10.0 + L + float(s))
        assert k == pytest.approx(k1 + rate * s, abs=1e-15)
        assert h == pytest.approx(h_end1 + k1 * s + 0.5 * rate * s * s, abs=1e-12)
    assert [sec.kind for sec in c.sections()] == ["straight", "transition", "transition"]


def test_clothoid_pair_end_pose_against_numeric_integration():
    h0 = 20 * DEG
    k1, k2 = 1.0 / 60.0, -1.0 / 90.0
    segs = [Clothoid(70.0, k1), Arc(40.0, k1), Clothoid(110.0, k2), Clothoid(60.0, 0.0)]
    c = Course(segs, start=(3.0, -4.0, h0))

    def k_of_s(s):
        return np.piecewise(
            s,
            [s < 70, (s >= 70) & (s < 110), (s >= 110) & (s < 220), s >= 220],
            [lambda s: k1 * s / 70, k1, lambda s: k1 + (k2 - k1) * (s - 110) / 110, lambda s: k2 * (1 - (s - 220) / 60)],
        )

    s, x, y, h = numeric_pose(k_of_s, c.length, start=(3.0, -4.0, h0))
    for i in np.linspace(0, len(s) - 1, 57).astype(int):
        pose = c.pose_at(float(s[i]))
        assert math.hypot(pose.x - x[i], pose.y - y[i]) < 1e-6  # spec: 1 mm
        assert wrap_angle(pose.heading - h[i]) == pytest.approx(0.0, abs=1e-7)
    end = c.pose_at(c.length)
    assert math.hypot(end.x - x[-1], end.y - y[-1]) < 1e-6
    assert end.curvature == pytest.approx(0.0, abs=1e-15)


def test_clothoid_projection_inverts_pose():
    c = Course([Straight(5.0), Clothoid(120.0, 1.0 / 40.0), Clothoid(120.0, 0.0)])
    for s in np.linspace(0.5, c.length - 0.5, 40):
        for d in (-4.0, 0.3, 6.0):
            px, py = point_at(c, float(s), d)
            for hint in (None, float(s) - 2.0):
                pr = c.project(px, py, hint=hint)
                assert pr.station == pytest.approx(s, abs=1e-8)
                assert pr.offset == pytest.approx(d, abs=1e-8)


def test_polyline_of_sampled_circle():
    R, ds = 100.0, 1.0
    th = np.arange(0.0, 1.5 * math.pi, ds / R)
    c = Course.from_polyline(R * np.sin(th), R - R * np.cos(th))  # left turn from the origin
    length = c.length
    assert length == pytest.approx(R * th[-1], rel=1e-5)  # chord length vs arc length
    for theta in np.linspace(0.02, th[-1] - 0.02, 25):
        x, y, h, k = c.pose_at(R * theta)
        assert h == pytest.approx(wrap_angle(theta), abs=2e-4)
        assert k == pytest.approx(1.0 / R, rel=1e-3)
        for d in (-2.0, 0.0, 1.5):
            r = R - d
            pr = c.project(r * math.sin(theta), R - r * math.cos(theta))
            assert pr.station == pytest.approx(R * theta, abs=5e-3)
            assert pr.offset == pytest.approx(d, abs=2e-3)
            assert pr.heading == pytest.approx(wrap_angle(theta), abs=2e-4)
            assert pr.curvature == pytest.approx(1.0 / R, rel=1e-3)
            assert reconstruct(c, pr) == pytest.approx((r * math.sin(theta), R - r * math.cos(theta)), abs=1e-9)
    # the end vertices have correct tangents too (circle property)
    assert c.pose_at(0.0).heading == pytest.approx(0.0, abs=1e-6)
    assert [s.kind for s in c.sections()] == ["curve"]


def test_polyline_sections_by_curvature():
    ref = Course([Straight(300.0), Clothoid(60.0, -1.0 / 150.0), Arc(200.0, -1.0 / 150.0), Clothoid(60.0, 0.0), Straight(300.0)])
    s, x, y, _ = ref.sample(1.0)
    c = Course.from_polyline(x, y)
    kinds = [sec.kind for sec in c.sections()]
    assert kinds == ["straight", "transition", "curve", "transition", "straight"]
    secs = c.sections()
    assert secs[0].end_s == pytest.approx(300.0 + 60.0 * 150 / 2000, abs=3.0)  # |k| reaches 1/2000 m^-1
    assert secs[2].curvature == pytest.approx(-1.0 / 150.0, rel=1e-3)
    assert secs[2].start_s == pytest.approx(354.0, abs=4.0)  # 90 % of the plateau curvature
    assert secs[-1].end_s == pytest.approx(c.length)
    # hinted projections agree with the analytic course
    hint = None
    for sv in np.arange(0.0, ref.length, 3.7):
        px, py = point_at(ref, float(sv), 1.2)
        pr = c.project(px, py, hint)
        assert pr.station == pytest.approx(sv, abs=0.02)
        assert pr.offset == pytest.approx(1.2, abs=2e-3)
        hint = pr.station


def test_sign_conventions():
    left = Course([Straight(10.0), Arc(50.0, 1.0 / 100.0)], lanes=3, ego_lane=2, lane_width=3.0)
    right = Course([Straight(10.0), Arc(50.0, -1.0 / 100.0)])
    # left bend: positive curvature and increasing heading; right bend: the opposite
    hl = [left.pose_at(s).heading for s in (10.0, 30.0, 60.0)]
    hr = [right.pose_at(s).heading for s in (10.0, 30.0, 60.0)]
    assert left.pose_at(30.0).curvature > 0 and hl[0] < hl[1] < hl[2]
    assert right.pose_at(30.0).curvature < 0 and hr[0] > hr[1] > hr[2]
    # heading is CCW from +x: along a straight started at 90 deg the course runs to +y
    north = Course([Straight(10.0)], start=(0.0, 0.0, 90 * DEG))
    assert north.pose_at(10.0)[:2] == pytest.approx((0.0, 10.0), abs=1e-12)
    # a point to the LEFT (the +y side when driving along +x) has a positive offset
    assert left.project(5.0, 1.0).offset == pytest.approx(1.0)
    assert left.project(5.0, -1.0).offset == pytest.approx(-1.0)
    assert north.project(-2.0, 5.0).offset == pytest.approx(2.0)  # -x is left when heading north
    # in both bends, the inside of a left bend is to the left
    assert left.project(*point_at(left, 40.0, 0.5)).offset == pytest.approx(0.5)
    assert right.project(*point_at(right, 40.0, 0.5)).offset == pytest.approx(0.5)
    b = left.boundary_offsets()
    assert b.lane_left == pytest.approx(1.5) and b.lane_right == pytest.approx(-1.5)
    assert b.road_left == pytest.approx(4.5) and b.road_right == pytest.approx(-4.5)
    assert left.lane_lines() == pytest.approx([4.5, 1.5, -1.5, -4.5])
    assert [left.lane_at(o) for o in (5.0, 3.0, 0.0, -3.0, -5.0)] == [0, 1, 2, 3, 4]
    assert left.lane_center_offset(3) == pytest.approx(-3.0)


def test_boundaries_of_left_ego_lane_with_shoulders():
    c = Course([Straight(10.0)], lanes=2, ego_lane=1, lane_width=3.15, shoulder_left=0.6, shoulder_right=0.6)
    b = c.boundary_offsets()
    assert b == pytest.approx((1.575, -1.575, 1.575, -4.725, 2.175, -5.325))


def test_sample_for_plots():
    c = Course([Straight(10.0), Arc(400.0, 1.0 / 50.0)])  # > 2 turns: unwrapped heading grows
    s, x, y, h = c.sample(0.7)
    assert s[0] == 0.0 and s[-1] == pytest.approx(c.length)
    assert len(s) == len(x) == len(y) == len(h)
    assert np.all(np.diff(h) >= 0.0) and h[-1] == pytest.approx(400.0 / 50.0)
    assert (x[-1], y[-1]) == pytest.approx(c.pose_at(c.length)[:2])


# ---------------------------------------------------------------------------
# Hinted (O(1)) search
# ---------------------------------------------------------------------------


def driven_points(course: Course, step: float):
    """A weaving trajectory that also changes lane once (offsets up to -4 m)."""
    for s in np.arange(-5.0, course.length + 5.0, step):
        off = 1.2 * math.sin(s / 37.0) + (-3.5 if 0.4 * course.length < s < 0.45 * course.length else 0.0)
        sc = min(max(s, 0.0), course.length)
        x, y, h, _ = course.pose_at(sc)
        d = s - sc
        yield x + d * math.cos(h) - off * math.sin(h), y + d * math.sin(h) + off * math.cos(h)


class _CountingPiece:
    """Proxy around an internal piece that counts how often it is evaluated."""

    def __init__(self, piece, counter):
        self._p, self._c = piece, counter
        self.s0, self.length = piece.s0, piece.length

    def local(self, x, y):
        self._c[0] += 1
        return self._p.local(x, y)

    def frame(self, t):
        self._c[0] += 1
        return self._p.frame(t)


def _segment_course_with_clothoids() -> Course:
    segs = []
    for i, R in enumerate((120.0, 90.0, 200.0, 60.0)):
        sgn = 1.0 if i % 2 == 0 else -1.0
        segs += [Straight(80.0), Clothoid(40.0, sgn / R), Arc(100.0, sgn / R), Clothoid(40.0, 0.0)]
    return Course(segs + [Straight(50.0)], lanes=2)


@pure_python_only
@pytest.mark.parametrize("kind", ["segments", "study2", "polyline"])
def test_hinted_search_matches_global_along_trajectory(kind, monkeypatch):
    if kind == "segments":
        c = _segment_course_with_clothoids()
    elif kind == "study2":
        c = load_course(COURSES / "study2.yaml")
    else:
        ref = _segment_course_with_clothoids()
        _, x, y, _ = ref.sample(1.0)
        c = Course.from_polyline(x, y)
    points = list(driven_points(c, 60 * KMH / 120.0))  # one point per 120 Hz cycle at 60 km/h
    globals_ = {i: c.project(*points[i]) for i in range(0, len(points), 23)}

    counter = [0]
    monkeypatch.setattr(c, "_pieces", [_CountingPiece(p, counter) for p in c._pieces])

    def no_global(*_a):
        raise AssertionError("hinted search fell back to the global search")

    monkeypatch.setattr(c, "_global", no_global)
    hint = globals_[0].station
    worst = 0
    for i, (px, py) in enumerate(points):
        counter[0] = 0
        pr = c.project(px, py, hint=hint)
        worst = max(worst, counter[0])
        hint = pr.station
        if i in globals_:
            g = globals_[i]
            assert pr.status == g.status
            assert pr.station == pytest.approx(g.station, abs=1e-9)
            assert pr.offset == pytest.approx(g.offset, abs=1e-9)
            assert pr.heading == pytest.approx(g.heading, abs=1e-9)
            assert pr.curvature == pytest.approx(g.curvature, abs=1e-12)
    assert worst <= 3  # at most three pieces looked at per control cycle


def test_stale_hint_still_correct():
    c = load_course(COURSES / "study2.yaml")
    px, py = point_at(c, 3000.0, 0.8)
    for hint in (0.0, 1500.0, -50.0, 1e9):
        pr = c.project(px, py, hint=hint)
        assert pr.station == pytest.approx(3000.0, abs=1e-9)
        assert pr.offset == pytest.approx(0.8, abs=1e-9)


# ---------------------------------------------------------------------------
# Statuses off the course
# ---------------------------------------------------------------------------


def test_before_start_past_end_and_far():
    c = Course([Straight(100.0), Arc(100.0, 1.0 / 100.0)], start=(0.0, 0.0, 0.0), max_offset=20.0)
    pr = c.project(-7.0, 1.5)
    assert pr.status is CourseStatus.BEFORE_START
    assert pr.station == pytest.approx(-7.0) and pr.offset == pytest.approx(1.5)
    assert pr.heading == 0.0 and pr.curvature == 0.0
    ex, ey, eh, _ = c.pose_at(c.length)
    # 12 m beyond the end along the end tangent, 2 m to its right
    px = ex + 12 * math.cos(eh) + 2 * math.sin(eh)
    py = ey + 12 * math.sin(eh) - 2 * math.cos(eh)
    for hint in (None, c.length - 1.0, c.length + 11.0):
        pr = c.project(px, py, hint=hint)
        assert pr.status is CourseStatus.PAST_END
        assert pr.station == pytest.approx(c.length + 12.0)
        assert pr.offset == pytest.approx(-2.0)
        assert pr.heading == pytest.approx(eh)
        assert reconstruct(c, pr) == pytest.approx((px, py), abs=1e-9)
    far = c.project(50.0, -30.0, hint=50.0)
    assert far.status is CourseStatus.FAR and far.station == pytest.approx(50.0) and far.offset == pytest.approx(-30.0)
    assert c.project(-100.0, 40.0).status is CourseStatus.FAR  # FAR wins over BEFORE_START
    # nothing raises, even very far away or with a hint far off the course
    for p in ((1e9, -1e9), (0.0, 100.0), (100.0, 100.0)):  # (100, 100) is the arc centre
        pr = c.project(*p)
        assert pr.status in CourseStatus and math.isfinite(pr.station) and math.isfinite(pr.offset)
        pr = c.project(*p, hint=-1e6)
        assert math.isfinite(pr.station)


def test_nan_input_is_a_status_not_an_exception():
    c = Course([Clothoid(50.0, 0.01), Straight(10.0)])
    pr = c.project(math.nan, 1.0, hint=10.0)
    assert pr.status is CourseStatus.FAR and math.isnan(pr.station)
    assert c.project(1.0, 0.0, hint=math.nan).status is CourseStatus.ON_COURSE
    assert all(math.isnan(v) for v in c.pose_at(math.nan))


def test_default_max_offset_is_50_m():
    c = Course([Straight(100.0)])
    assert c.project(50.0, 49.9).status is CourseStatus.ON_COURSE
    assert c.project(50.0, -50.1).status is CourseStatus.FAR


# ---------------------------------------------------------------------------
# Property test: project() inverts pose_at() + offset * normal
# ---------------------------------------------------------------------------

segment_st = st.one_of(
    st.builds(Straight, st.floats(5.0, 150.0)),
    st.builds(Arc, st.floats(5.0, 150.0), st.sampled_from([1, -1]).flatmap(lambda g: st.floats(1 / 400, 1 / 30).map(lambda k: g * k))),
    st.builds(Clothoid, st.floats(5.0, 150.0), st.one_of(st.just(0.0), st.floats(-1 / 30, 1 / 30))),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    segs=st.lists(segment_st, min_size=1, max_size=6),
    start=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-math.pi, math.pi)),
    frac=st.floats(0.0, 1.0),
    off=st.floats(-10.0, 10.0),
)
def test_property_projection_reconstructs_point(segs, start, frac, off):
    c = Course(segs, start=start)
    s = frac * c.length
    px, py = point_at(c, s, off)  # |off| <= 10 m < 30 m = smallest radius: locally unique
    hinted = c.project(px, py, hint=s)
    assert hinted.status is CourseStatus.ON_COURSE
    assert hinted.station == pytest.approx(s, abs=1e-6)
    assert hinted.offset == pytest.approx(off, abs=1e-6)
    assert reconstruct(c, hinted) == pytest.approx((px, py), abs=1e-6)
    # the global search may pick another stretch where the course loops back near
    # itself, but whatever it returns must be an exact foot point
    g = c.project(px, py)
    assert abs(g.offset) <= abs(off) + 1e-9
    assert reconstruct(c, g) == pytest.approx((px, py), abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(segs=st.lists(segment_st, min_size=1, max_size=4), frac=st.floats(0.0, 1.0), off=st.floats(-10.0, 10.0))
def test_property_polyline_projection_reconstructs_point(segs, frac, off):
    ref = Course(segs)
    _, x, y, _ = ref.sample(1.5)
    c = Course.from_polyline(x, y)
    s = frac * c.length
    px, py = point_at(c, s, off)
    pr = c.project(px, py, hint=s)
    assert pr.station == pytest.approx(s, abs=1e-6)
    assert reconstruct(c, pr) == pytest.approx((px, py), abs=1e-6)


# ---------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------


def test_shipped_courses_load_with_stated_lengths():
    ch4 = load_course(COURSES / "chapter4.yaml")
    assert ch4.length == pytest.approx(1800.0)
    assert ch4.lane_width == 3.6 and ch4.speed == pytest.approx(60 * KMH)
    secs = ch4.sections()
    assert secs[0] == ("straight", 0.0, 1000.0, 0.0)
    assert secs[1].kind == "curve" and secs[1].curvature == pytest.approx(1 / 200)

    s1 = load_course(COURSES / "study1.yaml")
    assert s1.length == pytest.approx(11600.0)
    assert (s1.lanes, s1.ego_lane, s1.lane_width) == (2, 1, 3.6)
    assert s1.part("main") == ("main", 0.0, 10000.0)
    curves = [sec for sec in s1.sections() if sec.kind == "curve"]
    assert {round(1 / abs(sec.curvature)) for sec in curves} == {200, 300}
    assert all(sec.length == pytest.approx(314.0) for sec in curves)
    # the right lane (lane change target of the critical event) is lane 2
    assert s1.lane_at(s1.lane_center_offset(2)) == 2 and s1.lane_center_offset(2) < 0

    s2 = load_course(COURSES / "study2.yaml")
    assert s2.length == pytest.approx(3900.0, abs=50.0)
    assert (s2.lanes, s2.ego_lane, s2.lane_width) == (3, 2, 3.0)
    curves = [sec for sec in s2.sections() if sec.kind == "curve"]
    assert len(curves) == 12 and all(sec.length == pytest.approx(157.0) for sec in curves)
    assert sorted(round(1 / abs(sec.curvature)) for sec in curves) == [100] * 4 + [150] * 4 + [200] * 4
    assert all(a.curvature * b.curvature < 0 for a, b in zip(curves, curves[1:]))  # alternating turns
    straights = [sec.length for sec in s2.sections() if sec.kind == "straight"][1:]
    assert sorted(round(v) for v in straights) == [100] * 6 + [200] * 6

    s3 = load_course(COURSES / "study3.yaml")
    assert s3.length == pytest.approx(24000.0)
    assert (s3.lanes, s3.ego_lane, s3.lane_width, s3.speed) == (2, 1, 3.15, pytest.approx(40 * KMH))
    assert [p.name for p in s3.parts] == [f"part{i}" for i in range(1, 7)]
    p3, p5 = s3.part("part3"), s3.part("part5")
    assert p3.end_s - p3.start_s == pytest.approx(4000.0) and s3.part_at(17000.0) == p5
    assert all(sec.kind == "straight" for sec in s3.sections() if sec.start_s < p3.end_s and sec.end_s > p3.start_s)
    curves = [sec for sec in s3.sections() if sec.kind == "curve"]
    assert len(curves) == 20 and all(abs(sec.curvature) == pytest.approx(1 / 100) for sec in curves)
    for course in (ch4, s1, s2, s3):
        assert course.description.strip()


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = """\
name: t
lane_width_m: 3.5
lanes: 2
ego_lane: 1
segments:
  - {type: straight, length_m: 100}
  - {type: clothoid, length_m: 20, radius_end_m: 100, turn: right}
  - {type: arc, angle_deg: 45, radius_m: 100, turn: right}
  - {type: clothoid, length_m: 20, radius_end_m: .inf}
  - {type: clothoid, length_m: 20, radius_end_m: 80, turn: left}
  - {type: clothoid, length_m: 20, straight_end: true}
"""


def test_good_yaml_loads(tmp_path):
    c = load_course(write(tmp_path, "t.yaml", GOOD))
    assert c.length == pytest.approx(100 + 20 + 100 * math.pi / 4 + 60)
    assert c.lane_width == 3.5 and c.name == "t" and c.max_offset == 50.0
    assert [s.kind for s in c.sections()] == ["straight", "transition", "curve"] + ["transition"] * 3
    assert c.pose_at(130.0).curvature == pytest.approx(-0.01)
    assert c.pose_at(c.length).curvature == pytest.approx(0.0, abs=1e-15)
    # keyword arguments override the file
    assert load_course(tmp_path / "t.yaml", lanes=3, ego_lane=3).ego_lane == 3


BAD_YAML = [
    ("colour: red\n", "colour", "unknown key"),
    ("segments:\n  - {type: straight, length_m: 10, width_m: 3}\n", "segments[0].width_m", "unknown key"),
    ("segments:\n  - {type: straight, length_m: long}\n", "segments[0].length_m", "expected a positive number, got 'long'"),
    ("segments:\n  - {type: straight, length_m: 10}\n  - {type: arc, length_m: 10, radius_m: -5, turn: left}\n",
     "segments[1].radius_m", "expected a positive number, got -5"),
    ("segments:\n  - {type: arc, length_m: 10, radius_m: 50, turn: up}\n", "segments[0].turn", "expected 'left' or 'right'"),
    ("segments:\n  - {type: arc, length_m: 10, radius_m: 50}\n", "segments[0].turn", "missing required key"),
    ("segments:\n  - {type: spiral, length_m: 10}\n", "segments[0].type", "expected one of"),
    ("segments:\n  - {type: clothoid, length_m: 10, radius_end_m: .inf, turn: left}\n", "segments[0].turn", "not allowed"),
    ("segments:\n  - {type: clothoid, length_m: 10, straight_end: false}\n", "segments[0].straight_end", "expected true"),
    ("segments:\n  - {type: arc, length_m: 10, angle_deg: 5, radius_m: 50, turn: left}\n", "segments[0]", "exactly one of"),
    ("segments: []\n", "segments", "expected a non-empty list"),
    ("segments: {type: straight}\n", "segments", "expected a non-empty list"),
    ("lanes: 2.5\nsegments:\n  - {type: straight, length_m: 10}\n", "lanes", "expected an integer"),
    ("lanes: 2\nego_lane: 3\nsegments:\n  - {type: straight, length_m: 10}\n", "ego_lane", "expected an integer from 1 to 2"),
    ("start: {x_m: 0, heading: 5}\nsegments:\n  - {type: straight, length_m: 10}\n", "start.heading", "unknown key"),
    ("start: {heading_deg: east}\nsegments:\n  - {type: straight, length_m: 10}\n", "start.heading_deg", "expected a number"),
    ("speed_kmh: true\nsegments:\n  - {type: straight, length_m: 10}\n", "speed_kmh", "expected a positive number, got True"),
    ("segments:\n  - {type: straight, length_m: 10}\nparts:\n  - {name: a, start_m: 5}\n  - {name: b, start_m: 2}\n",
     "parts[1].start_m", "expected a start after"),
    ("segments:\n  - {type: straight, length_m: 10}\nparts:\n  - {name: a, start_m: 50}\n", "parts[0].start_m", "below the course length"),
    ("segments:\n  - {type: straight, length_m: 10}\npolyline: x.csv\n", None, "exactly one of the keys segments or polyline"),
    ("curvature_window_m: 3\nsegments:\n  - {type: straight, length_m: 10}\n", "curvature_window_m", "only allowed with polyline"),
    ("segments:\n  - {type: straight, length_m: 10}\nsegments:\n  - {type: straight, length_m: 20}\n", "line 4",
     "duplicate key 'segments'"),
]


@pytest.mark.parametrize("body,key,expected", BAD_YAML)
def test_bad_yaml_errors_name_file_key_and_expectation(tmp_path, body, key, expected):
    text = "lane_width_m: 3.6\n" + body
    p = write(tmp_path, "bad.yaml", text)
    with pytest.raises(CourseError) as ei:
        load_course(p)
    msg = str(ei.value)
    assert isinstance(ei.value, ValueError)
    assert str(p) in msg
    if key is not None:
        assert f": {key}: " in msg
    assert expected in msg


def test_missing_lane_width_and_bad_top_level(tmp_path):
    with pytest.raises(CourseError, match=r"bad\.yaml: lane_width_m: missing required key"):
        load_course(write(tmp_path, "bad.yaml", "segments:\n  - {type: straight, length_m: 10}\n"))
    with pytest.raises(CourseError, match="expected a mapping at the top level"):
        load_course(write(tmp_path, "list.yaml", "- 1\n- 2\n"))
    with pytest.raises(CourseError, match="invalid YAML"):
        load_course(write(tmp_path, "syntax.yaml", "a: [1, 2\n"))


def test_missing_files(tmp_path):
    for name in ("nope.yaml", "nope.csv", "nope.txt"):
        with pytest.raises(CourseError) as ei:
            load_course(tmp_path / name)
        assert str(tmp_path / name) in str(ei.value) and "not found" in str(ei.value)
    p = write(tmp_path, "poly.yaml", "lane_width_m: 3\npolyline: missing.csv\n")
    with pytest.raises(CourseError, match=r"missing\.csv: file not found"):
        load_course(p)


def circle_csv(R=60.0, n=120, extra_columns=False) -> str:
    th = np.linspace(0.0, math.pi, n)
    head = "t_s,x_m,y_m,z_m\n" if extra_columns else "x_m,y_m\n"
    rows = [
        (f"{i * 0.1:.1f},{R * math.sin(a):.9f},{R - R * math.cos(a):.9f},0\n" if extra_columns else f"{R * math.sin(a):.9f},{R - R * math.cos(a):.9f}\n")
        for i, a in enumerate(th)
    ]
    return head + "".join(rows)


def test_csv_polyline_with_sibling_yaml_and_kwargs(tmp_path):
    p = write(tmp_path, "track.csv", circle_csv(extra_columns=True))
    bare = load_course(p)  # no sibling: defaults
    assert bare.name == "track" and bare.lanes == 1 and bare.length == pytest.approx(60.0 * math.pi, rel=1e-4)
    assert load_course(p, lane_width=3.0, lanes=3, ego_lane=2).boundary_offsets().road_left == pytest.approx(4.5)
    write(tmp_path, "track.yaml", "name: sim export\nlane_width_m: 3.25\nlanes: 2\nego_lane: 2\nspeed_kmh: 50\npolyline: track.csv\n")
    for path in (p, tmp_path / "track.yaml"):
        c = load_course(path)
        assert (c.name, c.lane_width, c.lanes, c.ego_lane) == ("sim export", 3.25, 2, 2)
        assert c.speed == pytest.approx(50 * KMH)
        pr = c.project(*point_at(c, 40.0, -1.0))
        assert pr.station == pytest.approx(40.0, abs=1e-9) and pr.curvature == pytest.approx(1 / 60.0, rel=1e-3)
    assert load_course(p, ego_lane=1).ego_lane == 1


def test_csv_ignores_sibling_yaml_of_another_course(tmp_path):
    p = write(tmp_path, "track.csv", circle_csv())
    write(tmp_path, "track.yaml", "lane_width_m: 3.0\nlanes: 3\nsegments:\n  - {type: straight, length_m: 10}\n")
    c = load_course(p)
    assert c.lanes == 1 and c.length == pytest.approx(60.0 * math.pi, rel=1e-4)
    assert load_course(tmp_path / "track.yaml").length == pytest.approx(10.0)


BAD_CSV = [
    ("", None, "empty file"),
    ("x,y\n1,2\n3,4\n", "line 1 (header)", "expected columns x_m and y_m"),
    ("x_m,y_m\n0,0\n1,abc\n2,0\n", "line 3, column y_m", "expected a number, got 'abc'"),
    ("x_m,y_m\n0,0\n1\n", "line 3, column y_m", "missing value"),
    ("x_m,y_m\n0,0\nnan,1\n", "line 3, column x_m", "expected a finite number"),
    ("x_m,y_m\n0,0\n0,0\n", None, "expected at least 2 distinct points, got 1"),
]


@pytest.mark.parametrize("text,key,expected", BAD_CSV)
def test_bad_csv_errors(tmp_path, text, key, expected):
    p = write(tmp_path, "bad.csv", text)
    with pytest.raises(CourseError) as ei:
        load_course(p)
    msg = str(ei.value)
    assert str(p) in msg and expected in msg
    if key is not None:
        assert f": {key}: " in msg


def test_bad_arguments_in_python_api():
    with pytest.raises(CourseError, match=r"segments\[1\]\.length: expected a positive number, got -1"):
        Course([Straight(1.0), Straight(-1.0)])
    with pytest.raises(CourseError, match="ego_lane"):
        Course([Straight(1.0)], lanes=2, ego_lane=3)
    with pytest.raises(CourseError, match="non-zero curvature"):
        Course([Arc(10.0, 0.0)])
    with pytest.raises(CourseError, match="segments"):
        Course([])


# ---------------------------------------------------------------------------
# the one loader: numbers, duplicate and unknown keys, the wording
# ---------------------------------------------------------------------------


def test_course_error_is_a_config_error():
    """A course error is a ConfigError (one error hierarchy), so ``except ConfigError`` (the
    CLI's exit 2) catches it, and CourseError clauses keep working."""
    from hgs_runtime.configuration.settings import ConfigError

    with pytest.raises(ConfigError) as ei:
        load_course(COURSES / "nonexistent.yaml")
    assert isinstance(ei.value, CourseError)


def test_numbers_with_an_exponent_in_a_course_file(tmp_path):
    """``1e3`` and ``1.5e2`` are numbers in a course file (YAML 1.1 read them as strings:
    "expected a positive number, got '1e3'")."""
    p = write(tmp_path, "e.yaml", "lane_width_m: 3.5\nspeed_kmh: 6e1\nsegments:\n"
              "  - {type: straight, length_m: 1e3}\n  - {type: arc, length_m: 1.5e2, radius_m: 2e2, turn: left}\n")
    c = load_course(p)
    assert c.length == pytest.approx(1150.0) and c.speed == pytest.approx(60 * KMH)
    assert c.sections()[1].curvature == pytest.approx(1 / 200)


@pytest.mark.parametrize("body, message", [
    ("segments:\n  - {type: straight, length_m: .inf}\n",
     "segments[0].length_m: expected a finite positive number, got inf"),
    ("segments:\n  - {type: straight, length_m: .nan}\n",
     "segments[0].length_m: expected a finite positive number, got nan (not a number)"),
    ("max_offset_m: .nan\nsegments:\n  - {type: straight, length_m: 10}\n",
     "max_offset_m: expected a positive number or .inf, got nan (not a number)"),
    ("start: {heading_deg: nan}\nsegments:\n  - {type: straight, length_m: 10}\n",
     "start.heading_deg: expected a finite number (not NaN or infinite), got 'nan'"),
])
def test_nan_and_inf_in_a_course_file_are_refused_as_not_finite(tmp_path, body, message):
    """Where a finite number is expected NaN and infinity are refused saying "a finite number"
    (infinity stays allowed where it means something: ``max_offset_m``, a radius)."""
    p = write(tmp_path, "bad.yaml", "lane_width_m: 3.6\n" + body)
    with pytest.raises(CourseError) as ei:
        load_course(p)
    assert str(ei.value) == f"{p}: {message}"


def test_infinity_where_it_means_something(tmp_path):
    p = write(tmp_path, "inf.yaml", "lane_width_m: 3.6\nmax_offset_m: .inf\nsegments:\n"
              "  - {type: straight, length_m: 10}\n  - {type: clothoid, length_m: 10, radius_end_m: .inf}\n")
    c = load_course(p)
    assert c.max_offset == math.inf and c.pose_at(20.0).curvature == 0.0


def test_duplicate_key_wording_in_a_course_file(tmp_path):
    """A duplicate key names the file, its line and the full key path, also inside a segment
    (which was reported without the key path)."""
    p = write(tmp_path, "dup.yaml", "lane_width_m: 3.6\nsegments:\n  - type: straight\n    length_m: 10\n"
              "    length_m: 20\n")
    with pytest.raises(CourseError) as ei:
        load_course(p)
    assert str(ei.value) == (f"{p}: line 5: segments[0].length_m: expected each key once, got duplicate key "
                             "'length_m' (first on line 4)")


def test_unknown_key_wording_in_a_course_file(tmp_path):
    p = write(tmp_path, "unk.yaml", "lane_width_m: 3.6\nsegments:\n  - {type: straight, length_m: 10, width_m: 3}\n")
    with pytest.raises(CourseError) as ei:
        load_course(p)
    assert str(ei.value) == (f"{p}: segments[0].width_m: expected a known key (one of: type, length_m, note), "
                             "got an unknown key")


def test_missing_key_wording_in_a_course_file(tmp_path):
    p = write(tmp_path, "miss.yaml", "segments:\n  - {type: straight, length_m: 10}\n")
    with pytest.raises(CourseError) as ei:
        load_course(p)
    assert str(ei.value) == f"{p}: lane_width_m: missing required key (expected a positive number)"


def test_no_doubled_expected_in_course_errors(tmp_path):
    """No course message says "expected" twice in a row (a CourseError's text is its own
    wording, never put after another "expected")."""
    for body, _, _ in BAD_YAML:
        p = write(tmp_path, "bad.yaml", "lane_width_m: 3.6\n" + body)
        with pytest.raises(CourseError) as ei:
            load_course(p)
        msg = str(ei.value).removeprefix(str(p))
        assert "expected expected" not in msg and msg.count("expected") <= 1, msg


def test_nan_in_the_python_api_says_finite():
    with pytest.raises(CourseError, match=r"^segments\[0\]\.length: expected a finite positive number, got nan"):
        Course([Straight(math.nan)])
    with pytest.raises(CourseError, match=r"^lane_width: expected a finite positive number, got inf"):
        Course([Straight(1.0)], lane_width=math.inf)


def test_csv_numbers_follow_the_loader_rules(tmp_path):
    """A CSV cell is a number by the same rules as a YAML value (``1e2``, ``1_000``, ``.5``)."""
    p = write(tmp_path, "pts.csv", "x_m,y_m\n0,0\n1e2,.5\n1_000,0\n")
    c = load_course(p)
    assert c.length == pytest.approx(math.hypot(100.0, 0.5) + math.hypot(900.0, 0.5))


def test_course_package_modules_have_one_job_and_short_functions():
    """Every function of the course package is shorter than 80 lines; the hot modules are the
    compiled ones, the loader is not compiled."""
    import ast

    from hgs_runtime import _accel

    folder = Path(__file__).resolve().parents[1] / "hgs_runtime" / "course"
    for path in folder.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert node.end_lineno - node.lineno + 1 < 80, f"{path.name}: {node.name}"
    compiled = [m for m in _accel.COMPILED_MODULES if m.startswith("course")]
    assert sorted(compiled) == ["course.geometry", "course.locator", "course.pieces"]
    assert all(_accel.source_path(m).is_file() for m in compiled)
