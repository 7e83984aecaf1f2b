"""Driving-performance and shared-control metrics of a recorded (or simulated) trial.

Pure numpy, vectorised over the per-cycle arrays of a trial log.  Every quantity is SI
(m, rad, s, N·m) with the ISO 8855 signs of :mod:`hgs_runtime.core.conventions`: lateral
offset positive left of the lane centreline, yaw / steering / torque positive to the
left, curvature positive for a left-hand bend.  Angles in degrees appear only in the
defaults (``3 * DEG``).

The definitions follow the thesis the runtime is built on (sec. 3.1.3, 3.2.3, 3.3.3);
each function states the definition it implements and where the thesis left a choice
open, the choice made here.

Input arrays (keys of the ``arrays`` mapping of :func:`compute_metrics`)
-----------------------------------------------------------------------
``t``                time, s
``station``          distance along the lane centreline of the ego lane, m
``lateral_offset``   offset of the vehicle centre of gravity from the centreline, m (+ left)
``yaw``              vehicle yaw angle, rad
``path_heading``     heading of the centreline tangent at ``station``, rad
``speed``            vehicle speed, m/s
``wheel_angle``      **steering-wheel** angle φ, rad (+ left).  The 3° thresholds of the
                     thesis (SWRR gap, turning start) are steering-wheel angles
                     (sec. 3.1.2.2, 3.1.3.3, 3.2.3.2); pass φ, not the road-wheel angle δ.
``driver_torque``    driver input torque T_d, N·m
``guidance_torque``  haptic guidance torque T_h, N·m
``curvature``        curvature of the course centreline at ``station``, 1/m
optional: ``yaw_rate`` (rad/s; otherwise differentiated from ``yaw``) and ``sideslip``
(rad; added to ``yaw`` to get the movement direction when present).

A course is a list of sections ``(kind, start_s, end_s)`` with kind ``"straight"``,
``"curve"`` (constant-radius arc) or ``"transition"`` (curvature ramp between the two);
mappings with those keys or objects with those attributes are accepted too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from hgs_runtime.core.conventions import DEG, PI, TWO_PI

__all__ = [
    "SECTION_LABELS",
    "CourseSection",
    "CurveSections",
    "SectionSplit",
    "normalise_sections",
    "split_sections",
    "contiguous_runs",
    "sdlp",
    "male",
    "wrap_angles",
    "path_curvature_from_yaw",
    "time_to_lane_crossing",
    "tlc_low_fraction_mean",
    "count_steering_reversals",
    "steering_reversal_rate",
    "turning_start_station",
    "turning_starts",
    "mean_abs_driver_torque",
    "mean_torque_into_bend",
    "opposing_torque_share",
    "rms",
    "relative_change_percent",
    "compute_metrics",
    "METRIC_KEYS",
]

SECTION_LABELS = ("S1", "S2", "S3", "S4", "S5")
"""S1 straight before, S2 approaching, S3 along, S4 leaving, S5 straight after a curve."""

_KINDS = ("straight", "curve", "transition")

METRIC_KEYS = (
    "sdlp_straight_m",
    "male_m",
    "male_curve_m",
    "tlc_curve_low10_mean_s",
    "swrr_curve_per_min",
    "turn_start_approach_m",
    "turn_start_leave_m",
    "mean_driver_torque_curve_nm",
    "mean_driver_torque_into_bend_nm",
    "opposing_torque_share",
    "rms_guidance_torque_nm",
    "rms_driver_torque_nm",
    "n_curves",
    "n_straight_segments",
)
"""Keys of the dict returned by :func:`compute_metrics`, always all present."""

_NAN = float("nan")


# ---------------------------------------------------------------------------------------
# Course sections
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CourseSection:
    kind: str
    start_s: float
    end_s: float

    @property
    def mid_s(self) -> float:
        return 0.5 * (self.start_s + self.end_s)


def normalise_sections(sections: Iterable) -> list[CourseSection]:
    """Course sections as :class:`CourseSection`, sorted by start, adjacent straights merged.

    Accepts tuples ``(kind, start_s, end_s, ...)``, mappings with keys ``kind``,
    ``start_s``/``start`` and ``end_s``/``end``, or objects with those attributes.
    Two straights in a row have no junction between them and become one straight.
    """
    out: list[CourseSection] = []
    for item in sections:
        if isinstance(item, Mapping):
            kind = item["kind"]
            start = item.get("start_s", item.get("start"))
            end = item.get("end_s", item.get("end"))
        elif hasattr(item, "kind"):
            kind = item.kind
            start = getattr(item, "start_s", getattr(item, "start", None))
            end = getattr(item, "end_s", getattr(item, "end", None))
        else:
            kind, start, end = item[0], item[1], item[2]
        kind = str(kind).strip().lower()
        if kind not in _KINDS:
            raise ValueError(f"unknown section kind {kind!r}; expected one of {_KINDS}")
        start, end = float(start), float(end)
        if not end > start:
            raise ValueError(f"section {kind} must have end_s > start_s, got {start}..{end}")
        out.append(CourseSection(kind, start, end))
    out.sort(key=lambda s: s.start_s)
    merged: list[CourseSection] = []
    for sec in out:
        if merged and sec.kind == "straight" and merged[-1].kind == "straight":
            merged[-1] = CourseSection("straight", merged[-1].start_s, max(merged[-1].end_s, sec.end_s))
        else:
            merged.append(sec)
    return merged


@dataclass(frozen=True)
class CurveSections:
    """The five sections of one curve negotiation and its geometric turning points.

    Stations in metres.  ``entry_junction_s`` is where the road starts to bend (end of the
    straight before the curve, i.e. start of an entry transition if there is one);
    ``exit_junction_s`` is where the road is straight again.  ``arc_start_s`` /
    ``arc_end_s`` delimit the constant-curvature arc.  Without transitions the entry
    junction equals the arc start and the exit junction the arc end.
    ``direction`` is +1 for a left bend, -1 for a right bend, 0 when unknown.
    ``bounds`` maps each label S1..S5 to its station interval ``[lo, hi)`` (``None`` when
    the section does not exist, e.g. no straight before the curve) and ``masks`` to the
    boolean sample mask.
    """

    index: int
    direction: int
    entry_junction_s: float
    arc_start_s: float
    arc_end_s: float
    exit_junction_s: float
    bounds: dict[str, tuple[float, float] | None]
    masks: dict[str, np.ndarray] = field(repr=False)

    @property
    def leave_reference_s(self) -> float:
        """Geometric turning point when leaving: where the curvature starts to unwind."""
        return self.arc_end_s


@dataclass(frozen=True)
class SectionSplit:
    """Result of :func:`split_sections`.

    ``masks`` holds one boolean sample mask per label: ``"S1"`` … ``"S5"`` (union over all
    curves), ``"straight"`` (every straight with the junction margins removed, = S1 ∪ S5
    plus straights that touch no curve) and ``"curve"`` (= S3 of all curves).
    ``straight_segments`` holds one mask per straight of the course, ``curves`` one
    :class:`CurveSections` per curve, in course order.
    """

    margin_m: float
    sections: list[CourseSection]
    curves: list[CurveSections]
    straight_segments: list[np.ndarray] = field(repr=False)
    masks: dict[str, np.ndarray] = field(repr=False)

    def curve_segments(self, label: str = "S3") -> list[np.ndarray]:
        """Per-curve masks of one label (curves whose section is empty are left out)."""
        return [c.masks[label] for c in self.curves if c.masks[label].any()]

    def index_ranges(self, label: str) -> list[tuple[int, int]]:
        """Contiguous half-open index ranges ``(start, stop)`` of one label."""
        return contiguous_runs(self.masks[label])


def _interval_mask(station: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (station >= lo) & (station < hi)


def split_sections(
    station: np.ndarray,
    sections: Iterable,
    *,
    margin_m: float = 50.0,
    curvature: np.ndarray | None = None,
) -> SectionSplit:
    """Split a trial into the thesis's curve-negotiation sections S1…S5.

    Definition (thesis sec. 3.1.3.1, fig. 3.6/3.7): each curve negotiation is divided into
    S1 the straight before the curve, S2 approaching the curve, S3 along the curve, S4
    leaving the curve and S5 the straight after it.  "The driving course around the
    junction point refers to approaching the curve or leaving the curve" and "the data
    before and after the 50 m of the junction point were removed, leaving … S1 and S5 …
    and S3".  Hence, with margin M (``margin_m``, 50 m in the thesis):

    * S2 = [entry junction − M, arc start + M): the dropped data around the entry
      junction; if the course has an entry transition, the whole transition is part of S2
      (the thesis's courses join straight and arc directly, so the transition is treated
      as an extension of the junction point);
    * S3 = [arc start + M, arc end − M): the arc without its ends (empty for an arc
      shorter than 2M);
    * S4 = [arc end − M, exit junction + M), symmetric to S2;
    * S1 / S5 = the straight before / after, each with M removed at every end that meets
      a curve or transition (empty when the straight is shorter than 2M).

    Where a straight or arc is shorter than 2M the S2/S4 intervals are clipped at the
    midpoint of that section, so curves separated by a straight never share samples
    (between two directly joined curves the junction region is S4 of the first and S2
    of the second).  Samples
    are assigned by ``station`` alone, so any ordering of the samples works.
    ``curvature`` (1/m at each sample) gives each curve its direction (sign of the median
    curvature on the arc); without it the direction is 0 (unknown).
    """
    station = np.asarray(station, dtype=float)
    secs = normalise_sections(sections)
    m = float(margin_m)
    if m < 0.0:
        raise ValueError("margin_m must be >= 0")
    straight_bounds = _straight_interiors(secs, m)
    straight_masks = {k: _interval_mask(station, *b) if b else np.zeros(station.shape, bool)
                      for k, b in straight_bounds.items()}
    curves = [_curve_sections(i, secs, station, m, straight_bounds, curvature)
              for i, sec in enumerate(secs) if sec.kind == "curve"]
    all_masks = _combined_masks(station, curves, straight_masks)
    segments = [msk for _, msk in sorted(straight_masks.items()) if msk.any()]
    return SectionSplit(m, secs, curves, segments, all_masks)


def _straight_interiors(secs: list, m: float) -> dict[int, tuple[float, float] | None]:
    """Each straight (by index): its interval without M at every end that meets another
    section; None when nothing is left."""
    n_sec = len(secs)
    out: dict[int, tuple[float, float] | None] = {}
    for k, sec in enumerate(secs):
        if sec.kind != "straight":
            continue
        lo = sec.start_s + (m if k > 0 else 0.0)
        hi = sec.end_s - (m if k < n_sec - 1 else 0.0)
        out[k] = (lo, hi) if hi > lo else None
    return out


def _curve_sections(i: int, secs: list, station: np.ndarray, m: float,
                    straight_bounds: Mapping[int, tuple[float, float] | None],
                    curvature: np.ndarray | None) -> CurveSections:
    """S1…S5 of the curve ``secs[i]`` (with its transitions), as :func:`split_sections` defines them."""
    sec = secs[i]
    n_sec = len(secs)
    j = i
    while j - 1 >= 0 and secs[j - 1].kind == "transition":
        j -= 1
    k = i
    while k + 1 < n_sec and secs[k + 1].kind == "transition":
        k += 1
    entry = secs[j].start_s
    exit_ = secs[k].end_s
    a0, a1 = sec.start_s, sec.end_s
    prev_i = j - 1 if j - 1 >= 0 else None
    next_i = k + 1 if k + 1 < n_sec else None

    s2_lo = entry - m
    if prev_i is not None:
        s2_lo = max(s2_lo, secs[prev_i].mid_s if prev_i > 0 else secs[prev_i].start_s)
    else:
        s2_lo = max(s2_lo, entry)
    s2_hi = min(a0 + m, sec.mid_s)
    s4_lo = max(a1 - m, sec.mid_s)
    s4_hi = exit_ + m
    if next_i is not None:
        s4_hi = min(s4_hi, secs[next_i].mid_s if next_i < n_sec - 1 else secs[next_i].end_s)
    else:
        s4_hi = min(s4_hi, exit_)
    s3 = (a0 + m, a1 - m) if a1 - m > a0 + m else None

    bounds: dict[str, tuple[float, float] | None] = {
        "S1": straight_bounds.get(prev_i) if prev_i is not None else None,
        "S2": (s2_lo, s2_hi) if s2_hi > s2_lo else None,
        "S3": s3,
        "S4": (s4_lo, s4_hi) if s4_hi > s4_lo else None,
        "S5": straight_bounds.get(next_i) if next_i is not None else None,
    }
    empty = np.zeros(station.shape, dtype=bool)
    masks = {lab: (_interval_mask(station, *b) if b else empty.copy()) for lab, b in bounds.items()}
    direction = _curve_direction(station, curvature, a0, a1)
    return CurveSections(i, direction, entry, a0, a1, exit_, bounds, masks)


def _curve_direction(station: np.ndarray, curvature: np.ndarray | None, a0: float, a1: float) -> int:
    """The sign of the median curvature on the arc [a0, a1); 0 when unknown."""
    if curvature is None:
        return 0
    arc = _interval_mask(station, a0, a1)
    if not arc.any():
        return 0
    med = float(np.nanmedian(np.asarray(curvature, dtype=float)[arc]))
    return int(np.sign(med)) if math.isfinite(med) else 0


def _combined_masks(station: np.ndarray, curves: list[CurveSections],
                    straight_masks: Mapping[int, np.ndarray]) -> dict[str, np.ndarray]:
    """Per label the union over all curves, plus "straight" (all straights) and "curve" (S3)."""
    empty = np.zeros(station.shape, dtype=bool)
    all_masks: dict[str, np.ndarray] = {}
    for lab in SECTION_LABELS:
        acc = empty.copy()
        for c in curves:
            acc |= c.masks[lab]
        all_masks[lab] = acc
    straight_all = empty.copy()
    for msk in straight_masks.values():
        straight_all |= msk
    all_masks["straight"] = straight_all
    all_masks["curve"] = all_masks["S3"].copy()
    return all_masks


def contiguous_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges ``(start, stop)`` of the True runs of a boolean mask."""
    mask = np.asarray(mask, dtype=bool)
    if mask.size == 0:
        return []
    d = np.diff(mask.astype(np.int8), prepend=0, append=0)
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), stops.tolist()))


