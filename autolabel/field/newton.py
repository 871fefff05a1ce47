"""Where rays meet a smooth ground: a compiled Newton solve per ray (`first_hits`).

Each ray's F(t) (see `autolabel.field.terrain`) has coefficients linear in its components
times a power of its rate along the row. `first_hits` forms and solves them per ray in one
compiled pass (numba), in registers (numpy spent some 90 passes over whole arrays): `STEPS`
Newton steps from the tangent plane's hit on every ray, without a branch, so the compiler
vectorises it (in the rays' type: float32 rays take 16 lanes of AVX-512). Surfaces that
differ only in F's constant (a canopy's top and the ground under it) are solved two at a
time from one forming of the coefficients (`_pair_pass`). The rays it leaves unsettled
(grazing a crest, missed by the tangent plane, or F of a degree above `DEGREE`) are solved
in float64 after it (`autolabel.field.newton_loose`). Compiled on first use and cached on
disk (`cache=True`: beside this file, else in the user's cache directory; `NUMBA_CACHE_DIR`
overrides).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.field import newton_loose
from autolabel.field.newton_loose import DEGREE, FAR_T, TOLERANCE

Floats = NDArray[np.floating]
F64 = NDArray[np.float64]

STEPS = 3
"""Newton steps of the vectorised pass, on every ray (the third shows the second settled)."""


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
    keep: bool = True,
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
        keep: False: `offsets` are work space only (the surfaces are solved in pairs).
    """
    frame = ray_frame(rotation, axis, weights)
    fast = len(weights) <= DEGREE + 1
    c = np.asarray(constants, np.float64)
    _solve_all(*rays, frame, c, s0, *span, fast, keep, out, *offsets)


def ray_frame(rotation: F64, axis: tuple[float, float], weights: F64) -> F64:
    """Return the weights per ray component (`first_hits`'s args) the passes take (D + 3, 3).

    Rows: the rays' rate along s, F's t^k weights (k = 1 .. D, D at least `DEGREE`), the
    ground x and y.
    """
    r = np.asarray(rotation, np.float64)
    frame = np.zeros((max(len(weights), DEGREE + 1) + 2, 3))
    frame[0] = axis[0] * r[0] + axis[1] * r[1]
    for k in range(1, len(weights)):
        frame[k] = weights[k, 0] * r[0] + weights[k, 1] * r[1]
    frame[1] -= r[2]
    frame[-2:] = r[:2]
    return frame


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
    keep: bool,
    out: Floats,
    gx: Floats,
    gy: Floats,
) -> None:
    """Run the vectorised passes, then each surface's loose rays (`newton_loose`).

    `frame` rows: the rays' rs weights, F's t^k weights for k = 1 .. D, the ground x and y.
    Each pass is called from here (a compiled caller made the pair's pass a quarter slower).
    """
    vector, pair, loose = _compiled()
    coef = np.empty(len(frame) - 2)
    # The vectorised pass's scalars, in the rays' type (float32 rays: twice the lanes).
    par = np.empty(36, x.dtype)
    par[:15] = frame[:5].ravel()
    par[15:21] = frame[-2:].ravel()
    par[22:28] = s0 - 0.5 * (lo + hi), 0.5 * (hi - lo), hi - s0, lo - s0, TOLERANCE, FAR_T
    par[28:35] = 0.0, 1.0, 2.0, 3.0, 4.0, np.nan, -1.0
    j = len(constants) - 1
    while j >= 0:  # the first last: its offsets stay
        if fast and not keep and j >= 1:
            par[21], par[35] = constants[j - 1], constants[j]
            pair(x, y, z, par, out[j - 1], out[j])
            j -= 2
        else:
            par[21] = constants[j]
            if fast:
                vector(x, y, z, par, out[j], gx, gy)
            j -= 1
    for j in range(len(constants) - 1, -1, -1):
        c0 = float(constants[j])
        loose(x, y, z, frame, c0, s0, lo, hi, not fast, coef, out[j], gx, gy)


def _vector_pass(
    x: Floats, y: Floats, z: Floats, k: Floats, row: Floats, gx: Floats, gy: Floats
) -> None:
    """`STEPS` Newton steps on every ray: t, NaN, or -1 (loose); the hits' offsets into gx, gy.

    No branch: a conditional store of the offsets kept the compiler from vectorising it.
    """
    p = _scalars(k)  # in registers: the stores below might alias k
    e0, e1, e2, f0, f1, f2 = p[15], p[16], p[17], p[18], p[19], p[20]
    for i in range(len(x)):
        xi, yi, zi = x[i], y[i], z[i]
        rs, c1, c2, c3, c4, reach, low = _terms(xi, yi, zi, p)
        t = _settle(p[21], rs, c1, c2, c3, c4, reach, low, p)
        row[i] = t
        gx[i] = t * (e0 * xi + e1 * yi + e2 * zi)
        gy[i] = t * (f0 * xi + f1 * yi + f2 * zi)


