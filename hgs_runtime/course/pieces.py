"""Compiled with mypyc (hot-path rules: tests/test_hot_path_rules.py). The geometric pieces of a reference line: straights, arcs, clothoids and polyline edges.

A :class:`~hgs_runtime.course.geometry.Course` is a chain of pieces; the locator
(:mod:`hgs_runtime.course.locator`) projects points onto them. Each piece answers two
questions in its own frame:

* ``local(px, py)`` -> ``(t, offset, heading, curvature)``: the foot point of (px, py) at
  the signed distance ``t`` along the piece (``t < 0``: before it, ``t > length``: after it;
  heading and curvature are meaningful for ``0 <= t <= length``) and the signed offset from
  it, + to the left;
* ``frame(t)`` -> ``(x, y, heading, curvature)`` of the piece at ``t``.

Geometry
--------
* straight: constant heading.
* arc: constant curvature, evaluated exactly.
* clothoid: curvature varies linearly along the piece.  Heading is exact (quadratic in s);
  the position is integrated at build time (5-point Gauss-Legendre on steps of at most
  0.5 m) and evaluated between table nodes with a 3-point Gauss-Legendre rule from the
  nearest node, so it agrees with a fine numerical integration to well below 1 um.
* polyline edge: the position is the chord, the normal is the linear interpolation of the
  vertex normals and the curvature is interpolated linearly; projecting along that
  interpolated normal makes ``station`` and ``offset`` continuous across vertices.
* Arcs and clothoids are split into pieces that turn at most 45 degrees
  (:func:`split_into_pieces`); this is invisible from outside (stations, sections).

This module is compiled with mypyc in the compiled build (docs/development.md, "Compiled build"):
typed fields and ``math.f(x)`` primitives only in ``local``/``frame``.
"""

from __future__ import annotations

import math
from typing import Final

MAX_PIECE_TURN: Final = math.pi / 4.0
_CLOTHOID_STEP: Final = 0.5  # m, node spacing of the clothoid position table
EPS_T: Final = 1e-9  # m, tolerance when deciding whether a foot point lies on a piece

_G3: Final = math.sqrt(0.6)
# (the Gauss-Legendre tables are not Final: mypyc leaves a Final tuple of tuples unset)
_GL3 = ((0.5 - 0.5 * _G3, 5.0 / 18.0), (0.5, 8.0 / 18.0), (0.5 + 0.5 * _G3, 5.0 / 18.0))
_G5a = math.sqrt(5.0 - 2.0 * math.sqrt(10.0 / 7.0)) / 3.0
_G5b = math.sqrt(5.0 + 2.0 * math.sqrt(10.0 / 7.0)) / 3.0
_W5a = (322.0 + 13.0 * math.sqrt(70.0)) / 900.0
_W5b = (322.0 - 13.0 * math.sqrt(70.0)) / 900.0
_GL5 = tuple(
    (0.5 + 0.5 * u, 0.5 * w)
    for u, w in ((-_G5b, _W5b), (-_G5a, _W5a), (0.0, 128.0 / 225.0), (_G5a, _W5a), (_G5b, _W5b))
)


class Piece:
    """One piece of the reference line, from station ``s0`` over ``length`` metres."""

    __slots__ = ("s0", "length", "x0", "y0", "h0", "x1", "y1", "h1", "k0", "k1")
    s0: float  # station of the piece's start, m
    length: float  # m
    x0: float  # start point and heading (rad)
    y0: float
    h0: float
    x1: float  # end point and heading
    y1: float
    h1: float
    k0: float  # curvature at the start and the end, 1/m
    k1: float

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        raise NotImplementedError

    def frame(self, t: float) -> tuple[float, float, float, float]:
        raise NotImplementedError

    def _set_end(self) -> None:
        self.x1, self.y1, self.h1, _ = self.frame(self.length)


class StraightPiece(Piece):
    __slots__ = ("c", "s")

    def __init__(self, s0: float, length: float, x0: float, y0: float, h0: float):
        self.s0, self.length = s0, length
        self.x0, self.y0, self.h0 = x0, y0, h0
        self.k0 = self.k1 = 0.0
        self.c, self.s = math.cos(h0), math.sin(h0)
        self._set_end()

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        dx = px - self.x0
        dy = py - self.y0
        c = self.c
        s = self.s
        return dx * c + dy * s, dy * c - dx * s, self.h0, 0.0

    def frame(self, t: float) -> tuple[float, float, float, float]:
        return self.x0 + t * self.c, self.y0 + t * self.s, self.h0, 0.0


