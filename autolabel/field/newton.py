"""Where rays meet a smooth ground: a compiled Newton solve per ray, and reusable work arrays.

Each ray's F(t) (see `autolabel.field.terrain`) has coefficients linear in its components
times a power of its rate along the row. `first_hits` forms and solves them per ray in one
compiled pass (numba), in registers (numpy spent some 90 passes over whole arrays): `STEPS`
Newton steps from the tangent plane's hit on every ray, without a branch, so the compiler
vectorises it (in the rays' type: float32 rays take 16 lanes of AVX-512). The rays it leaves
unsettled (grazing a crest, missed by the tangent plane, or F of a degree above `DEGREE`)
take a per-ray loop in float64: `FAST_STEPS` Newton steps, then a bracketed Newton, unless a
bound on F shows the ray stays above the ground over the span. Compiled on first use and
cached on disk (`cache=True`: beside this file, else in the user's cache directory;
`NUMBA_CACHE_DIR` overrides). `Scratch` keeps full-size outputs between frames.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

Floats = NDArray[np.floating]
F64 = NDArray[np.float64]

TOLERANCE = 1e-6
"""A ray has settled when its last Newton step moved it by at most this fraction of its
distance (or of 1 ray length, nearer): 10 um at 10 m."""
STEPS = 3
"""Newton steps of the vectorised pass, on every ray (the third shows the second settled)."""
FAST_STEPS = 6
"""Plain Newton steps of an unsettled ray before its bracketed finish."""
DEGREE = 4
"""Highest degree of F the vectorised pass takes (its coefficients padded with zeros)."""
PROBES = 4
"""Samples along a ray's stretch over the span that look for a dip under a crest."""
SAFE_STEPS = 40
"""Bracketed steps at most; a ray still moving after them is a miss (background)."""
FAR_T = 1e6
"""The ray parameter standing in for 'never leaves the span' (a ray along its width)."""


def first_hits(
    rays: tuple[Floats, Floats, Floats],
    rotation: F64,
    axis: tuple[float, float],
    weights: F64,
    constants: F64,
    s0: float,
    span: tuple[float, float],
    out: Floats,
    offsets: tuple[Floats, Floats],
) -> None:
    """Fill `out` (L, N) with each ray's first t where F = 0 in the span (NaN: none).

    Args:
        rays: (N,) x, y, z of the ray directions in some frame (float32 or float64, all one).
        rotation: (3, 3) from that frame into the ground frame (folded into the weights).
        axis: (cos, sin) of the row direction s in the ground frame.
        weights: (D + 1, 2): F's t^k coefficient is ``-rs^(k-1) (w_k0 x + w_k1 y)`` for k >= 1
            (plus z for k = 1), of the ground-frame ray (x, y, z), rs = cos x + sin y its
            rate along s; row 0 is unused.
        constants: (L,) F's constant term, one per surface (a canopy's top, the ground).
        s0: The origin's s, m.
        span: (s_lo, s_hi) where the surface holds, m.
        out: (L, N) of the rays' dtype.
        offsets: (N,) x and y to fill with the first surface's hits' ground-frame offsets
            from the origin (t times the ray's).
    """
    r = np.asarray(rotation, np.float64)
    # Per ray: rs, then F's t^k weights (k = 1 .. D, at least DEGREE), then ground x and y.
    frame = np.zeros((max(len(weights), DEGREE + 1) + 2, 3))
    frame[0] = axis[0] * r[0] + axis[1] * r[1]
    for k in range(1, len(weights)):
        frame[k] = weights[k, 0] * r[0] + weights[k, 1] * r[1]
    frame[1] -= r[2]
    frame[-2:] = r[:2]
    fast = len(weights) <= DEGREE + 1
    _compiled()(*rays, frame, np.asarray(constants, np.float64), s0, *span, fast, out, *offsets)


def _solve_all(
    x: Floats,
    y: Floats,
    z: Floats,
    frame: F64,
    constants: F64,
    s0: float,
    lo: float,
    hi: float,
    fast: bool,
    out: Floats,
    gx: Floats,
    gy: Floats,
) -> None:
    """The kernel of `first_hits`: per constant, a vectorised pass, then the loose rays.

    `frame` rows: the rays' rs weights, F's t^k weights for k = 1 .. D, the ground x and y.
    """
    degree = len(frame) - 3
    coef = np.empty(degree + 1)
    # The vectorised pass's scalars, in the rays' type (float32 rays: twice the lanes).
    par = np.empty(35, x.dtype)
    par[:15] = frame[:5].ravel()
    par[15:21] = frame[-2:].ravel()
    par[22:28] = s0 - 0.5 * (lo + hi), 0.5 * (hi - lo), hi - s0, lo - s0, TOLERANCE, FAR_T
    par[28:] = 0.0, 1.0, 2.0, 3.0, 4.0, np.nan, -1.0
    for j in range(len(constants) - 1, -1, -1):  # the first last: its offsets stay
        c0 = constants[j]
        row = out[j]
        if fast:
            par[21] = c0
            _vector_pass(x, y, z, par, row, gx, gy)
        _loose_pass(x, y, z, frame, c0, s0, lo, hi, not fast, coef, row, gx, gy)


