"""Ground that is not flat: a smooth surface along the row, and where a camera ray meets it.

A `Terrain` is the ground of one frame in that frame's ground frame (z up, z = 0 at the
robot base's ground point): along the row direction `s` and across it `l` (left, from the
base), its height is ``f(s, l) = h(s) + c(s) l``, `h` (the profile) and `c` (the
cross-slope) polynomials, over the span of s the surface was built for (the look-ahead).

A ray ``p(t) = o + t r`` meets it where ``F(t) = o_z + t r_z - f(s(t), l(t)) = 0``. `s` and
`l` are linear in `t`, so F is a polynomial in t for each ray, whose coefficients are a few
multiply-adds per ray from the Taylor coefficients of h and c at the camera's foot
(`Terrain.intersect`). Newton's method on it starts at the hit of the tangent plane there:
three steps settle almost every ray; the few left (grazing rays past a crest, rays the
tangent plane misses) take more and then a bracketed Newton, unless a bound on F shows they
stay above the ground over the span. All of it is one compiled pass per ray
(`autolabel.field.newton`). Hits outside the span are misses (background: the span covers
the look-ahead). A plane is a `Terrain` with a linear profile and a constant cross-slope.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.field.newton import first_hits
from autolabel.field.scratch import Scratch

F64 = NDArray[np.float64]
Floats = NDArray[np.floating]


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

        The surfaces differ only in F's constant term (a canopy's top and the ground under
        it: one kernel call, two solutions).
        """
        work = scratch or Scratch()
        rays = _rays(rx, ry, rz)
        out = work.take2("t", len(lifts), rays[0])
        offsets = work.take2("offsets", 2, rays[0])
        self._solve(origin, rays, np.eye(3), lifts, out, (offsets[0], offsets[1]), keep=False)
        return list(out)

    def hit_offsets(
        self,
        origin: F64,
        rotation: F64,
        rays: tuple[Floats, Floats, Floats],
        out: tuple[Floats, Floats],
        scratch: Scratch | None = None,
    ) -> tuple[Floats, Floats]:
        """Fill `out` with each ray's hit (x, y) less the origin's (NaN: none in the span).

        The rays (N,) are given in another frame, which `rotation` (3, 3) turns into the
        ground frame (the projector's reference frame: the rotation costs nothing here);
        `out` is of their type (float32 if all three are).
        """
        work = scratch or Scratch()
        rays = _rays(*rays)
        self._solve(origin, rays, rotation, (0.0,), work.take2("t", 1, rays[0]), out)
        return out

    def _solve(
        self,
        origin: F64,
        rays: tuple[Floats, Floats, Floats],
        rotation: F64,
        lifts: tuple[float, ...],
        out: Floats,
        offsets: tuple[Floats, Floats],
        keep: bool = True,
    ) -> None:
        """Form the rays' polynomials from the Taylor coefficients at the origin; solve."""
        axis, weights, base, s0 = self.polynomial(origin)
        constants = np.array([base - lift for lift in lifts])
        first_hits(rays, rotation, axis, weights, constants, s0, self.span, out, offsets, keep)

    def polynomial(self, origin: F64) -> tuple[tuple[float, float], F64, float, float]:
        """Return the row axis, the weights of F's t^k terms, F's constant and the origin's s.

        See `autolabel.field.newton.first_hits` for the weights (D + 1, 2); the constant is
        the origin's height over the ground.
        """
        cs, sn = self._axes()
        ox, oy, oz = (float(v) for v in origin)
        s0 = cs * (ox - self.origin[0]) + sn * (oy - self.origin[1])
        l0 = -sn * (ox - self.origin[0]) + cs * (oy - self.origin[1])
        hk = _taylor(self.height, s0)
        ck = _taylor(self.cross, s0)
        # h(s0 + rs t) = sum_k hk[k] rs^k t^k; c(s) l = sum_k ck[k] rs^k t^k (l0 + rl t).
        # So the t^k coefficient is -rs^(k-1) (rs (hk[k] + ck[k] l0) + ck[k-1] rl), k >= 1
        # (plus rz for k = 1), with rs = cs rx + sn ry and rl = cs ry - sn rx: a weighted
        # sum of rx and ry times rs^(k-1).
        degree = max(len(hk) - 1, len(ck), 1)
        weights = np.zeros((degree + 1, 2))
        for k in range(1, degree + 1):
            a, b = _at(hk, k) + _at(ck, k) * l0, _at(ck, k - 1)
            weights[k] = (a * cs - b * sn, a * sn + b * cs)
        return (cs, sn), weights, oz - hk[0] - ck[0] * l0, s0


def ground_t(terrain: Terrain | None, origin: F64, rx: Floats, ry: Floats, rz: Floats) -> F64:
    """Return each ray's parameter t at the ground, float64 (NaN: none).

    The ground is `terrain`, or the plane z = 0 when it is None (rays not pointing down by
    more than 1e-9 miss it); `origin` above it, the rays (N,) as `Terrain.intersect` takes
    them.
    """
    if terrain is not None:
        return np.asarray(terrain.intersect(origin, rx, ry, rz), np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.asarray(rz) < -1e-9, -origin[2] / np.asarray(rz), np.nan)


def _rays(rx: Floats, ry: Floats, rz: Floats) -> tuple[Floats, Floats, Floats]:
    """Return the ray components as contiguous arrays of one type (float32 if all are)."""
    single = all(np.asarray(r).dtype == np.float32 for r in (rx, ry, rz))
    kind = np.float32 if single else np.float64
    x, y, z = (np.ascontiguousarray(r, kind) for r in (rx, ry, rz))
    return x, y, z  # type: ignore[return-value]


def _at(coef: list[float], k: int) -> float:
    """Return coef[k], 0 past the end."""
    return coef[k] if k < len(coef) else 0.0


def _taylor(coef: tuple[float, ...], at: float) -> list[float]:
    """Return the ascending coefficients of p(at + u) in u.

    In plain floats (numpy's polynomials cost a frame some 0.1 ms), operation for operation
    numpy's `polyval` of each derivative (`polyder`) divided by k!.
    """
    c = [float(v) for v in coef]
    out, k_fact = [], 1.0
    for k in range(len(coef)):
        value = c[-1] + at * 0
        for i in range(2, len(c) + 1):
            value = c[-i] + value * at
        out.append(value / k_fact)
        c = [j * c[j] for j in range(1, len(c))] or [0.0]
        k_fact *= k + 1
    return out


def _deriv(coef: tuple[float, ...]) -> tuple[float, ...]:
    """Return the ascending coefficients of a polynomial's derivative."""
    return tuple(k * c for k, c in enumerate(coef))[1:] or (0.0,)