# ---------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------


def _segments(n: int, segments) -> list[np.ndarray]:
    """Normalise ``None`` / one mask / index array / list of masks to a list of masks."""
    if segments is None:
        return [np.ones(n, dtype=bool)]
    if isinstance(segments, np.ndarray):
        if segments.dtype == bool:
            return [segments]
        m = np.zeros(n, dtype=bool)
        m[segments] = True
        return [m]
    out = []
    for s in segments:
        s = np.asarray(s)
        if s.dtype != bool:
            m = np.zeros(n, dtype=bool)
            m[s] = True
            s = m
        out.append(s)
    return out


def _nanmean(values: Sequence[float]) -> float:
    vals = np.asarray([v for v in values if v is not None], dtype=float)
    vals = vals[~np.isnan(vals)]
    return float(vals.mean()) if vals.size else _NAN


def _sample_weights(t: np.ndarray | None, n: int) -> np.ndarray:
    """Time represented by each sample (forward difference, last one the median step)."""
    if t is None or n < 2:
        return np.ones(n)
    t = np.asarray(t, dtype=float)
    dt = np.diff(t)
    w = np.empty(n)
    w[:-1] = dt
    pos = dt[dt > 0]
    w[-1] = float(np.median(pos)) if pos.size else 0.0
    return np.clip(w, 0.0, None)


