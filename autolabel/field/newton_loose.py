"""The rays `autolabel.field.newton`'s vectorised pass leaves loose, solved in float64.

A loose ray (grazing a crest, missed by the tangent plane) takes `FAST_STEPS` Newton steps
from the tangent plane's hit, stopping at the first step that settles; one that does not
settle ahead of the camera takes a bracketed Newton, unless a bound on F shows it stays
above the ground over the span. The loose rays of an F of degree `DEGREE` at most take their
Newton steps together (`_fast_steps`: a fixed count, a settled ray frozen, no branch, so the
compiler vectorises it), the few left one by one (`_bracketed`); each ray's arithmetic is
the one-by-one loop's (`_one_ray`), step for step. Compiled by `newton` (numba).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Floats = NDArray[np.floating]
F64 = NDArray[np.float64]
Coefficients = F64 | tuple[float, ...]
"""F's coefficients, ascending: an array, or a tuple in registers (`_fast_steps`)."""

TOLERANCE = 1e-6
"""A ray has settled when its last Newton step moved it by at most this fraction of its
distance (or of 1 ray length, nearer): 10 um at 10 m."""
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
BLOCK = 256
"""Rays tested together for a loose one among them (`_loose`)."""


def loose_pass(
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
    """Solve the loose rays (t = -1; `every`: all rays, of any degree), their offsets too."""
    rays = np.arange(len(x)) if every else _loose(row)
    t = np.empty(len(rays))
    start = np.empty(len(rays))
    done = np.zeros(len(rays), np.bool_)
    if not every:  # F of degree DEGREE: all loose rays at once but for their bracketed finish
        _fast_steps(x, y, z, frame, c0, s0, lo, hi, rays, t, start, done)
    for j in range(len(rays)):
        i = rays[j]
        if not done[j]:
            rs = _coefficients(x[i], y[i], z[i], frame, c0, coef)
            t[j] = _one_ray(coef, rs, s0, lo, hi) if every else _safe(coef, start[j], t[j])
        row[i] = t[j]
        gx[i] = t[j] * (frame[-2, 0] * x[i] + frame[-2, 1] * y[i] + frame[-2, 2] * z[i])
        gy[i] = t[j] * (frame[-1, 0] * x[i] + frame[-1, 1] * y[i] + frame[-1, 2] * z[i])


def _loose(row: Floats) -> NDArray[np.intp]:
    """Return ``np.flatnonzero(row < 0)``, looking only into the blocks that hold one.

    The loose rays are few and, the rays sorted by how steeply they look down, clustered:
    a vectorised test per block of `BLOCK` rays finds the blocks (numba's flatnonzero took
    0.4 ms over a frame's rays).
    """
    n = len(row)
    full = n // BLOCK
    counts = np.empty(full + 1, np.int64)
    for b in range(full):
        count = 0
        for k in range(BLOCK):  # a fixed count: the compiler vectorises it
            count += row[b * BLOCK + k] < 0.0
        counts[b] = count
    tail = 0
    for i in range(full * BLOCK, n):
        tail += row[i] < 0.0
    counts[full] = tail
    out = np.empty(counts.sum(), np.intp)
    j = 0
    for m in np.flatnonzero(counts):
        first = int(m) * BLOCK
        for i in range(first, min(n, first + BLOCK)):
            if row[i] < 0.0:
                out[j] = i
                j += 1
    return out


def _coefficients(xi: float, yi: float, zi: float, frame: F64, c0: float, coef: F64) -> float:
    """Fill `coef` with one ray's F (ascending) and return its rate along the row."""
    rs = frame[0, 0] * xi + frame[0, 1] * yi + frame[0, 2] * zi
    coef[0] = c0
    power = -1.0
    for k in range(1, len(coef)):
        coef[k] = power * (frame[k, 0] * xi + frame[k, 1] * yi + frame[k, 2] * zi)
        power *= rs
    return float(rs)


def _fast_steps(
    x: Floats,
    y: Floats,
    z: Floats,
    frame: F64,
    c0: float,
    s0: float,
    lo: float,
    hi: float,
    rays: NDArray[np.intp],
    t: F64,
    start: F64,
    done: NDArray[np.bool_],
) -> None:
    """`_one_ray` on rays of a degree-4 F but for the bracketed steps: t where it is `done`.

    Every ray takes all `FAST_STEPS` (one that settled, or left the numbers, keeps its t)
    and has its stretch probed (`_stretch`); a ray neither settles nor shows to miss is left
    with its bracket (start, t).
    """
    # In registers: the stores to t might alias the frame.
    a0, a1, a2 = frame[0, 0], frame[0, 1], frame[0, 2]
    u0, u1, u2 = frame[1, 0], frame[1, 1], frame[1, 2]
    v0, v1, v2 = frame[2, 0], frame[2, 1], frame[2, 2]
    w0, w1, w2 = frame[3, 0], frame[3, 1], frame[3, 2]
    q0, q1, q2 = frame[4, 0], frame[4, 1], frame[4, 2]
    xs, ys, zs = x[rays], y[rays], z[rays]  # contiguous: the compiler vectorises no gather
    for j in range(len(rays)):
        xi, yi, zi = xs[j], ys[j], zs[j]
        rs = a0 * xi + a1 * yi + a2 * zi
        power = -1.0
        c1 = power * (u0 * xi + u1 * yi + u2 * zi)
        power *= rs
        c2 = power * (v0 * xi + v1 * yi + v2 * zi)
        power *= rs
        c3 = power * (w0 * xi + w1 * yi + w2 * zi)
        power *= rs
        c4 = power * (q0 * xi + q1 * yi + q2 * zi)
        coef = (c0, c1, c2, c3, c4)
        now = -c0 / c1 if c1 < 0.0 else np.nan
        going = not math.isnan(now)
        found, hit = False, np.nan
        for _ in range(FAST_STEPS):
            value, slope = _poly(coef, now)
            step = value / slope
            new = now - step
            # Bitwise, not `and`: no branch for the compiler to keep.
            settled = abs(step) <= TOLERANCE * max(new, 1.0)
            ahead = going & settled & (new > 0.0)
            s = s0 + rs * new
            hit = (new if (lo <= s) & (s <= hi) else np.nan) if ahead else hit
            found = found | ahead
            now = new if going else now
            going = going & (not settled) & (not math.isnan(new))
        t_start, t_hi = _stretch(coef, rs, s0, lo, hi)
        t[j] = hit if found else t_hi
        start[j] = t_start
        done[j] = found | math.isnan(t_hi)


def _one_ray(coef: Coefficients, rs: float, s0: float, lo: float, hi: float) -> float:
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
    return _bracketed(coef, rs, s0, lo, hi)


def _bracketed(coef: Coefficients, rs: float, s0: float, lo: float, hi: float) -> float:
    """Return the first root of F in the span of a ray Newton did not settle ahead (or NaN)."""
    t_start, t_hi = _stretch(coef, rs, s0, lo, hi)
    return np.nan if math.isnan(t_hi) else _safe(coef, t_start, t_hi)


def _stretch(coef: Coefficients, rs: float, s0: float, lo: float, hi: float) -> tuple[float, float]:
    """Return where a ray's stretch over the span starts, and a t below the ground on it.

    NaN for the latter where there is none: the ray stays above the ground (or is a NaN ray,
    outside the lens, or never runs over the span ahead). No branch (`_fast_steps`).
    """
    t_a, t_b = (lo - s0) / rs, (hi - s0) / rs
    t_end = t_b if rs > 0.0 else t_a
    t_end = t_end if math.isfinite(t_end) else FAR_T
    t_start = t_a if rs > 0.0 else t_b
    t_start = t_start if (t_start >= 0.0) & math.isfinite(t_start) else 0.0
    # F at most its positive part of the constant plus its negative terms: above 0 over the
    # whole stretch, the ray cannot reach the ground.
    bound, power = coef[0], 1.0
    for k in range(1, len(coef)):
        power *= t_end
        bound += min(coef[k], 0.0) * power
    # Above the ground at the end of its stretch, a ray may have dipped under a crest on the
    # way: the first of a few samples below the ground brackets that dip.
    t_hi = t_end if _poly(coef, t_end)[0] < 0.0 else np.nan
    for m in range(PROBES, 0, -1):
        probe = t_start + (m / (PROBES + 1)) * (t_end - t_start)
        t_hi = probe if _poly(coef, probe)[0] < 0.0 else t_hi
    open_ = math.isfinite(coef[1]) & (t_end > t_start) & (not bound > 0.0)
    open_ = open_ & (_poly(coef, t_start)[0] > 0.0)
    return t_start, (t_hi if open_ else np.nan)


def _safe(coef: Coefficients, t_lo: float, t_hi: float) -> float:
    """Return the root of F between t_lo (above the ground) and t_hi (below): bracketed Newton."""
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


def _poly(coef: Coefficients, t: float) -> tuple[float, float]:
    """Return F(t) and F'(t) (Horner) of ascending coefficients."""
    value, slope = coef[-1], 0.0
    for k in range(len(coef) - 2, -1, -1):
        slope = slope * t + value
        value = value * t + coef[k]
    return value, slope


INLINED = ("_poly", "_stretch")
"""The helpers `newton` compiles inlined into their callers (the vectorised loop's)."""
COMPILED: tuple[str, ...] = ("_safe", "_bracketed", "_one_ray", "_coefficients", "_fast_steps")
COMPILED += ("_loose", "loose_pass")
"""The functions `newton` compiles after them (each calls the others by name)."""
