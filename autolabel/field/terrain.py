"""Ground that is not flat: a smooth surface along the row, and where a camera ray meets it.

A `Terrain` is the ground of one frame in that frame's ground frame (z up, z = 0 at the
robot base's ground point): along the row direction `s` and across it `l` (left, from the
base), its height is ``f(s, l) = h(s) + c(s) l``, `h` (the profile) and `c` (the
cross-slope) polynomials, over the span of s the surface was built for (the look-ahead).

A ray ``p(t) = o + t r`` meets it where ``F(t) = o_z + t r_z - f(s(t), l(t)) = 0``. `s` and
`l` are linear in `t`, so F is a polynomial in t for each ray, whose coefficients are a few
multiply-adds per ray from the Taylor coefficients of h and c at the camera's foot
(`Terrain.intersect`). Newton's method on it starts at the hit of the tangent plane there;
two steps over the whole array settle almost every ray (a ray stops once its last two steps
show the next below the tolerance: `autolabel.field.newton`), the few left take more steps,
and grazing ones (past a crest) finish by a bracketed Newton (bisection where a step leaves
the bracket) on that subset, unless a bound on F shows they stay above the ground over the
span. Hits outside the span are misses (background: the span covers the look-ahead). A
plane is a `Terrain` with a linear profile and a constant cross-slope (no step at all).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.field.newton import TOLERANCE, Scratch, combine, eval_poly, newton, stays_above

F64 = NDArray[np.float64]
Floats = NDArray[np.floating]

PROBES = 4
"""Samples along a ray's stretch over the span that look for a dip under a crest."""
SAFE_STEPS = 40
"""Bracketed steps at most; a ray still moving after them is a miss (background)."""