def wrap_angles(angle: np.ndarray) -> np.ndarray:
    """Vectorised :func:`hgs_runtime.core.conventions.wrap_angle`: wrap to (-pi, pi]."""
    a = np.asarray(angle, dtype=float)
    return PI - np.mod(PI - a, TWO_PI)


# ---------------------------------------------------------------------------------------
# Lane position
# ---------------------------------------------------------------------------------------


def sdlp(lateral_offset: np.ndarray, segments=None) -> float:
    """Standard deviation of lane position, m.

    Thesis eq. 3.2: SDLP = sqrt(1/(N−1) · Σ (x_i − μ)²), the sample standard deviation
    (N−1) of the lateral position x_i over the N samples of one part of the course.
    With a list of segment masks (one per straight), SDLP is computed per segment and
    the mean across segments returned — "the presented result was obtained by the mean
    value of the measured variable across all the straight lanes" (sec. 3.1.3.1).
    Segments with fewer than two samples are skipped; NaN when none is left.
    """
    y = np.asarray(lateral_offset, dtype=float)
    vals = []
    for m in _segments(y.size, segments):
        v = y[m]
        v = v[np.isfinite(v)]
        vals.append(float(np.std(v, ddof=1)) if v.size >= 2 else _NAN)
    return _nanmean(vals)


def male(lateral_offset: np.ndarray, segments=None) -> float:
    """Mean absolute lateral error to the lane centreline, m.

    MALE = mean |lateral_offset| (thesis sec. 3.3.3.2, "in relation to the centerline of
    the lane").  Per segment, then the mean across segments, as for :func:`sdlp`.
    NaN without samples.
    """
    y = np.asarray(lateral_offset, dtype=float)
    vals = []
    for m in _segments(y.size, segments):
        v = np.abs(y[m])
        v = v[np.isfinite(v)]
        vals.append(float(v.mean()) if v.size else _NAN)
    return _nanmean(vals)