def _loose_pass(
    x: Floats,
    y: Floats,
    z: Floats,
    frame: F64,
    c0: float,
    s0: float,
    lo: float,
    hi: float,
    every: bool,
    coef: F64,
    row: Floats,
    gx: Floats,
    gy: Floats,
) -> None:
    """Solve the loose rays (t = -1; `every`: all rays) one by one (`_one_ray`)."""
    for i in np.arange(len(x)) if every else np.flatnonzero(row < 0.0):
        rs = frame[0, 0] * x[i] + frame[0, 1] * y[i] + frame[0, 2] * z[i]
        coef[0] = c0
        power = -1.0
        for k in range(1, len(coef)):
            coef[k] = power * (frame[k, 0] * x[i] + frame[k, 1] * y[i] + frame[k, 2] * z[i])
            power *= rs
        t = _one_ray(coef, rs, s0, lo, hi)
        row[i] = t
        gx[i] = t * (frame[-2, 0] * x[i] + frame[-2, 1] * y[i] + frame[-2, 2] * z[i])
        gy[i] = t * (frame[-1, 0] * x[i] + frame[-1, 1] * y[i] + frame[-1, 2] * z[i])


def _vector_pass(
    x: Floats, y: Floats, z: Floats, k: Floats, row: Floats, gx: Floats, gy: Floats
) -> None:
    """`STEPS` Newton steps on every ray: t, NaN, or -1 (loose); the hits' offsets into gx, gy.

    No branch: a conditional store of the offsets kept the compiler from vectorising it.
    """
    a0, a1, a2 = k[0], k[1], k[2]
    u0, u1, u2, v0, v1, v2 = k[3], k[4], k[5], k[6], k[7], k[8]
    w0, w1, w2, q0, q1, q2 = k[9], k[10], k[11], k[12], k[13], k[14]
    e0, e1, e2, f0, f1, f2 = k[15], k[16], k[17], k[18], k[19], k[20]
    c0, off, half, ahead, behind, tol, far = k[21], k[22], k[23], k[24], k[25], k[26], k[27]
    zero, one, two, three, four, nan, loose = k[28], k[29], k[30], k[31], k[32], k[33], k[34]
    for i in range(len(x)):
        xi, yi, zi = x[i], y[i], z[i]
        rs = a0 * xi + a1 * yi + a2 * zi
        c1 = -(u0 * xi + u1 * yi + u2 * zi)
        c2 = -rs * (v0 * xi + v1 * yi + v2 * zi)
        c3 = -rs * rs * (w0 * xi + w1 * yi + w2 * zi)
        c4 = -rs * rs * rs * (q0 * xi + q1 * yi + q2 * zi)
        t = -c0 / c1 if c1 < zero else nan
        step = zero
        for _ in range(STEPS):
            value = (((c4 * t + c3) * t + c2) * t + c1) * t + c0
            slope = ((four * c4 * t + three * c3) * t + two * c2) * t + c1
            step = value / slope
            t -= step
        settled = (abs(step) <= tol * max(t, one)) and t > zero
        inside = abs(off + rs * t) <= half
        # Not settled: F's lowest bound over the ray's stretch ahead in the span; above 0,
        # the ray stays above the ground (a miss), else it is loose (-1, for the loop after).
        reach = abs((ahead if rs > zero else behind) / rs)
        reach = reach if reach < far else far
        low = min(c3, zero) + reach * min(c4, zero)
        low = min(c1, zero) + reach * (min(c2, zero) + reach * low)
        miss = c0 + reach * low > zero
        t = (t if inside else nan) if settled else (nan if miss else loose)
        row[i] = t
        gx[i] = t * (e0 * xi + e1 * yi + e2 * zi)
        gy[i] = t * (f0 * xi + f1 * yi + f2 * zi)