class ArcPiece(Piece):
    __slots__ = ("k", "cx", "cy", "mx", "my", "half")

    def __init__(self, s0: float, length: float, x0: float, y0: float, h0: float, k: float):
        self.s0, self.length = s0, length
        self.x0, self.y0, self.h0 = x0, y0, h0
        self.k0 = self.k1 = self.k = k
        self.cx = x0 - math.sin(h0) / k
        self.cy = y0 + math.cos(h0) / k
        hm = h0 + 0.5 * k * length
        sg = 1.0 if k > 0.0 else -1.0
        # unit vector from the centre to the middle of the piece
        self.mx, self.my = sg * math.sin(hm), -sg * math.cos(hm)
        self.half = 0.5 * length
        self._set_end()

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        rx = px - self.cx
        ry = py - self.cy
        mx = self.mx
        my = self.my
        k = self.k
        t = self.half + math.atan2(mx * ry - my * rx, mx * rx + my * ry) / k
        off = (1.0 - abs(k) * math.sqrt(rx * rx + ry * ry)) / k
        return t, off, self.h0 + k * t, k

    def frame(self, t: float) -> tuple[float, float, float, float]:
        k = self.k
        h = self.h0 + k * t
        return self.cx + math.sin(h) / k, self.cy - math.cos(h) / k, h, k


class ClothoidPiece(Piece):
    __slots__ = ("rate", "n", "step", "xs", "ys", "c0", "s0h", "c1", "s1h")

    def __init__(self, s0: float, length: float, x0: float, y0: float, h0: float, k0: float, k1: float):
        self.s0, self.length = s0, length
        self.x0, self.y0, self.h0 = x0, y0, h0
        self.k0, self.k1 = k0, k1
        self.rate = (k1 - k0) / length
        n = max(1, math.ceil(length / _CLOTHOID_STEP))
        self.n = n
        self.step = step = length / n
        xs = [x0]
        ys = [y0]
        x, y = x0, y0
        for j in range(n):
            a = j * step
            sx = sy = 0.0
            for u, w in _GL5:
                h = self._heading(a + u * step)
                sx += w * math.cos(h)
                sy += w * math.sin(h)
            x += step * sx
            y += step * sy
            xs.append(x)
            ys.append(y)
        self.xs, self.ys = xs, ys
        self._set_end()
        self.c0, self.s0h = math.cos(h0), math.sin(h0)
        self.c1, self.s1h = math.cos(self.h1), math.sin(self.h1)

    def _heading(self, t: float) -> float:
        return self.h0 + t * (self.k0 + 0.5 * self.rate * t)

    def frame(self, t: float) -> tuple[float, float, float, float]:
        step = self.step
        j = int(t / step + 0.5)
        if j < 0:
            j = 0
        elif j > self.n:
            j = self.n
        a = j * step
        d = t - a
        x = self.xs[j]
        y = self.ys[j]
        h0 = self.h0
        k0 = self.k0
        hr = 0.5 * self.rate
        if d != 0.0:
            sx = sy = 0.0
            for u, w in _GL3:
                v = a + u * d
                h = h0 + v * (k0 + hr * v)
                sx += w * math.cos(h)
                sy += w * math.sin(h)
            x += d * sx
            y += d * sy
        return x, y, h0 + t * (k0 + hr * t), k0 + self.rate * t

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        dx = px - self.x0
        dy = py - self.y0
        a0 = dx * self.c0 + dy * self.s0h
        if a0 < 0.0:
            return a0, dy * self.c0 - dx * self.s0h, self.h0, self.k0
        ex = px - self.x1
        ey = py - self.y1
        ae = ex * self.c1 + ey * self.s1h
        if ae > 0.0:
            return self.length + ae, ey * self.c1 - ex * self.s1h, self.h1, self.k1
        # The foot point is bracketed: f(t) = (p - P(t)).T(t) goes from a0 >= 0 to ae <= 0.
        lo, hi = 0.0, self.length
        t = self.length * a0 / (a0 - ae) if a0 - ae > 0.0 else 0.5 * self.length
        frame = self.frame
        for _ in range(60):
            x, y, h, k = frame(t)
            c = math.cos(h)
            s = math.sin(h)
            qx = px - x
            qy = py - y
            f = qx * c + qy * s
            off = qy * c - qx * s
            if -1e-11 < f < 1e-11 or hi - lo < 1e-12:
                return t, off, h, k
            if f > 0.0:
                lo = t
            else:
                hi = t
            den = 1.0 - k * off
            tn = t + f / den if den > 0.0 else -1.0
            if not lo < tn < hi:
                tn = 0.5 * (lo + hi)
            t = tn
        return t, off, h, k


