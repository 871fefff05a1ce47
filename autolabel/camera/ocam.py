"""OcamCalib (Scaramuzza) omnidirectional camera model, exact in both directions.

Facts of the model (Scaramuzza, Martinelli & Siegwart 2006; the OcamCalib toolbox):

- The distortion centre is `(xc, yc)` = (row, column), 0-based, integer values at pixel centres.
- The affine matrix `A = [[c, d], [e, 1]]` maps ideal sensor coordinates `(x', y')` to
  `(row - xc, col - yc)`.
- cam2world: `(x', y') = A^-1 (row - xc, col - yc)`, `rho = |(x', y')|`, and the ray in the
  OcamCalib frame is `(x', y', pol(rho))` with `pol` in ascending powers, `pol[0] < 0`.
- The OcamCalib frame has x along rows, y along columns and z backwards, so the optical frame
  (x right, y down, z forward) is `(y, x, -z)`.

The stored `invpol` is only a fit of the inverse (the toolbox fits it to ~0.01 px over the
calibrated range), so `ray_to_pixel` does not trust it: it starts from a dense table of the
exact inverse and refines against `pol` itself with Newton steps over the whole array.
`invpol` is kept so a calibration round-trips through `write_ocam_calib`.

Long because the model, its exact inverse (table + Newton) and the invpol and equidistant
fits are one set of facts about the same polynomials.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import polynomial as P
from numpy.typing import NDArray

from autolabel.camera.base import (
    EDGE_SLACK,
    InverseTable,
    Pixels,
    Rays,
    blockwise,
    check_points,
    finite_numbers,
    image_size,
    monotonic_limit,
    outside_image,
)
from autolabel.errors import CameraError

F64 = NDArray[np.float64]

_TABLE_SIZE = 4096
"""Nodes of the incidence -> rho table that seeds the Newton refinement."""
_NEWTON_STEPS = 2
"""Newton steps after the table: the table is good to ~1e-5 px, so two steps reach 1e-12 px."""
_MIN_SLOPE = 0.01
"""The derived valid region ends where d(incidence)/d(rho) falls below this fraction of its
value at the centre: near a fold-over one pixel no longer changes the ray."""


def _horner(a: F64, r: F64, *, derivative: bool = True) -> tuple[F64, F64 | None]:
    """Return (p(r), p'(r) or None) of the ascending polynomial `a`, in place over arrays."""
    p = np.full_like(r, a[-1])
    dp = np.zeros_like(r) if derivative else None
    for ak in a[-2::-1]:
        if dp is not None:
            dp *= r
            dp += p
        p *= r
        p += ak
    return p, dp


def incidence_of_rho(pol: F64, rho: F64) -> F64:
    """Return the angle (rad) from the optical axis of the ray at sensor radius `rho` (px)."""
    return np.arctan2(rho, -P.polyval(rho, pol))


@dataclass(frozen=True, slots=True)
class OcamCamera:
    """An OcamCalib fisheye camera.

    Valid region: pixels inside the image whose ray is at most `max_incidence` from the optical
    axis. `max_incidence` passed in is clamped to the limit the calibration itself supports
    (where the model is monotonic and inside the image, see `incidence_limit`); the default
    `inf` means that limit.
    """

    pol: tuple[float, ...]
    """cam2world polynomial, ascending powers of rho (px); pol[0] < 0."""
    xc: float
    """Distortion centre row (0-based, integers at pixel centres)."""
    yc: float
    """Distortion centre column."""
    c: float
    d: float
    e: float
    width: int
    height: int
    invpol: tuple[float, ...] | None = None
    """world2cam fit, ascending powers of theta (rad, elevation in the OcamCalib frame), or None."""
    max_incidence: float = math.inf
    """Largest imaged angle from the optical axis, radians."""
    incidence_limit: float = field(init=False, default=0.0)
    """What the calibration supports: monotonic and inside the image, radians."""
    rho_max: float = field(init=False, default=0.0)
    """Sensor radius (px, ideal coordinates) of `max_incidence`."""
    _a: F64 = field(init=False, repr=False, compare=False, default=None)  # type: ignore[arg-type]
    _ainv: F64 = field(init=False, repr=False, compare=False, default=None)  # type: ignore[arg-type]
    _table: InverseTable = field(init=False, repr=False, compare=False, default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        nums = [*self.pol, self.xc, self.yc, self.c, self.d, self.e, *(self.invpol or ())]
        finite_numbers(nums, "pol, centre, affine and invpol")
        a = np.array(self.pol, dtype=np.float64)
        if len(a) < 2:
            raise CameraError(f"pol needs at least 2 finite numbers, got {self.pol!r}")
        width, height = image_size(self.width, self.height)
        for name in ("xc", "yc", "c", "d", "e"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if a[0] == 0:
            raise CameraError("pol[0] is 0: zero focal length (pol[0] is minus the focal length)")
        if a[0] > 0:
            raise CameraError(f"pol[0] must be negative (it is minus the focal length), got {a[0]}")
        det = self.c - self.d * self.e
        if abs(det) < 1e-9:
            raise CameraError(f"affine [[c, d], [e, 1]] is not invertible (c - d*e = {det:g})")
        if not self.max_incidence > 0:
            raise CameraError(f"max_incidence must be > 0 rad, got {self.max_incidence}")
        ainv = np.array([[1.0, -self.d], [-self.e, self.c]]) / det
        a.flags.writeable = False
        ainv.flags.writeable = False  # the camera is frozen and used as a cache key
        object.__setattr__(self, "pol", tuple(float(x) for x in self.pol))
        if self.invpol is not None:
            object.__setattr__(self, "invpol", tuple(float(x) for x in self.invpol))
        object.__setattr__(self, "width", width)
        object.__setattr__(self, "height", height)
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_ainv", ainv)
        rho_lim = min(self._rho_image(), self._rho_monotonic(self._rho_image()))
        limit = float(incidence_of_rho(a, np.array(rho_lim)))
        max_inc = min(float(self.max_incidence), limit)
        object.__setattr__(self, "incidence_limit", limit)
        object.__setattr__(self, "max_incidence", max_inc)
        self._build_table(rho_lim)

    @classmethod
    def fit_equidistant(
        cls,
        width: int,
        height: int,
        fov_deg: float = 190.0,
        *,
        radius: float | None = None,
        degree: int | None = None,
        tol_px: float = 0.01,
    ) -> OcamCamera:
        """Fit an OcamCalib model to an ideal equidistant lens (r = f * theta).

        The image circle (radius `radius`, default min(width, height) / 2 px, so it touches
        the image edges) is centred at ((width - 1) / 2, (height - 1) / 2) and spans `fov_deg`
        degrees; `max_incidence` is half of it. Like the toolbox, `pol` has no linear term.

        Args:
            width: Image width, px.
            height: Image height, px.
            fov_deg: Full field of view of the image circle, degrees, in (0, 360).
            radius: Image-circle radius, px.
            degree: Degree of `pol`, fitted as well as it can be; None picks the smallest in
                4..12 within `tol_px` (an error when none is).
            tol_px: Largest deviation from the ideal lens, px, along the image radius.
        """
        if not 0 < fov_deg < 360:
            raise ValueError(f"fov_deg must be in (0, 360), got {fov_deg}")
        r_img = float(radius if radius is not None else min(width, height) / 2)
        half = math.radians(fov_deg) / 2
        f = r_img / half
        t = np.linspace(0.0, 1.0, 4001)[1:]  # radius / r_img
        phi = t * half
        z = -t / np.tan(phi)  # pol / r_img of the ideal lens
        weight = t / (t * t + z * z)  # d(incidence) / d(pol / r_img): fit the angle
        best: tuple[float, F64] | None = None
        for deg in [degree] if degree is not None else range(4, 13):
            powers = [0, *range(2, deg + 1)]
            v = np.stack([t**k for k in powers], axis=1)
            b = np.linalg.lstsq(v * weight[:, None], z * weight, rcond=None)[0]
            a = np.zeros(deg + 1)
            a[powers] = b * r_img / r_img ** np.array(powers, dtype=np.float64)
            err = float(np.abs(incidence_of_rho(a, t * r_img) - phi).max() * f)
            best = (err, a)
            if err <= tol_px:
                break
        assert best is not None
        if degree is None and best[0] > tol_px:
            raise CameraError(
                f"no pol of degree 4..12 fits an equidistant {fov_deg:g} deg lens within "
                f"{tol_px:g} px (best {best[0]:.3g} px); raise tol_px or give a degree"
            )
        cam = cls(
            tuple(best[1]),
            (height - 1) / 2,
            (width - 1) / 2,
            1.0,
            0.0,
            0.0,
            width,
            height,
            max_incidence=half,
        )
        return cls(cam.pol, cam.xc, cam.yc, 1.0, 0.0, 0.0, width, height, fit_invpol(cam), half)

    # --- construction helpers -------------------------------------------------------------

    def _rho_image(self) -> float:
        """Return the largest ideal radius (px) of the image rectangle's corners."""
        rows = np.array([-0.5, -0.5, self.height - 0.5, self.height - 0.5]) - self.xc
        cols = np.array([-0.5, self.width - 0.5, -0.5, self.width - 0.5]) - self.yc
        xy = self._ainv @ np.stack([rows, cols])
        return float(np.hypot(xy[0], xy[1]).max())

    def _rho_monotonic(self, rho_hi: float) -> float:
        """Return where d(incidence)/d(rho) first falls to `_MIN_SLOPE` of its centre value."""
        a, da = self._a, P.polyder(self._a)

        def slope(r: F64) -> F64:
            z, dz = P.polyval(r, a), P.polyval(r, da)
            return np.asarray((r * dz - z) / (r * r + z * z))

        floor = _MIN_SLOPE * float(slope(np.zeros(1))[0])
        return monotonic_limit(slope, rho_hi, floor, max(int(rho_hi * 2), 16) + 1)

    def _build_table(self, rho_lim: float) -> None:
        """Tabulate rho at uniform incidence over [0, max_incidence] (exact after Newton)."""
        a = self._a
        dense = np.linspace(0.0, rho_lim, 65537)
        inc_dense = incidence_of_rho(a, dense)
        hi = min(self.max_incidence * (1 + 1e-9) + 1e-12, float(inc_dense[-1]))
        nodes = InverseTable.node_values(hi, _TABLE_SIZE)
        rho = np.interp(nodes, inc_dense, dense)
        s, z = np.sin(nodes), np.cos(nodes)
        for _ in range(6):
            rho = self._newton(rho, s, z)
        rho = np.clip(rho, 0.0, rho_lim)
        rho_max = np.interp([self.max_incidence], nodes, rho)
        s1, z1 = np.sin([self.max_incidence]), np.cos([self.max_incidence])
        for _ in range(3):
            rho_max = self._newton(rho_max, s1, z1)
        object.__setattr__(self, "rho_max", min(float(rho_max[0]), rho_lim))
        object.__setattr__(self, "_table", InverseTable.of(rho, hi))

    def _newton(self, rho: F64, s: F64, z: F64) -> F64:
        """One Newton step on g(rho) = rho*z + pol(rho)*s, zero where the ray (s, z) is imaged.

        `s` = |(x, y)| and `z` of the optical-frame ray, any length: g vanishes where the
        direction (rho, -pol(rho)) is parallel to (s, z), and Newton is scale invariant.
        """
        p, dp = _horner(self._a, rho)
        assert dp is not None
        p *= s
        p += rho * z
        dp *= s
        dp += z
        p /= dp
        return np.subtract(rho, p, out=p)

    # --- the protocol ---------------------------------------------------------------------

    def linear_intrinsics(self) -> None:
        """An omnidirectional model's rays are never linear in the pixel: None."""
        return None

    def pixel_to_ray(self, uv: Pixels) -> Rays:
        """Return unit optical-frame rays (N, 3) for pixels (N, 2); NaN outside the valid region."""
        return blockwise(self._pixel_to_ray, check_points(uv, 2, "uv"), 3)

    def ray_to_pixel(self, rays: Rays) -> Pixels:
        """Return pixels (N, 2) of optical-frame rays (N, 3) of any length; NaN where not imaged."""
        return blockwise(self._ray_to_pixel, check_points(rays, 3, "rays"), 2)

    def _pixel_to_ray(self, uv: Pixels) -> Rays:
        u, v = uv[:, 0], uv[:, 1]
        dv = v - self.xc
        du = u - self.yc
        (i00, i01), (i10, i11) = self._ainv
        xp = dv * i00  # OcamCalib x, along rows: optical y
        xp += du * i01
        yp = dv * i10  # OcamCalib y, along columns: optical x
        yp += du * i11
        rho2 = xp * xp
        rho2 += yp * yp
        rho = np.sqrt(rho2)
        z, _ = _horner(self._a, rho, derivative=False)
        inv = z * z
        inv += rho2
        np.sqrt(inv, out=inv)
        np.divide(1.0, inv, out=inv)
        bad = rho2 > (self.rho_max * (1 + EDGE_SLACK)) ** 2
        bad |= self._outside(u, v)
        np.copyto(inv, np.nan, where=bad)
        rays = np.empty((len(uv), 3))
        np.multiply(yp, inv, out=rays[:, 0])
        np.multiply(xp, inv, out=rays[:, 1])
        np.multiply(z, inv, out=rays[:, 2])
        np.negative(rays[:, 2], out=rays[:, 2])
        return rays

    def _ray_to_pixel(self, rays: Rays) -> Pixels:
        x, y, z = rays[:, 0], rays[:, 1], rays[:, 2]
        s = x * x
        s += y * y
        zero = s == 0
        np.sqrt(s, out=s)
        inc = np.arctan2(s, z)
        bad = ~(inc <= self.max_incidence + EDGE_SLACK)
        bad |= zero & ~(z > 0)
        np.copyto(inc, 0.0, where=bad)
        np.minimum(inc, self.max_incidence, out=inc)
        rho = self._table(inc)
        with np.errstate(invalid="ignore", divide="ignore"):  # NaN rays stay NaN
            for _ in range(_NEWTON_STEPS):
                rho = self._newton(rho, s, z)
        np.copyto(s, 1.0, where=zero)
        k = np.divide(rho, s, out=rho)
        np.copyto(k, np.nan, where=bad)
        xp = y * k  # OcamCalib x runs along rows = optical y
        yp = x * k
        uv = np.empty((len(rays), 2))
        col, row = uv[:, 0], uv[:, 1]
        np.multiply(xp, self.e, out=col)
        col += yp
        col += self.yc
        np.multiply(xp, self.c, out=row)
        row += self.d * yp
        row += self.xc
        uv[self._outside(col, row)] = np.nan
        return uv

    def _outside(self, u: F64, v: F64) -> NDArray[np.bool_]:
        """Return where (u, v) is not in [-0.5, width - 0.5] x [-0.5, height - 0.5] (or NaN)."""
        return outside_image(u, v, self.width, self.height)


def fit_invpol(camera: OcamCamera, tol_px: float = 0.01, max_terms: int = 20) -> tuple[float, ...]:
    """Fit the world2cam polynomial rho(theta) the way the toolbox does, over the valid region.

    `theta` is the elevation in the OcamCalib frame, atan(z / |(x, y)|); the smallest number
    of terms whose largest error is within `tol_px` wins. Used for writing calib_results.txt;
    `ray_to_pixel` never needs it.
    """
    a = np.asarray(camera.pol, dtype=np.float64)
    rho = np.linspace(0.0, camera.rho_max, 2001)
    theta = np.arctan2(P.polyval(rho, a), rho)
    err = math.inf
    for n in range(2, max_terms + 1):
        coef = P.polyfit(theta, rho, n - 1)
        err = float(np.abs(P.polyval(theta, coef) - rho).max())
        if err <= tol_px:
            return tuple(float(x) for x in coef)
    raise CameraError(
        f"no invpol of up to {max_terms} terms fits this lens within {tol_px:g} px "
        f"(best {err:.3g} px); raise tol_px or max_terms"
    )
