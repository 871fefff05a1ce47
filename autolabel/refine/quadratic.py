"""Trust-region steps of a quadratic model: a central composite design and its fitted maximum.

The mount search scores a design of points around the current correction (in units of the
step per parameter) and moves to the maximum of the quadratic that fits those scores.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def design(p: int) -> F64:
    """Return a central composite design in p dimensions: centre, axes at +-1, corners at +-0.6."""
    points = [np.zeros(p)]
    for i in range(p):
        for sign in (-1.0, 1.0):
            e = np.zeros(p)
            e[i] = sign
            points.append(e)
    corners = np.array(np.meshgrid(*[[-0.6, 0.6]] * p)).reshape(p, -1).T
    return np.vstack([np.array(points), corners])


def place(x: F64, free: NDArray[np.intp], step: F64) -> F64:
    """Return `x` with `step` added to its free parameters."""
    y = x.copy()
    y[free] += step
    return y


def quadratic_fit(unit: F64, scores: F64) -> tuple[F64, F64, F64]:
    """Return the least-squares quadratic through scores at points `unit` (M, p).

    As (coefficients, gradient at 0, Hessian): the coefficients are `fitted`'s.
    """
    p = unit.shape[1]
    iu = np.triu_indices(p)
    quad = unit[:, iu[0]] * unit[:, iu[1]]
    design = np.hstack([np.ones((len(unit), 1)), unit, quad])
    coef = np.asarray(np.linalg.lstsq(design, scores, rcond=None)[0], dtype=np.float64)
    h = np.zeros((p, p))
    h[iu] = coef[1 + p :]
    return coef, coef[1 : 1 + p], h + h.T  # d2/dx2 of sum_ij h_ij x_i x_j (i <= j)


def quadratic_max(unit: F64, scores: F64, limit: float = 1.0) -> F64:
    """Return the maximum, within `limit` times the design's cube, of a fitted quadratic."""
    p = unit.shape[1]
    coef, g, hess = quadratic_fit(unit, scores)
    best = unit[int(np.argmax(scores))]
    if np.all(np.linalg.eigvalsh(hess) < 0):
        peak = np.asarray(np.linalg.solve(hess, -g), dtype=np.float64)
        if np.all(np.abs(peak) <= limit):
            return np.asarray(peak, dtype=np.float64)
        edge = np.asarray(np.clip(peak, -limit, limit), dtype=np.float64)
        return edge if fitted(coef, p, edge) > scores.max() else np.asarray(best, np.float64)
    return np.asarray(best, dtype=np.float64)


def fitted(coef: F64, p: int, x: F64) -> float:
    """Return the fitted quadratic at x."""
    iu = np.triu_indices(p)
    return float(coef[0] + coef[1 : 1 + p] @ x + coef[1 + p :] @ (x[iu[0]] * x[iu[1]]))