class EdgePiece(Piece):
    """One polyline edge: chord position, linearly interpolated normal and curvature."""

    __slots__ = ("ex", "ey", "n0x", "n0y", "dnx", "dny", "dk", "cb")

    def __init__(self, s0, length, x0, y0, x1, y1, h0, h1, k0, k1):
        self.s0, self.length = s0, length
        self.x0, self.y0, self.x1, self.y1 = x0, y0, x1, y1
        self.h0, self.h1, self.k0, self.k1 = h0, h1, k0, k1
        self.ex, self.ey = x1 - x0, y1 - y0
        self.n0x, self.n0y = -math.sin(h0), math.cos(h0)
        self.dnx, self.dny = -math.sin(h1) - self.n0x, math.cos(h1) - self.n0y
        self.dk = k1 - k0
        self.cb = self.ex * self.n0y - self.ey * self.n0x  # cross(E, n0)

    def local(self, px: float, py: float) -> tuple[float, float, float, float]:
        qx = px - self.x0
        qy = py - self.y0
        ex = self.ex
        ey = self.ey
        n0x = self.n0x
        n0y = self.n0y
        dnx = self.dnx
        dny = self.dny
        # (q - u E) parallel to n0 + u dn:  a u^2 + b u + c = 0
        c = qx * n0y - qy * n0x
        b = (qx * dny - qy * dnx) - self.cb
        a = dnx * ey - dny * ex
        u = -c / b if b != 0.0 else 0.0
        if a != 0.0:
            disc = b * b - 4.0 * a * c
            if disc >= 0.0:
                qq = -0.5 * (b + math.copysign(math.sqrt(disc), b))
                if qq != 0.0:
                    u1 = c / qq
                    u2 = qq / a
                    u = u1 if abs(u1 - u) <= abs(u2 - u) else u2
        nx = n0x + u * dnx
        ny = n0y + u * dny
        nn = math.hypot(nx, ny)
        off = ((qx - u * ex) * nx + (qy - u * ey) * ny) / nn
        return u * self.length, off, math.atan2(-nx, ny), self.k0 + u * self.dk

    def frame(self, t: float) -> tuple[float, float, float, float]:
        u = t / self.length
        nx = self.n0x + u * self.dnx
        ny = self.n0y + u * self.dny
        return (
            self.x0 + u * self.ex,
            self.y0 + u * self.ey,
            math.atan2(-nx, ny),
            self.k0 + u * self.dk,
        )


def arc_maker(k: float):
    """Piece factory for split_into_pieces: arc pieces of curvature ``k``."""
    def make(s0, l, x0, y0, h0, a):
        return ArcPiece(s0, l, x0, y0, h0, k)
    return make


def clothoid_maker(k0: float, rate: float):
    """Piece factory for split_into_pieces: clothoid pieces whose curvature starts at ``k0``
    and changes at ``rate``."""
    def make(s0, l, x0, y0, h0, a):
        return ClothoidPiece(s0, l, x0, y0, h0, k0 + rate * a, k0 + rate * (a + l))
    return make


def split_into_pieces(L, kmax, make, s, x, y, h) -> list[Piece]:
    """Pieces turning at most MAX_PIECE_TURN each, chained from (s, x, y, h)."""
    n = max(1, math.ceil(kmax * L / MAX_PIECE_TURN - 1e-9))
    out: list[Piece] = []
    for j in range(n):
        a = L * j / n
        l = L * (j + 1) / n - a
        p = make(s + a, l, x, y, h, a)
        out.append(p)
        x, y, h = p.x1, p.y1, p.h1
    return out
