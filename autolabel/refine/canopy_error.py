"""The canopy estimate's uncertainty: the frames' spread, a systematic part and the camera height.

The canopy fit holds the camera's height at the measured one (the crop's outlines cannot tell
it from the canopy's, docs/refine.md), so an error of that height goes into the estimate
whole: `held_sensitivity` measures how far the estimate moves per metre of camera height, from
the fit's own last design scored again with the camera `LIFT` lower and higher (the maximum
of the fitted quadratic in (H, W, z) at a given z moves along -A_ff^-1 A_fz), and
`CanopyEstimate.height_sigma` combines it with a stated standard deviation of the height
(`CAMERA_HEIGHT_SD`) and the block jackknife's spread in quadrature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.refine.quadratic import quadratic_fit, quadratic_max

F64 = NDArray[np.float64]

SYSTEMATIC = (0.01, 0.01, 0.004)
"""Error (m) of H, W and the camera height that no spread over frames shows, combined with
the jackknife's in quadrature: about the largest left on the small noise-free test drives
(a 1 cm box on flat strips); as the mount's `SYSTEMATIC`, a real crop's may be larger."""
CAMERA_HEIGHT_SD = 0.01
"""Standard deviation (m) of the camera's measured height above the ground the rows stand on:
a tape measure read to the lens (about 0.5 cm) and the wheels' sink into ruts or soft soil,
0-2 cm, that a height measured on firm ground does not see (as an unknown offset over that
range 0.6 cm about its middle, 1.2 cm about none): 0.8-1.3 cm combined; 1 cm, as issue #27
proposed, between them (docs/refine.md)."""
LIFT = 0.01
"""Change of the camera's height (m) the last design is scored at, each way, for the
sensitivity: as `canopy_fit.STEP`'s camera height, 2-3 coarse-grid label changes at 1 m."""


@dataclass(frozen=True, slots=True)
class CanopyEstimate:
    """A canopy height and crop width, with their standard errors (block jackknife)."""

    height: float
    height_se: float
    """The jackknife's and `SYSTEMATIC` combined: the camera height's error not included."""
    width: float
    width_se: float
    frames: int
    """Frames whose evidence went into it."""
    dz: float = 0.0
    """Change of the camera's height fitted with them, m (0: held)."""
    dz_se: float = 0.0
    height_dz: float = 0.0
    """dH/dz: change of the height per metre of held camera height (0: not measured)."""
    width_dz: float = 0.0
    """dW/dz, as `height_dz`."""

    def height_sigma(self, camera_sd: float) -> float:
        """Return the height's uncertainty with a camera height of `camera_sd` m std."""
        return math.hypot(self.height_se, self.height_dz * camera_sd)

    def width_sigma(self, camera_sd: float) -> float:
        """Return the width's uncertainty with a camera height of `camera_sd` m std."""
        return math.hypot(self.width_se, self.width_dz * camera_sd)


def held_sensitivity(unit: F64, scores: F64) -> F64:
    """Return d(maximum)/dz, in design units, of the conditional maximum of scored designs.

    `unit`: the (M, p) design of the free parameters; `scores`: (3, M) its mean agreements
    with the camera one unit lower, as held, and one unit higher. The quadratic fitted to
    all 3M points in (x, z) has at each z its maximum over x where A_xx x + A_xz z + g = 0,
    so it moves by -A_xx^-1 A_xz per unit of z. Where A_xx is not negative definite (no
    interior maximum), the difference of the two outer designs' own maxima (each within 4
    half-widths, as the jackknife's) over two units.
    """
    p = unit.shape[1]
    points = np.vstack([np.hstack([unit, np.full((len(unit), 1), z)]) for z in (-1.0, 0.0, 1.0)])
    _, _, hess = quadratic_fit(points, scores.reshape(-1))
    a_xx, a_xz = hess[:p, :p], hess[:p, p]
    if np.all(np.linalg.eigvalsh(a_xx) < 0):
        return np.asarray(-np.linalg.solve(a_xx, a_xz), dtype=np.float64)
    up, down = (quadratic_max(unit, scores[i], limit=4.0) for i in (2, 0))
    return np.asarray(0.5 * (up - down), dtype=np.float64)


def estimate(x: F64, jack: list[F64], frames: int, dxdz: F64 | None = None) -> CanopyEstimate:
    """Return the estimate at x (H, W, dz) with the jackknife's spread of `jack` and `SYSTEMATIC`.

    `dxdz`: the sensitivity of (H, W, dz) to the held camera height (`held_sensitivity`, m/m).
    """
    e = np.array(jack)
    g = len(e)
    se = np.sqrt((g - 1) / g * ((e - e.mean(axis=0)) ** 2).sum(axis=0)) if g > 1 else 0 * x
    se = np.hypot(se, SYSTEMATIC)
    h, w, dz = (float(v) for v in x)
    s = np.zeros(3) if dxdz is None else dxdz
    return CanopyEstimate(
        max(0.0, h),
        float(se[0]),
        w,
        float(se[1]),
        frames,
        dz,
        float(se[2]),
        float(s[0]),
        float(s[1]),
    )