# ---------------------------------------------------------------------------------------
# Time to lane crossing
# ---------------------------------------------------------------------------------------


def path_curvature_from_yaw(
    t: np.ndarray | None, yaw: np.ndarray, speed: np.ndarray, yaw_rate: np.ndarray | None = None,
    *, min_speed_mps: float = 0.5,
) -> np.ndarray:
    """Curvature of the vehicle path, 1/m: κ_v = r / v (+ for a leftward-turning path).

    ``r`` is ``yaw_rate`` when given, otherwise the time derivative of the unwrapped
    ``yaw`` (central differences).  Samples slower than ``min_speed_mps`` get κ_v = 0.
    """
    v = np.asarray(speed, dtype=float)
    if yaw_rate is None:
        t = np.asarray(t, dtype=float)
        psi = np.unwrap(np.asarray(yaw, dtype=float))
        if psi.size >= 2:
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.gradient(psi, t)
            r = np.where(np.isfinite(r), r, 0.0)
        else:
            r = np.zeros_like(psi)
    else:
        r = np.asarray(yaw_rate, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(np.abs(v) >= min_speed_mps, r / np.where(v == 0.0, 1.0, v), 0.0)
    return k


_K_SMALL = 1e-6  # 1/m; below it the second-order series of the arc is exact to < 1e-5 m


def _distance_to_offset(d0, phi0, k, target):
    """Smallest path length σ > 0 at which the offset reaches ``target`` (inf if never).

    Offset model in the local curvilinear frame: the path has constant curvature k
    relative to the road, so the relative heading is φ(σ) = φ0 + kσ and
    d(σ) = d0 + (cos φ0 − cos(φ0 + kσ)) / k  (→ d0 + σ·sin φ0 for k → 0).
    Requires d0 strictly on one side of ``target``; solved in closed form.
    """
    delta = target - d0
    sigma = np.full(np.shape(d0), np.inf)

    small = np.abs(k) < _K_SMALL
    # --- |k| tiny: d ≈ d0 + s·σ + a·σ², a = k·cos φ0 / 2 (error O(k² σ³)) -------------
    if np.any(small):
        s = np.sin(phi0[small])
        a = 0.5 * k[small] * np.cos(phi0[small])
        dl = delta[small]
        disc = s * s + 4.0 * a * dl
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            sq = np.sqrt(np.where(disc >= 0.0, disc, 0.0))
            q = -0.5 * (s + np.where(s >= 0.0, 1.0, -1.0) * sq)  # stable quadratic roots
            r1 = q / np.where(a != 0.0, a, np.nan)  # q/a
            r2 = -dl / np.where(q != 0.0, q, np.nan)  # (−Δ)/q
            lin = dl / np.where(s != 0.0, s, np.nan)
        r1 = np.where(np.isfinite(r1) & (r1 > 0.0), r1, np.inf)
        r2 = np.where(np.isfinite(r2) & (r2 > 0.0), r2, np.inf)
        lin = np.where(np.isfinite(lin) & (lin > 0.0), lin, np.inf)
        res = np.where(a == 0.0, lin, np.minimum(r1, r2))
        res = np.where((a != 0.0) & (disc < 0.0), np.inf, res)
        sigma[small] = res
    # --- general case: cos(θ) = c with θ = φ' + |k|σ, φ' = sign(k)·φ0 ----------------
    big = ~small
    if np.any(big):
        kb = k[big]
        c = np.cos(phi0[big]) - kb * delta[big]
        ph = np.sign(kb) * phi0[big]
        ka = np.abs(kb)
        ok = np.abs(c) <= 1.0
        th1 = np.arccos(np.clip(c, -1.0, 1.0))
        best = np.full(kb.shape, np.inf)
        for base in (th1, -th1):
            n = np.floor((ph - base) / TWO_PI) + 1.0
            theta = base + TWO_PI * n
            best = np.minimum(best, theta - ph)
        res = np.where(ok, best / ka, np.inf)
        sigma[big] = res
    return sigma


def time_to_lane_crossing(
    lateral_offset: np.ndarray,
    relative_heading: np.ndarray,
    speed: np.ndarray,
    path_curvature: np.ndarray,
    road_curvature: np.ndarray | float,
    left_boundary: np.ndarray | float,
    right_boundary: np.ndarray | float,
    *,
    boundary_margin_m: float = 0.1,
    horizon_s: float = 20.0,
    cap: bool = True,
    min_speed_mps: float = 0.5,
) -> np.ndarray:
    """Time to lane crossing per sample, s.

    Definition (thesis sec. 3.1.3.3, eq. 3.3): TLC = DLC / v, DLC the distance along the
    predicted path of the centre of gravity, assuming no further steering intervention,
    to the point where the path comes closer than ``boundary_margin_m`` (0.1 m in the
    thesis) to a lane boundary.  Hence the boundaries are moved 0.1 m towards the
    centreline and the first crossing of either shrunk boundary is sought.

    Predicted path: "no further steering" is taken as the current path curvature held
    constant (``path_curvature`` = yaw rate / speed, see :func:`path_curvature_from_yaw`)
    — the motion the vehicle actually has, needing no vehicle model, rather than a
    steady-state curvature from the wheel angle.  The lane follows the course, so the
    offset is predicted in a local curvilinear frame whose reference line has the
    constant curvature ``road_curvature`` of the current station: the relative heading
    grows as φ(σ) = φ0 + (κ_v − κ_road)·σ and the offset as
    d(σ) = d0 + (cos φ0 − cos φ(σ)) / (κ_v − κ_road), solved in closed form.  This is
    exact on a straight road and neglects terms of order κ_road·d on curves.

    ``lateral_offset`` d0 (m, + left), ``relative_heading`` φ0 = movement direction −
    centreline tangent heading (rad, + pointing left of the lane; use yaw + sideslip
    when the sideslip is known), ``speed`` v (m/s), boundaries as offsets from the
    centreline (m, left > right; scalars or per-sample arrays).

    A vehicle already within the margin of (or beyond) a boundary gets 0.  Crossings
    later than ``horizon_s`` (20 s), no crossing at all, and samples slower than
    ``min_speed_mps`` get ``horizon_s`` when ``cap`` is true, else ``inf``.
    NaN inputs give NaN.
    """
    d0 = np.asarray(lateral_offset, dtype=float)
    shape = d0.shape
    phi0 = np.broadcast_to(np.asarray(relative_heading, dtype=float), shape)
    v = np.broadcast_to(np.asarray(speed, dtype=float), shape)
    kv = np.broadcast_to(np.asarray(path_curvature, dtype=float), shape)
    kr = np.broadcast_to(np.asarray(road_curvature, dtype=float), shape)
    left = np.broadcast_to(np.asarray(left_boundary, dtype=float), shape) - boundary_margin_m
    right = np.broadcast_to(np.asarray(right_boundary, dtype=float), shape) + boundary_margin_m

    d0f, phif = d0.ravel(), wrap_angles(phi0.ravel())
    k = (kv - kr).ravel()
    sig_l = _distance_to_offset(d0f, phif, k, left.ravel())
    sig_r = _distance_to_offset(d0f, phif, k, right.ravel())
    sigma = np.minimum(sig_l, sig_r).reshape(shape)

    with np.errstate(divide="ignore", invalid="ignore"):
        tlc = sigma / v
    outside = (d0 >= left) | (d0 <= right)
    slow = ~(np.abs(v) >= min_speed_mps)
    beyond = np.inf if not cap else float(horizon_s)
    tlc = np.where(tlc > horizon_s, beyond, tlc)
    tlc = np.where(slow, beyond, tlc)
    tlc = np.where(outside, 0.0, tlc)
    bad = ~(np.isfinite(d0) & np.isfinite(phi0) & np.isfinite(v) & np.isfinite(kv)
            & np.isfinite(kr) & np.isfinite(left) & np.isfinite(right))
    return np.where(bad, np.nan, tlc)


def tlc_low_fraction_mean(tlc: np.ndarray, fraction: float = 0.1) -> float:
    """Mean of the lowest ``fraction`` of the TLC values, s.

    Thesis sec. 3.1.3.3: "the minimum 10 % of all TLC was averaged", pooled over all
    curves of the course.  The number of values averaged is ceil(fraction · N), at least
    one.  NaN values are ignored; NaN when nothing is left.
    """
    v = np.asarray(tlc, dtype=float).ravel()
    v = v[~np.isnan(v)]
    if v.size == 0:
        return _NAN
    n = max(1, int(math.ceil(fraction * v.size - 1e-9)))
    low = np.partition(v, n - 1)[:n]
    return float(low.mean())


# ---------------------------------------------------------------------------------------
# Steering wheel reversals
# ---------------------------------------------------------------------------------------


def _turning_points(x: np.ndarray) -> np.ndarray:
    """First sample, interior local extrema (plateaus collapsed) and last sample."""
    x = x[np.isfinite(x)]
    if x.size < 3:
        return x
    keep = np.empty(x.size, dtype=bool)
    keep[0] = True
    keep[1:] = np.diff(x) != 0.0
    y = x[keep]
    if y.size < 3:
        return y
    dy = np.sign(np.diff(y))
    ext = np.flatnonzero(dy[:-1] != dy[1:]) + 1
    return np.concatenate(([y[0]], y[ext], [y[-1]]))


def count_steering_reversals(angle: np.ndarray, gap_rad: float = 3.0 * DEG) -> int:
    """Number of steering-wheel reversals larger than a gap in one continuous signal.

    Thesis sec. 3.1.3.3: a reversal is a change of the direction of steering-wheel
    movement "through a finite angle α" (α = 3°).  Algorithm: the signal is reduced to
    its turning points (first sample, local extrema with flat plateaus collapsed, last
    sample); a hysteresis walk over them keeps the current direction and the running
    extreme in that direction, and counts a reversal each time the angle has moved back
    from that extreme by at least ``gap_rad`` — the extreme is then a confirmed reversal
    and the direction flips.  The first movement of at least the gap only fixes the
    initial direction.  A clean oscillation with peak-to-peak amplitude ≥ gap thus
    counts one reversal per extremum (two per period); ripple smaller than the gap is
    never counted, whatever the trend it rides on, so no low-pass pre-filter is needed.
    This is the counting of Östlund et al. (HASTE/AIDE) made insensitive to small
    ripple on a slope, where their running-minimum rule without a filter over-counts.
    """
    pts = _turning_points(np.asarray(angle, dtype=float))
    if pts.size < 2:
        return 0
    gap = float(gap_rad)
    pts = pts.tolist()
    direction = 0
    lo = hi = ext = pts[0]
    count = 0
    for p in pts[1:]:
        if direction == 0:
            if p - lo >= gap:
                direction, ext = 1, p
            elif hi - p >= gap:
                direction, ext = -1, p
            else:
                lo, hi = min(lo, p), max(hi, p)
        elif direction > 0:
            if p > ext:
                ext = p
            elif ext - p >= gap:
                count += 1
                direction, ext = -1, p
        else:
            if p < ext:
                ext = p
            elif p - ext >= gap:
                count += 1
                direction, ext = 1, p
    return count


def steering_reversal_rate(
    t: np.ndarray, wheel_angle: np.ndarray, segments=None, *, gap_rad: float = 3.0 * DEG,
) -> float:
    """Steering wheel reversal rate, reversals per minute.

    SWRR = number of reversals larger than the gap (see
    :func:`count_steering_reversals`) per minute of driving (thesis sec. 3.1.3.3).  Each
    segment (one per curve, S3 in the thesis) is split into its contiguous sample runs;
    reversals are counted per run (a jump between runs is no reversal) and divided by
    the summed run durations ``t[last] − t[first]``.  With several segments the mean of
    the per-segment rates is returned (thesis sec. 3.1.3.1).  NaN without duration.
    """
    t = np.asarray(t, dtype=float)
    phi = np.asarray(wheel_angle, dtype=float)
    rates = []
    for m in _segments(t.size, segments):
        count, dur = 0, 0.0
        for a, b in contiguous_runs(m):
            if b - a < 2:
                continue
            dur += float(t[b - 1] - t[a])
            count += count_steering_reversals(phi[a:b], gap_rad)
        rates.append(count / dur * 60.0 if dur > 0.0 else _NAN)
    return _nanmean(rates)


# ---------------------------------------------------------------------------------------
# Start of the turning manoeuvre
# ---------------------------------------------------------------------------------------


def turning_start_station(
    station: np.ndarray,
    wheel_angle: np.ndarray,
    search: np.ndarray,
    *,
    threshold_rad: float = 3.0 * DEG,
    direction: int = 0,
    baseline_rad: float = 0.0,
    extend: np.ndarray | None = None,
) -> float:
    """Station (m) at which the steering deviation first exceeds the threshold.

    The deviation is ``direction · (φ − baseline)`` (``|φ − baseline|`` for direction 0).
    The first sample of ``search`` (time order) where it exceeds ``threshold_rad`` is
    found; if the deviation already exceeds it at the first ``search`` sample, the onset
    lies earlier and is traced back through the contiguous preceding samples of
    ``extend`` that also exceed it.  The station is interpolated linearly between the
    last sample at or below and the first above the threshold.  NaN if never exceeded.
    """
    s = np.asarray(station, dtype=float)
    phi = np.asarray(wheel_angle, dtype=float)
    dev = phi - baseline_rad
    dev = np.abs(dev) if direction == 0 else np.sign(direction) * dev
    above = dev > threshold_rad
    idx = np.flatnonzero(np.asarray(search, dtype=bool))
    if idx.size == 0:
        return _NAN
    hits = idx[above[idx]]
    if hits.size == 0:
        return _NAN
    i = int(hits[0])
    if i == idx[0] and extend is not None and i > 0:
        ok = np.asarray(extend, dtype=bool)[:i] & above[:i]
        notok = np.flatnonzero(~ok)
        i = int(notok[-1] + 1) if notok.size else 0
    if i > 0 and np.isfinite(dev[i - 1]) and dev[i - 1] <= threshold_rad < dev[i]:
        f = (threshold_rad - dev[i - 1]) / (dev[i] - dev[i - 1])
        return float(s[i - 1] + f * (s[i] - s[i - 1]))
    return float(s[i])


def turning_starts(
    station: np.ndarray,
    wheel_angle: np.ndarray,
    split: SectionSplit,
    *,
    threshold_rad: float = 3.0 * DEG,
) -> list[tuple[float, float]]:
    """Start of the turning manoeuvre per curve, ``(approach, leave)`` in m.

    Thesis sec. 3.2.3.2 / 3.2.4.2: the starting moment of the turning manoeuvre, when
    approaching a curve from the straight and when leaving it, is where the steering
    wheel angle passes a 3° threshold, reported relative to the geometrical turning point
    (the straight/curve junction).  Values are station − reference: negative = the
    driver started before the turning point (earlier), positive = after it (later).

    Approach: the deviation is the wheel angle towards the bend, direction · φ, from the
    zero of a straight (the ideal steering angle is zero on the straight, fig. 3.7; a
    counter-steer away from the bend is not the turning manoeuvre); searched over S2 and
    S3 of that curve and traced back into S1 when already exceeded at the start of S2.
    Reference: the entry junction (where the road starts to bend; the straight/arc
    junction without transition).

    Leave: the wheel is turned in on the arc, so "|φ| first exceeds 3°" cannot mark the
    unwinding; the deviation is the unwinding from the steady curve angle, i.e.
    direction · (median φ over S3 − φ) (the arc median when S3 is empty), searched over
    S4 and S5 and traced back into S3.  Reference: the arc end (where the road starts to
    straighten; the arc/straight junction without transition).

    Curves of unknown direction use |φ| (approach) and the sign of the curve median
    (leave).  NaN where the threshold is never passed or there are no samples.
    """
    s = np.asarray(station, dtype=float)
    phi = np.asarray(wheel_angle, dtype=float)
    out: list[tuple[float, float]] = []
    for c in split.curves:
        arc = _interval_mask(s, c.arc_start_s, c.arc_end_s)
        direction = c.direction
        s3 = c.masks["S3"]
        base_mask = s3 if s3.any() else arc
        base = float(np.nanmedian(phi[base_mask])) if base_mask.any() else _NAN
        if direction == 0 and math.isfinite(base) and base != 0.0:
            leave_dir = -int(np.sign(base))
        else:
            leave_dir = -direction

        search_in = c.masks["S2"] | c.masks["S3"]
        if not c.masks["S3"].any():
            search_in = search_in | c.masks["S4"]
        st_in = turning_start_station(s, phi, search_in, threshold_rad=threshold_rad,
                                      direction=direction, baseline_rad=0.0, extend=c.masks["S1"])
        approach = st_in - c.entry_junction_s

        if math.isfinite(base) and leave_dir != 0:
            search_out = c.masks["S4"] | c.masks["S5"]
            st_out = turning_start_station(s, phi, search_out, threshold_rad=threshold_rad,
                                           direction=leave_dir, baseline_rad=base, extend=base_mask)
            leave = st_out - c.leave_reference_s
        else:
            leave = _NAN
        out.append((float(approach), float(leave)))
    return out


# ---------------------------------------------------------------------------------------
# Torques and shared control
# ---------------------------------------------------------------------------------------


def mean_abs_driver_torque(driver_torque: np.ndarray, segments=None) -> float:
    """Mean driver torque along curves (steering effort), N·m.

    Thesis sec. 3.1.4.3, fig. 3.19: "mean value of driver torque along curves" as the
    measure of the driver's steering effort.  Taken as the mean of |T_d| — a signed mean
    would cancel between left and right bends and between corrections, which is not an
    effort.  Per segment (curve), then the mean across segments.  NaN without samples.
    """
    x = np.asarray(driver_torque, dtype=float)
    vals = []
    for m in _segments(x.size, segments):
        v = np.abs(x[m])
        v = v[np.isfinite(v)]
        vals.append(float(v.mean()) if v.size else _NAN)
    return _nanmean(vals)


def mean_torque_into_bend(torque: np.ndarray, split: SectionSplit) -> float:
    """Mean torque in the direction of the bend along curves, N·m.

    Per curve, mean of direction · T over S3 (positive = torque steering into the bend),
    then the mean across curves of known direction.  Complements
    :func:`mean_abs_driver_torque`: with guidance a driver may hold against the bend.
    """
    x = np.asarray(torque, dtype=float)
    vals = []
    for c in split.curves:
        m = c.masks["S3"]
        if c.direction == 0 or not m.any():
            continue
        v = x[m]
        v = v[np.isfinite(v)]
        vals.append(float(c.direction * v.mean()) if v.size else _NAN)
    return _nanmean(vals)


def opposing_torque_share(
    driver_torque: np.ndarray,
    guidance_torque: np.ndarray,
    *,
    deadband_nm: float = 0.05,
    t: np.ndarray | None = None,
    mask: np.ndarray | None = None,
) -> float:
    """Share of the guidance-active time in which the driver opposes the guidance, 0..1.

    Opposing: |T_d| > deadband and |T_h| > deadband and sign(T_d) ≠ sign(T_h).  The share
    is the time opposing divided by the time with |T_h| > deadband (the guidance
    non-negligible); each sample is weighted by its time step when ``t`` is given.
    This conflict measure is not a thesis metric; it quantifies the driver/guidance
    conflicts the thesis discusses (sec. 1.3.4, 2.5, 3.1.5).  NaN when the guidance is
    never active.
    """
    td = np.asarray(driver_torque, dtype=float)
    th = np.asarray(guidance_torque, dtype=float)
    w = _sample_weights(t, td.size)
    sel = np.ones(td.size, bool) if mask is None else np.asarray(mask, dtype=bool)
    active = sel & (np.abs(th) > deadband_nm)
    opposing = active & (np.abs(td) > deadband_nm) & (np.sign(td) != np.sign(th))
    den = float(w[active].sum())
    return float(w[opposing].sum() / den) if den > 0.0 else _NAN


def rms(x: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root mean square sqrt(mean(x²)) over the (masked, finite) samples; NaN if none."""
    v = np.asarray(x, dtype=float)
    if mask is not None:
        v = v[np.asarray(mask, dtype=bool)]
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else _NAN


def relative_change_percent(part4, part5):
    """Study III relative change, %: (metric_part5 / metric_part4 − 1) · 100 (eq. 3.4).

    Works on scalars and arrays; NaN where part 4 is zero or either value is NaN.
    """
    p4 = np.asarray(part4, dtype=float)
    p5 = np.asarray(part5, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(p4 != 0.0, (p5 / np.where(p4 != 0.0, p4, 1.0) - 1.0) * 100.0, np.nan)
    return float(r) if r.ndim == 0 else r


# ---------------------------------------------------------------------------------------
# Everything at once
# ---------------------------------------------------------------------------------------


def _array(arrays: Mapping[str, np.ndarray], key: str, n: int | None) -> np.ndarray | None:
    if key not in arrays or arrays[key] is None:
        return None
    a = np.asarray(arrays[key], dtype=float).ravel()
    if n is not None and a.size != n:
        raise ValueError(f"array {key!r} has {a.size} samples, expected {n}")
    return a


def compute_metrics(
    arrays: Mapping[str, np.ndarray],
    sections: Iterable,
    lane_width: float,
    *,
    left_boundary: float | np.ndarray | None = None,
    right_boundary: float | np.ndarray | None = None,
    margin_m: float = 50.0,
    tlc_boundary_margin_m: float = 0.1,
    tlc_horizon_s: float = 20.0,
    tlc_low_fraction: float = 0.1,
    swrr_gap_rad: float = 3.0 * DEG,
    turn_threshold_rad: float = 3.0 * DEG,
    torque_deadband_nm: float = 0.05,
    split: SectionSplit | None = None,
) -> dict[str, float]:
    """All metrics of one trial on one course, as a flat dict of floats (SI names).

    ``arrays`` holds the per-cycle arrays described in the module docstring (only
    ``station`` is required; a metric whose inputs are missing, or whose sections hold
    no samples, is NaN — never an exception).  ``sections`` is the course description,
    ``lane_width`` the ego lane width (m); the boundaries default to ±lane_width/2 from
    the centreline.  Arrays of different lengths raise ``ValueError``.

    Keys (see :data:`METRIC_KEYS`):

    ``sdlp_straight_m``       SDLP on straights (S1 ∪ S5), mean over straights
    ``male_m``                MALE on straights (thesis sec. 3.3.3.2: measured on
                              straight lanes), mean over straights
    ``male_curve_m``          MALE along curves (S3), mean over curves
    ``tlc_curve_low10_mean_s`` mean of the lowest 10 % TLC along curves (S3, pooled)
    ``swrr_curve_per_min``    SWRR along curves (S3), mean over curves
    ``turn_start_approach_m`` turning start approaching curves, mean over curves
    ``turn_start_leave_m``    turning start leaving curves, mean over curves
    ``mean_driver_torque_curve_nm`` mean |T_d| along curves, mean over curves
    ``mean_driver_torque_into_bend_nm`` mean direction·T_d along curves
    ``opposing_torque_share`` whole trial, see :func:`opposing_torque_share`
    ``rms_guidance_torque_nm`` / ``rms_driver_torque_nm`` whole trial
    ``n_curves`` / ``n_straight_segments`` curves / straights holding samples
    """
    res: dict[str, float] = {k: _NAN for k in METRIC_KEYS}
    station = _array(arrays, "station", None)
    if station is None:
        raise ValueError("arrays must contain 'station'")
    n = station.size
    get = {k: _array(arrays, k, n) for k in (
        "t", "lateral_offset", "yaw", "path_heading", "speed", "wheel_angle",
        "driver_torque", "guidance_torque", "curvature", "yaw_rate", "sideslip")}
    t, y, phi = get["t"], get["lateral_offset"], get["wheel_angle"]
    td, th, kappa = get["driver_torque"], get["guidance_torque"], get["curvature"]

    if split is None:
        split = split_sections(station, sections, margin_m=margin_m, curvature=kappa)
    straights = split.straight_segments
    curves_s3 = split.curve_segments("S3")
    res["n_curves"] = float(len(curves_s3))
    res["n_straight_segments"] = float(len(straights))

    if y is not None:
        if straights:
            res["sdlp_straight_m"] = sdlp(y, straights)
            res["male_m"] = male(y, straights)
        if curves_s3:
            res["male_curve_m"] = male(y, curves_s3)

    curve_mask = split.masks["curve"]
    need = (y, get["yaw"], get["path_heading"], get["speed"],
            t if get["yaw_rate"] is None else get["yaw_rate"])
    if curve_mask.any() and all(a is not None for a in need):
        w2 = 0.5 * float(lane_width)
        tlc = _curve_tlc(get, curve_mask, w2 if left_boundary is None else left_boundary,
                         -w2 if right_boundary is None else right_boundary,
                         boundary_margin_m=tlc_boundary_margin_m, horizon_s=tlc_horizon_s)
        res["tlc_curve_low10_mean_s"] = tlc_low_fraction_mean(tlc, tlc_low_fraction)
    if phi is not None:
        res.update(_steering_metrics(station, t, phi, split, swrr_gap_rad, turn_threshold_rad))
    res.update(_torque_metrics(t, td, th, split, torque_deadband_nm))
    return res


def _curve_tlc(get: Mapping[str, np.ndarray | None], curve_mask: np.ndarray, left_boundary, right_boundary,
               *, boundary_margin_m: float, horizon_s: float) -> np.ndarray:
    """TLC (capped) at the samples of ``curve_mask``, from the arrays of :func:`compute_metrics`
    (which calls it only with the lateral offset, yaw, path heading and speed, and the time or
    the yaw rate)."""
    n = curve_mask.size
    t, y, kappa = get["t"], get["lateral_offset"], get["curvature"]
    yaw, path_heading, speed = get["yaw"], get["path_heading"], get["speed"]
    if y is None or yaw is None or path_heading is None or speed is None:
        raise ValueError("_curve_tlc: lateral_offset, yaw, path_heading and speed are required")
    heading = yaw + (get["sideslip"] if get["sideslip"] is not None else 0.0)
    kv = path_curvature_from_yaw(t, heading, speed, get["yaw_rate"])
    lb = np.broadcast_to(np.asarray(left_boundary, dtype=float), (n,))[curve_mask]
    rb = np.broadcast_to(np.asarray(right_boundary, dtype=float), (n,))[curve_mask]
    kr = kappa[curve_mask] if kappa is not None else 0.0
    rel = path_heading[curve_mask]
    return time_to_lane_crossing(
        y[curve_mask], heading[curve_mask] - rel, speed[curve_mask], kv[curve_mask],
        kr, lb, rb, boundary_margin_m=boundary_margin_m, horizon_s=horizon_s, cap=True)


def _steering_metrics(station: np.ndarray, t: np.ndarray | None, phi: np.ndarray, split: SectionSplit,
                      swrr_gap_rad: float, turn_threshold_rad: float) -> dict[str, float]:
    """SWRR along curves and the turning starts approaching and leaving them."""
    res: dict[str, float] = {}
    curves_s3 = split.curve_segments("S3")
    if t is not None and curves_s3:
        res["swrr_curve_per_min"] = steering_reversal_rate(t, phi, curves_s3, gap_rad=swrr_gap_rad)
    if split.curves:
        starts = turning_starts(station, phi, split, threshold_rad=turn_threshold_rad)
        res["turn_start_approach_m"] = _nanmean([a for a, _ in starts])
        res["turn_start_leave_m"] = _nanmean([b for _, b in starts])
    return res


def _torque_metrics(t: np.ndarray | None, td: np.ndarray | None, th: np.ndarray | None, split: SectionSplit,
                    torque_deadband_nm: float) -> dict[str, float]:
    """Driver torque along curves, RMS torques and the opposing-torque share."""
    res: dict[str, float] = {}
    curves_s3 = split.curve_segments("S3")
    if td is not None:
        if curves_s3:
            res["mean_driver_torque_curve_nm"] = mean_abs_driver_torque(td, curves_s3)
            res["mean_driver_torque_into_bend_nm"] = mean_torque_into_bend(td, split)
        res["rms_driver_torque_nm"] = rms(td)
    if th is not None:
        res["rms_guidance_torque_nm"] = rms(th)
        if td is not None:
            res["opposing_torque_share"] = opposing_torque_share(td, th, deadband_nm=torque_deadband_nm, t=t)
    return res
