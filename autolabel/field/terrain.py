"""Ground that is not flat: a smooth surface along the row, and where a camera ray meets it.

A `Terrain` is the ground of one frame in that frame's ground frame (z up, z = 0 at the
robot base's ground point): along the row direction `s` and across it `l` (left, from the
base), its height is ``f(s, l) = h(s) + c(s) l`` with `h` (the profile, h(0) = 0) and `c`
(the cross-slope) polynomials over the span of evidence and continued by their tangent
line beyond it, so the surface is smooth (C1) everywhere and bounded in slope.

A ray ``p(t) = o + t r`` meets it where ``F(t) = o_z + t r_z - f(s(t), l(t)) = 0``; `s` and
`l` are linear in `t`, so Newton's step costs a few multiply-adds per ray over the whole
array (`Terrain.intersect`): it starts from the hit on the surface's tangent plane at the
base and stops when no ray moves more than `TOLERANCE` metres (two to four steps on field
terrain). A plane is a `Terrain` whose polynomials are constant (and then the first step is
exact), so every ground the labeller knows is one kind of surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Floats = NDArray[np.floating]

TOLERANCE = 1e-5
"""Newton stops when no ray's hit moves more than this (m)."""
MAX_STEPS = 12
"""Newton steps at most; a ray still moving after them is a miss (background)."""
RESIDUAL = 1e-3
"""A hit whose height misses the surface by more than this (m) is a miss."""


def _poly(coef: tuple[float, ...], s: Floats) -> tuple[Floats, Floats]:
    """Return p(s) and p'(s) of an ascending-coefficient polynomial (Horner, s's dtype)."""
    f = s.dtype.type
    value = np.full_like(s, f(coef[-1]))
    slope = np.zeros_like(s)
    for c in coef[-2::-1]:
        slope *= s
        slope += value
        value *= s
        value += f(c)
    return value, slope