def _pair_pass(x: Floats, y: Floats, z: Floats, k: Floats, first: Floats, second: Floats) -> None:
    """`_vector_pass` (without the offsets) of two surfaces, F's constants k[21] and k[35]."""
    p = _scalars(k)
    for i in range(len(x)):
        rs, c1, c2, c3, c4, reach, low = _terms(x[i], y[i], z[i], p)
        first[i] = _settle(p[21], rs, c1, c2, c3, c4, reach, low, p)
        second[i] = _settle(p[35], rs, c1, c2, c3, c4, reach, low, p)


def _scalars(k: Floats) -> tuple[float, ...]:
    """Return the passes' 36 scalars (see `_solve_all`) as a tuple."""
    return (
        k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9], k[10], k[11], k[12],
        k[13], k[14], k[15], k[16], k[17], k[18], k[19], k[20], k[21], k[22], k[23], k[24],
        k[25], k[26], k[27], k[28], k[29], k[30], k[31], k[32], k[33], k[34], k[35],
    )  # fmt: skip


def _terms(xi: float, yi: float, zi: float, k: tuple[float, ...]) -> tuple[float, ...]:
    """Return a ray's rate along the row, F's t^k coefficients (k = 1 .. 4), and a bound.

    The bound: the ray's reach ahead in the span, and F's lowest part less its constant
    over that reach (`_settle`).
    """
    a0, a1, a2 = k[0], k[1], k[2]
    u0, u1, u2, v0, v1, v2 = k[3], k[4], k[5], k[6], k[7], k[8]
    w0, w1, w2, q0, q1, q2 = k[9], k[10], k[11], k[12], k[13], k[14]
    ahead, behind, far, zero = k[24], k[25], k[27], k[28]
    rs = a0 * xi + a1 * yi + a2 * zi
    c1 = -(u0 * xi + u1 * yi + u2 * zi)
    c2 = -rs * (v0 * xi + v1 * yi + v2 * zi)
    c3 = -rs * rs * (w0 * xi + w1 * yi + w2 * zi)
    c4 = -rs * rs * rs * (q0 * xi + q1 * yi + q2 * zi)
    reach = abs((ahead if rs > zero else behind) / rs)
    reach = reach if reach < far else far
    low = min(c3, zero) + reach * min(c4, zero)
    low = min(c1, zero) + reach * (min(c2, zero) + reach * low)
    return rs, c1, c2, c3, c4, reach, low


def _settle(
    c0: float,
    rs: float,
    c1: float,
    c2: float,
    c3: float,
    c4: float,
    reach: float,
    low: float,
    k: tuple[float, ...],
) -> float:
    """Return one ray's t after `STEPS` Newton steps on F: t, NaN (a miss) or -1 (loose)."""
    off, half, tol = k[22], k[23], k[26]
    zero, one, two, three, four, nan, loose = k[28], k[29], k[30], k[31], k[32], k[33], k[34]
    t = -c0 / c1 if c1 < zero else nan
    step = zero
    for _ in range(STEPS):
        value = (((c4 * t + c3) * t + c2) * t + c1) * t + c0
        slope = ((four * c4 * t + three * c3) * t + two * c2) * t + c1
        step = value / slope
        t -= step
    settled = (abs(step) <= tol * max(t, one)) and t > zero
    inside = abs(off + rs * t) <= half
    # Not settled: F's lowest bound over the ray's stretch ahead in the span; above 0, the
    # ray stays above the ground (a miss), else it is loose (-1, for the loop after).
    miss = c0 + reach * low > zero
    return (t if inside else nan) if settled else (nan if miss else loose)


def compile_kernel(fn: Any, *, inline: bool = False) -> Any:
    """Return `fn` compiled by numba as every kernel of the project is (numba imported here).

    Cached on disk beside its module (else in ~/.cache/numba), without the GIL, with numpy's
    float semantics (a division by 0 is inf, not an error); `inline`: inlined into its
    compiled callers.
    """
    import numba

    if inline:
        return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)


@functools.cache
def _compiled() -> tuple[Any, Any, Any]:
    """Return the compiled passes (vector, pair, loose), helpers compiled first.

    numba is imported here: it costs a process 0.3-0.4 s CPU to import, and only processes
    that meet a terrain pay it. The helpers are rebound to their compiled versions, which
    the passes call by name.
    """
    # The per-ray helpers inlined into the passes, so the compiler vectorises them.
    loose = vars(newton_loose)
    for name in newton_loose.INLINED:
        loose[name] = compile_kernel(loose[name], inline=True)
    for name in newton_loose.COMPILED:
        loose[name] = compile_kernel(loose[name])
    names = globals()
    for name in ("_scalars", "_terms", "_settle"):
        names[name] = compile_kernel(names[name], inline=True)
    return compile_kernel(_vector_pass), compile_kernel(_pair_pass), loose["loose_pass"]
