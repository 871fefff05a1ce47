"""Vectorised Newton steps on per-ray polynomials, and the work arrays they reuse.

Every ray has its own polynomial F(t) (ascending coefficients: a scalar, then one array
entry per ray); `newton` runs Newton's method on all of them at once from a start per ray,
dropping each ray from the later steps once it has settled. `Scratch` holds the full-size
temporaries between frames (see there why). Used by `autolabel.field.terrain`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Floats = NDArray[np.floating]

TOLERANCE = 1e-6
"""Newton stops when no ray's hit moves by more than this fraction of its distance (or of
1 ray length, nearer): 10 um at 10 m, a few float32 steps."""
ASYMPTOTIC = 1e-3
"""A relative step at most this is taken to be in Newton's quadratic convergence."""
FAST_STEPS = 6
"""Plain Newton steps over every ray before the bracketed finish of the rays still moving."""


def newton(coef: list[Floats], t: Floats, work: Scratch) -> NDArray[np.bool_]:
    """Run plain Newton steps on every ray in place; return where each one has settled.

    A ray has settled when its last step moved it by at most `TOLERANCE` of its distance, or
    when the next step would, by the quadratic convergence of its last two steps (so most
    rays stop after two steps; the later ones run on the others only). A linear F (a plane)
    is solved by its start: no step.
    """
    f = t.dtype.type
    settled = work.take("settled", t, np.bool_)
    if len(coef) == 2:
        return np.isfinite(t, out=settled)
    settled[...] = False
    active: NDArray[np.intp] | None = None  # the rays of `sub` and `tt`; None: all
    sub, tt, prev = coef, t, t
    for k in range(FAST_STEPS):
        if active is None:  # the whole array: into the scratch's buffers
            step, slope = work.take(f"step{k}", t), work.take("slope", t)
            eval_poly(sub, tt, step, slope)
        else:
            step, slope = eval_poly(sub, tt)
        step /= slope
        tt -= step
        if active is not None:
            t[active] = tt
        if k == 0:
            prev = step  # (relative to the distance when it is needed, below)
            continue
        np.abs(step, out=step)
        np.maximum(tt, f(1.0), out=slope)
        step /= slope  # this step, relative to the distance
        if active is None:
            np.less_equal(step, f(TOLERANCE), out=settled)
        else:
            settled[active] = step <= f(TOLERANCE)
        moving = np.flatnonzero(step > f(TOLERANCE))  # NaN: neither (no root ahead)
        # Quadratic convergence: the next step is about step^3 / prev^2.
        d, p = step[moving], prev[moving]
        if k == 1:
            p = np.abs(p) / slope[moving]
        close = (d <= f(ASYMPTOTIC)) & (d * d * d <= f(TOLERANCE) * p * p)
        settled[moving[close] if active is None else active[moving[close]]] = True
        keep = moving[~close]
        if not keep.size:
            break
        active = keep if active is None else active[keep]
        sub = [c if np.ndim(c) == 0 else c[keep] for c in sub]
        tt, prev = tt[keep], d[~close]
    return settled


def eval_poly(
    coef: list[Floats], t: Floats, value: Floats | None = None, slope: Floats | None = None
) -> tuple[Floats, Floats]:
    """Return F(t) and F'(t) of per-ray ascending coefficients (Horner; into the buffers).

    `coef` has at least two terms; only the first may be a scalar.
    """
    value = np.multiply(coef[-1], t, out=value)
    value += coef[-2]
    if len(coef) == 2:
        if slope is None:
            return value, np.array(np.broadcast_to(coef[-1], t.shape))
        slope[...] = coef[-1]
        return value, slope
    slope = np.multiply(coef[-1], t, out=slope)
    slope += value
    for i, c in enumerate(coef[-3::-1]):
        if i:
            slope *= t
            slope += value
        value *= t
        value += c
    return value, slope


def combine(x: Floats, y: Floats, a: float, b: float, out: Floats, tmp: Floats) -> Floats:
    """Return a x + b y in `out` (a zero factor costs nothing; `tmp` is overwritten)."""
    f = x.dtype.type
    if b == 0.0:
        return np.multiply(x, f(a), out=out)
    np.multiply(y, f(b), out=out)
    if a != 0.0:
        out += np.multiply(x, f(a), out=tmp)
    return out


def stays_above(coef: list[Floats], rate: Floats, lo: float, hi: float) -> NDArray[np.bool_]:
    """True for rays whose F cannot reach 0 before they leave the interval [lo, hi] ahead.

    Each ray's coordinate moves by `rate` per unit of t from 0 (inside the interval); for
    0 <= t <= T (where it leaves), F(t) >= c0 + sum over k of min(c_k, 0) T^k: if that is
    above 0, the ray has no root there.
    """
    f = rate.dtype.type
    ahead = np.where(rate > 0, f(hi), f(lo))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        reach = np.abs(ahead / rate)
        reach[~np.isfinite(reach)] = f(1e6)
        bound = np.zeros_like(rate)
        power = np.ones_like(rate)
        for c in coef[1:]:
            power *= reach
            bound += np.minimum(c, f(0.0)) * power
        bound += coef[0]
    return bound > 0


class Scratch:
    """Work arrays reused by name, so repeated frames do not allocate their temporaries anew.

    A frame's temporaries are tens of megabytes; allocated each frame, the allocator may give
    them back to the system between frames and every page faults in again (in the project
    stage, 6,700-9,500 minor faults a terrain frame). Not thread-safe: one per projector.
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