def _one_ray(coef: NDArray[np.float64], rs: float, s0: float, lo: float, hi: float) -> float:
    """Return one ray's first root of F in the span: Newton, then bracketed (see the module)."""
    t = -coef[0] / coef[1] if coef[1] < 0.0 else np.nan
    if not math.isnan(t):
        for _ in range(FAST_STEPS):
            value, slope = _poly(coef, t)
            step = value / slope
            t -= step
            if abs(step) <= TOLERANCE * max(t, 1.0):
                if t > 0.0:
                    return t if lo <= s0 + rs * t <= hi else np.nan
                break
            if math.isnan(t):
                break
    if not math.isfinite(coef[1]):
        return np.nan  # a NaN ray (outside the lens)
    t_a, t_b = (lo - s0) / rs, (hi - s0) / rs
    t_end = t_b if rs > 0.0 else t_a
    if not math.isfinite(t_end):
        t_end = FAR_T
    t_start = t_a if rs > 0.0 else t_b
    if not (t_start >= 0.0 and math.isfinite(t_start)):
        t_start = 0.0
    if not t_end > t_start:
        return np.nan  # the ray never runs over the span ahead
    # F at most its positive part of the constant plus its negative terms: above 0 over the
    # whole stretch, the ray cannot reach the ground.
    bound, power = coef[0], 1.0
    for k in range(1, len(coef)):
        power *= t_end
        bound += min(coef[k], 0.0) * power
    if bound > 0.0 or not _poly(coef, t_start)[0] > 0.0:
        return np.nan
    # Above the ground at the end of its stretch, a ray may have dipped under a crest on the
    # way: the first of a few samples below the ground brackets that dip.
    t_hi = t_end if _poly(coef, t_end)[0] < 0.0 else np.nan
    for m in range(PROBES, 0, -1):
        probe = t_start + (m / (PROBES + 1)) * (t_end - t_start)
        if _poly(coef, probe)[0] < 0.0:
            t_hi = probe
    if math.isnan(t_hi):
        return np.nan
    t_lo = t_start
    t = 0.5 * (t_lo + t_hi)
    for _ in range(SAFE_STEPS):
        value, slope = _poly(coef, t)
        if value > 0.0:
            t_lo = t
        else:
            t_hi = t
        new = t - value / slope
        if not (t_lo <= new <= t_hi):
            new = 0.5 * (t_lo + t_hi)
        moved = abs(new - t) > TOLERANCE * max(new, 1.0)
        t = new
        if not moved:
            break
    return t if abs(_poly(coef, t)[0]) <= 1e-4 else np.nan


def _poly(coef: NDArray[np.float64], t: float) -> tuple[float, float]:
    """Return F(t) and F'(t) (Horner) of ascending coefficients."""
    value, slope = coef[-1], 0.0
    for k in range(len(coef) - 2, -1, -1):
        slope = slope * t + value
        value = value * t + coef[k]
    return value, slope


@functools.cache
def _compiled() -> Any:
    """Return the compiled kernel, its helpers compiled first (numba is imported here).

    numba costs a process 0.3-0.4 s CPU to import: only processes that meet a terrain pay
    it. The helpers are rebound to their compiled versions, which the kernel calls by name.
    """
    import numba

    jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    names = globals()
    for name in ("_poly", "_one_ray", "_vector_pass", "_loose_pass"):
        names[name] = jit(names[name])
    return jit(_solve_all)


class Scratch:
    """Work arrays reused by name, so repeated frames do not allocate their outputs anew.

    A frame's arrays are megabytes; allocated each frame, the allocator may give them back to
    the system between frames and every page faults in again (in the project stage, 6,700-9,500
    minor faults a terrain frame before). Not thread-safe: one per projector.
    """

    def __init__(self) -> None:
        self._arrays: dict[str, NDArray[Any]] = {}

    def take(self, name: str, like: NDArray[Any], dtype: Any = None) -> NDArray[Any]:
        """Return the (uninitialised) array `name` of `like`'s length and dtype (or `dtype`)."""
        kind = np.dtype(like.dtype if dtype is None else dtype)
        n = len(like)
        held = self._arrays.get(name)
        if held is None or held.dtype != kind or len(held) < n:
            held = self._arrays[name] = np.empty(n, kind)
        return held[:n]

    def take2(self, name: str, rows: int, like: NDArray[Any]) -> NDArray[Any]:
        """Return the (uninitialised) (rows, len(like)) array `name` of `like`'s dtype."""
        n = len(like)
        held = self._arrays.get(name)
        if held is None or held.dtype != like.dtype or held.size < rows * n:
            held = self._arrays[name] = np.empty(rows * n, like.dtype)
        return held[: rows * n].reshape(rows, n)