@dataclass(frozen=True)
class Terrain:
    """A smooth ground ``z = h(s) + c(s) l`` in a frame's ground frame (see the module).

    Args:
        origin: Ground-frame (x, y) of s = l = 0: the base's ground point (z = 0 there).
        heading: Direction of s in the ground frame, rad (the row direction).
        height: Ascending polynomial coefficients of h(s), m; ``height[0]`` is h(0) (0 for
            a ground fitted under the base).
        cross: Ascending polynomial coefficients of the cross-slope c(s) = dz/dl.
        span: (s_lo, s_hi), m: where the polynomials hold; beyond, their tangent lines.
        kind: What the surface was built from ("plane", "track", "survey").
    """

    origin: tuple[float, float]
    heading: float
    height: tuple[float, ...]
    cross: tuple[float, ...]
    span: tuple[float, float]
    kind: str = "track"

    def __post_init__(self) -> None:
        if not self.height or not self.cross:
            raise ValueError("a terrain needs at least one height and one cross coefficient")
        if not self.span[0] <= self.span[1]:
            raise ValueError(f"terrain span {self.span}: the start must not pass the end")

    @classmethod
    def plane(cls, slope: float = 0.0, cross: float = 0.0) -> Terrain:
        """Return the plane through the ground origin with these slopes along x and along y.

        Its span (which bounds how far hits are looked for) is 100 m each way.
        """
        span = (-100.0, 100.0)
        return cls((0.0, 0.0), 0.0, (0.0, float(slope)), (float(cross),), span, "plane")

    def _along(self, s: Floats) -> tuple[Floats, Floats, Floats, Floats]:
        """Return h, h', c, c' at s: the polynomials inside the span, tangent lines outside."""
        f = s.dtype.type
        sc = np.clip(s, f(self.span[0]), f(self.span[1]))
        h, dh = _poly(self.height, sc)
        c, dc = _poly(self.cross, sc)
        out = s - sc
        h += dh * out
        c += dc * out
        return h, dh, c, dc

    def _axes(self) -> tuple[float, float]:
        return math.cos(self.heading), math.sin(self.heading)

    def height_at(self, x: Floats, y: Floats) -> F64:
        """Return the ground height (m) at ground-frame points (x, y), float64."""
        cs, sn = self._axes()
        dx = np.asarray(x, np.float64) - self.origin[0]
        dy = np.asarray(y, np.float64) - self.origin[1]
        s, lat = cs * dx + sn * dy, -sn * dx + cs * dy
        h, _, c, _ = self._along(s)
        return np.asarray(h + c * lat, np.float64)

    def gradient_at_origin(self) -> tuple[float, float]:
        """Return (dz/dx, dz/dy) of the ground at the origin, in the ground frame's axes."""
        _, dh, c, _ = self._along(np.zeros(1))
        a, b = float(dh[0]), float(c[0])
        cs, sn = self._axes()
        return a * cs - b * sn, a * sn + b * cs

    def rise(self) -> float:
        """Return a bound on sin(slope angle) of the ground anywhere (for choosing rays)."""
        probe = np.linspace(self.span[0], self.span[1], 33)
        _, dh, c, dc = self._along(probe)
        # |grad f| <= |h'| + |c' l| + |c|; c' l is bounded by the look-ahead's width (10 m).
        grade = float(np.max(np.abs(dh) + np.abs(c) + 10.0 * np.abs(dc)))
        return grade / math.hypot(1.0, grade)

    def intersect(self, origin: F64, rx: Floats, ry: Floats, rz: Floats) -> Floats:
        """Return the ray parameter t of each ray's hit (NaN: no hit ahead), rays' dtype.

        Hits are looked for within twice the span's reach of the origin (beyond it, ground
        labels are background anyway). Safeguarded Newton: each ray keeps a bracket (t_lo
        above the ground, t_hi below it); a step that leaves it, or a ray not descending
        against the ground, bisects instead (or, with no t_hi yet, moves on by half the
        distance so far), so grazing rays past a crest converge too. Rays that have
        converged leave the arrays, so the last steps cost only the few slow rays.

        Args:
            origin: (3,) ray origin in the ground frame (the camera), above the ground, m.
            rx: (N,) ray directions' x in the ground frame (any length: t is in units of
                them); float32 keeps the hit to about a micrometre at 10 m.
            ry: (N,) their y.
            rz: (N,) their z.
        """
        f = rx.dtype.type
        cs, sn = self._axes()
        ox, oy, oz = (float(v) for v in origin)
        s0 = cs * (ox - self.origin[0]) + sn * (oy - self.origin[1])
        l0 = -sn * (ox - self.origin[0]) + cs * (oy - self.origin[1])
        ray = _Rays(s0, l0, oz, rx * f(cs) + ry * f(sn), ry * f(cs) - rx * f(sn), rz)
        # Start on the tangent plane at the base: f ~ h(0) + h'(0) s + c(0) l.
        h0, a_s, b_l, _ = (float(v[0]) for v in self._along(np.zeros(1)))
        reach = 2.0 * max(abs(self.span[0]), abs(self.span[1]), 1.0) + abs(s0) + abs(l0)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            denom = rz - ray.rs * f(a_s) - ray.rl * f(b_l)
            t = f(-(oz - h0 - a_s * s0 - b_l * l0)) / denom
            flat = np.hypot(ray.rs, ray.rl)
            t_max = f(reach) / np.maximum(flat, f(1e-6))
            # A ray that misses that plane (or meets it far) may still meet ground rising
            # ahead: start it at the far end of the reach, if it is below the ground there.
            far = ~(denom < 0) | (t > t_max)
            t[far] = t_max[far]
            t[far & ~(self._height_over(t, ray) < 0)] = np.nan
            self._newton(t, ray)
            miss = np.abs(self._height_over(t, ray)) > f(RESIDUAL)
            t[miss | ~(t > 0)] = np.nan
        return t

    def _newton(self, t: Floats, ray: _Rays) -> None:
        """Refine every finite t in place to its ray's hit (see `intersect`)."""
        f = t.dtype.type
        idx = np.flatnonzero(np.isfinite(t))
        sub = ray.take(idx)
        tt = t[idx]
        lo = np.zeros_like(tt)
        hi = np.full_like(tt, np.inf)
        for _ in range(MAX_STEPS):
            value, slope = self._height_and_slope(tt, sub)
            above = value > 0
            np.copyto(lo, tt, where=above)
            np.copyto(hi, tt, where=~above)
            new = tt - value / slope
            bad = ~(slope < 0) | ~(new >= lo) | ~(new <= hi)
            if bad.any():
                fallback = np.where(np.isfinite(hi), f(0.5) * (lo + hi), f(1.5) * lo + f(0.1))
                np.copyto(new, fallback, where=bad)
            moved = np.abs(new - tt) > f(TOLERANCE)
            tt = new
            if not moved.any():
                break
            if moved.mean() < 0.5:
                t[idx] = tt
                idx, tt, lo, hi = idx[moved], tt[moved], lo[moved], hi[moved]
                sub = sub.take(np.flatnonzero(moved))
        t[idx] = tt

    def _height_over(self, t: Floats, ray: _Rays) -> Floats:
        """Return F(t), the height of the ray over the ground."""
        return self._height_and_slope(t, ray, derivative=False)[0]

    def _height_and_slope(
        self, t: Floats, ray: _Rays, derivative: bool = True
    ) -> tuple[Floats, Floats]:
        """Return F(t) and F'(t) (F' only with `derivative`, else F again)."""
        f = t.dtype.type
        s = ray.rs * t
        s += f(ray.s0)
        lat = ray.rl * t
        lat += f(ray.l0)
        h, dh, c, dc = self._along(s)
        value = ray.rz * t
        value += f(ray.oz)
        value -= h
        value -= c * lat
        if not derivative:
            return value, value
        slope = ray.rz - ray.rs * (dh + dc * lat) - ray.rl * c
        return value, slope


@dataclass(frozen=True)
class _Rays:
    """Rays in the terrain's axes: origin (s0, l0, oz), directions (rs, rl, rz)."""

    s0: float
    l0: float
    oz: float
    rs: Floats
    rl: Floats
    rz: Floats

    def take(self, idx: NDArray[np.intp]) -> _Rays:
        return _Rays(self.s0, self.l0, self.oz, self.rs[idx], self.rl[idx], self.rz[idx])