@dataclass(frozen=True)
class Terrain:
    """A smooth ground ``z = h(s) + c(s) l`` in a frame's ground frame (see the module).

    Args:
        origin: Ground-frame (x, y) of s = l = 0: the base's ground point.
        heading: Direction of s in the ground frame, rad (the row direction).
        height: Ascending polynomial coefficients of h(s), m; ``height[0]`` is h(0) (0 for
            a ground fitted under the base, whose frame has z = 0 there).
        cross: Ascending polynomial coefficients of the cross-slope c(s) = dz/dl.
        span: (s_lo, s_hi), m: where the surface holds; rays meeting it elsewhere miss.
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
        if not self.span[0] < self.span[1]:
            raise ValueError(f"terrain span {self.span}: the start must be before the end")

    @classmethod
    def plane(cls, slope: float = 0.0, cross: float = 0.0, reach: float = 100.0) -> Terrain:
        """Return the plane through the ground origin with slopes dz/dx and dz/dy.

        It holds for x within `reach` metres of the origin either way.
        """
        return cls((0.0, 0.0), 0.0, (0.0, float(slope)), (float(cross),), (-reach, reach), "plane")

    def _axes(self) -> tuple[float, float]:
        return math.cos(self.heading), math.sin(self.heading)

    def to_axes(self, x: Floats, y: Floats) -> tuple[F64, F64]:
        """Return (s, l) of ground-frame points (x, y), float64."""
        cs, sn = self._axes()
        dx = np.asarray(x, np.float64) - self.origin[0]
        dy = np.asarray(y, np.float64) - self.origin[1]
        return cs * dx + sn * dy, -sn * dx + cs * dy

    def height_at(self, x: Floats, y: Floats) -> F64:
        """Return the ground height (m) at ground-frame points (x, y), float64."""
        s, lat = self.to_axes(x, y)
        h = np.polynomial.polynomial.polyval(s, self.height)
        c = np.polynomial.polynomial.polyval(s, self.cross)
        return np.asarray(h + c * lat, np.float64)

    def slopes_at_origin(self) -> tuple[float, float]:
        """Return (dz/dx, dz/dy) of the ground at the origin, in the ground frame's axes."""
        a = self.height[1] if len(self.height) > 1 else 0.0
        b = self.cross[0]
        cs, sn = self._axes()
        return a * cs - b * sn, a * sn + b * cs

    def rise(self, width: float = 4.0) -> float:
        """Return a bound on sin(slope angle) of the ground over the span, `width` m across."""
        probe = np.linspace(self.span[0], self.span[1], 65)
        dh = np.polynomial.polynomial.polyval(probe, _deriv(self.height))
        c = np.polynomial.polynomial.polyval(probe, self.cross)
        dc = np.polynomial.polynomial.polyval(probe, _deriv(self.cross))
        grade = float(np.max(np.abs(dh) + np.abs(c) + width * np.abs(dc)))
        return grade / math.hypot(1.0, grade)

    def intersect(
        self, origin: F64, rx: Floats, ry: Floats, rz: Floats, scratch: Scratch | None = None
    ) -> Floats:
        """Return the ray parameter t of each ray's first hit (NaN: none in the span).

        Args:
            origin: (3,) ray origin in the ground frame (the camera), above the ground, m.
            rx: (N,) ray directions' x in the ground frame (any length: t is in units of
                them); float32 keeps the hit to about a micrometre at 10 m.
            ry: (N,) their y.
            rz: (N,) their z.
            scratch: Work arrays to reuse (frame after frame); the result is one of them,
                valid until the scratch's next use.
        """
        return self.intersect_lifted(origin, rx, ry, rz, (0.0,), scratch)[0]

    def intersect_lifted(
        self,
        origin: F64,
        rx: Floats,
        ry: Floats,
        rz: Floats,
        lifts: tuple[float, ...],
        scratch: Scratch | None = None,
    ) -> list[Floats]:
        """Return `intersect` for the surface raised by each of `lifts` (m, below the origin).

        The surfaces differ only in F's constant term, so the rays' polynomial is formed once
        (a canopy's top and the ground under it: one formation, two solutions).
        """
        work = scratch or Scratch()
        cs, sn = self._axes()
        ox, oy, oz = (float(v) for v in origin)
        s0 = cs * (ox - self.origin[0]) + sn * (oy - self.origin[1])
        l0 = -sn * (ox - self.origin[0]) + cs * (oy - self.origin[1])
        rs, coef = self._ray_polynomial(s0, l0, oz, rx, ry, rz, work)
        out = []
        for i, lift in enumerate(lifts):
            lifted = [np.asarray(coef[0] - coef[0].dtype.type(lift)), *coef[1:]]
            out.append(self._solve(lifted, rs, s0, rz, work.take(f"t{i}", rs), work))
        return out

    def _solve(
        self, coef: list[Floats], rs: Floats, s0: float, rz: Floats, t: Floats, work: Scratch
    ) -> Floats:
        """Return each ray's first root of F in the span into `t` (NaN: none); see the module."""
        f = rs.dtype.type
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            t[...] = np.nan  # the tangent plane at the camera's foot:
            below = np.less(coef[1], f(0.0), out=work.take("below", rs, np.bool_))
            np.divide(-coef[0], coef[1], out=t, where=below)
            settled = newton(coef, t, work)
            mid, half = 0.5 * (self.span[0] + self.span[1]), 0.5 * (self.span[1] - self.span[0])
            s_hit = np.multiply(rs, t, out=work.take("s_hit", rs))
            s_hit += f(s0 - mid)
            good = np.less_equal(np.abs(s_hit, out=s_hit), f(half), out=below)
            settled &= np.greater(t, f(0.0), out=work.take("ahead", rs, np.bool_))
            good &= settled
            # Settled outside the span: a miss. Not settled (grazing rays, rays the tangent
            # plane misses but rising ground may not): bracketed, if the ray can run from
            # above the ground into it within the span.
            loose = np.isfinite(rz, out=work.take("ahead", rs, np.bool_))
            loose &= np.logical_not(settled, out=settled)
            rest = np.flatnonzero(loose)
            np.logical_not(good, out=good)
            t[good] = np.nan
            if rest.size:
                sub = [c if np.ndim(c) == 0 else c[rest] for c in coef]
                rest_rs = rs[rest]
                near = ~stays_above(sub, rest_rs, self.span[0] - s0, self.span[1] - s0)
                rest, rest_rs = rest[near], rest_rs[near]
                if rest.size:
                    sub = [c if np.ndim(c) == 0 else c[near] for c in sub]
                    t[rest] = self._bracketed(sub, rest_rs, s0)
        return t

    def _ray_polynomial(
        self,
        s0: float,
        l0: float,
        oz: float,
        rx: Floats,
        ry: Floats,
        rz: Floats,
        work: Scratch,
    ) -> tuple[Floats, list[Floats]]:
        """Return each ray's s rate and F(t)'s ascending coefficients (a scalar, then (N,)).

        Each coefficient is one combination of the ray's ground-frame components (and a
        power of its s rate), never its s and l rates first.
        """
        f = rx.dtype.type
        cs, sn = self._axes()
        hk = _taylor(self.height, s0)
        ck = _taylor(self.cross, s0)
        degree = max(len(hk) - 1, len(ck), 1)
        tmp = work.take("tmp", rx)
        rs = rx if (cs, sn) == (1.0, 0.0) else combine(rx, ry, cs, sn, work.take("rs", rx), tmp)
        # h(s0 + rs t) = sum_k hk[k] rs^k t^k; c(s) l = sum_k ck[k] rs^k t^k (l0 + rl t).
        # So the t^k coefficient is -rs^(k-1) (rs (hk[k] + ck[k] l0) + ck[k-1] rl), k >= 1
        # (plus rz for k = 1), with rs = cs rx + sn ry and rl = cs ry - sn rx.
        coef: list[Floats] = [np.asarray(f(oz - hk[0] - ck[0] * l0))]
        power: Floats | None = None  # rs^(k-1)
        for k in range(1, degree + 1):
            a, b = -(_at(hk, k) + _at(ck, k) * l0), -_at(ck, k - 1)
            term = combine(rx, ry, a * cs - b * sn, a * sn + b * cs, work.take(f"c{k}", rx), tmp)
            if k == 1:
                term += rz
            else:
                if power is None:
                    power = rs
                elif power is rs:
                    power = np.multiply(rs, rs, out=work.take("power", rx))
                else:
                    power *= rs
                term *= power
            coef.append(term)
        return rs, coef

    def _bracketed(self, coef: list[Floats], rs: Floats, s0: float) -> Floats:
        """Return a root in the span of each ray's F by bracketed Newton (see the module).

        A ray has one when it is above the ground where it enters the span ahead and below
        it where it leaves; a ray that only dips under a crest and out again is a miss.
        """
        f = rs.dtype.type
        lo_s, hi_s = self.span
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            # Search t where s(t) is in the span and t > 0.
            t_a = (f(lo_s - s0)) / rs
            t_b = (f(hi_s - s0)) / rs
            t_end = np.where(rs > 0, t_b, t_a)
            t_end[~np.isfinite(t_end)] = f(1e6)
            t_start = np.maximum(np.where(rs > 0, t_a, t_b), f(0.0))
            t_start[~np.isfinite(t_start)] = f(0.0)
            t_end[~(t_end > t_start)] = np.nan  # the ray never runs over the span ahead
            ok = eval_poly(coef, t_start)[0] > 0
            hi = np.where(eval_poly(coef, t_end)[0] < 0, t_end, np.nan)
            # A ray above the ground at the end of its stretch may have dipped under a crest
            # on the way: the first of a few samples below the ground brackets that dip.
            for frac in np.linspace(0.0, 1.0, PROBES + 2)[-2:0:-1]:
                probe = t_start + f(frac) * (t_end - t_start)
                np.copyto(hi, probe, where=eval_poly(coef, probe)[0] < 0)
            ok &= np.isfinite(hi)
            out = np.full_like(rs, np.nan)
            idx = np.flatnonzero(ok)
            if not idx.size:
                return out
            ok_idx = idx
            coef = coef_all = [c if np.ndim(c) == 0 else c[idx] for c in coef]
            lo, hi = t_start[idx], hi[idx]
            t = f(0.5) * (lo + hi)
            for _ in range(SAFE_STEPS):
                value, slope = eval_poly(coef, t)
                above = value > 0
                np.copyto(lo, t, where=above)
                np.copyto(hi, t, where=~above)
                new = t - value / slope
                bad = ~(new >= lo) | ~(new <= hi)
                np.copyto(new, f(0.5) * (lo + hi), where=bad)
                moved = np.abs(new - t) > f(TOLERANCE) * np.maximum(new, f(1.0))
                t = new
                out[idx] = t
                if not moved.any():
                    break
                keep = np.flatnonzero(moved)  # the rays still moving go on alone
                idx, t, lo, hi = idx[keep], t[keep], lo[keep], hi[keep]
                coef = [c if np.ndim(c) == 0 else c[keep] for c in coef]
            good = np.abs(eval_poly(coef_all, out[ok_idx])[0]) <= f(1e-4)
            out[ok_idx[~good]] = np.nan
        return out


def _at(coef: list[float], k: int) -> float:
    """Return coef[k], 0 past the end."""
    return coef[k] if k < len(coef) else 0.0


def _taylor(coef: tuple[float, ...], at: float) -> list[float]:
    """Return the ascending coefficients of p(at + u) in u."""
    p = np.polynomial.Polynomial(coef)
    out, k_fact = [], 1.0
    for k in range(len(coef)):
        out.append(float(p(at)) / k_fact)
        p = p.deriv()
        k_fact *= k + 1
    return out


def _deriv(coef: tuple[float, ...]) -> tuple[float, ...]:
    """Return the ascending coefficients of a polynomial's derivative."""
    return tuple(k * c for k, c in enumerate(coef))[1:] or (0.0,)
