"""Pinhole camera with optional OpenCV distortion, exact in both directions.

Distortion models, with OpenCV's (and ROS `sensor_msgs/CameraInfo`'s) names and coefficient order:

- `none`: an ideal pinhole.
- `plumb_bob`: k1, k2, p1, p2[, k3] (radial and tangential, `cv2.projectPoints`).
- `rational_polynomial`: k1, k2, p1, p2, k3, k4, k5, k6 (rational radial, `cv2.projectPoints`).
- `equidistant`: k1, k2, k3, k4 (`cv2.fisheye`): r_d = theta (1 + k1 theta^2 + ... + k4 theta^8).
  Angles from atan2, so rays beyond 90 deg are imaged where the model allows.

Undistortion (pixel to ray) starts from a dense table of the radial inverse and runs a fixed
number of Newton steps over the whole array (2-D Newton with the analytic Jacobian where there
is tangential distortion), then checks the residual: pixels where the model does not invert to
1e-7 px come back as NaN rather than as a wrong ray.

Long because the four distortion models share one inverse table, one Newton solver and one
validity rule; split by model they would repeat them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import (
    EDGE_SLACK,
    InverseTable,
    LinearIntrinsics,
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

MODELS = {"none": (0,), "plumb_bob": (4, 5), "rational_polynomial": (8,), "equidistant": (4,)}
"""Distortion model name -> accepted numbers of coefficients."""
FULL_COEFFS = {"none": 0, "plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}
"""Distortion model name -> its full number of coefficients (shorter lists are zero-padded)."""
_TABLE_SIZE = 4096
_NEWTON_STEPS = 4
"""Newton steps of the undistortion: three converge to 1e-13 px from the radial table for
typical lenses; one more is margin. The residual check catches the rest."""
_RESIDUAL_PX = 1e-7
_MIN_SLOPE = 0.01
"""The derived valid region ends where d(r_distorted)/d(angle) falls below this fraction of
its value at the centre: the distortion is about to fold over."""
_RIGHT = math.pi / 2


@dataclass(frozen=True, slots=True)
class PinholeCamera:
    """A pinhole camera, optionally with OpenCV distortion.

    Valid region: pixels inside the image whose ray is at most `max_incidence` from the optical
    axis, and (except for `equidistant`) in front of the camera. `max_incidence` is clamped to
    `incidence_limit`, where the distortion stops being monotonic (pi/2 without distortion).
    """

    fx: float
    """Focal length along u, px."""
    fy: float
    """Focal length along v, px."""
    cx: float
    """Principal point column (integers at pixel centres, as OpenCV and ROS)."""
    cy: float
    """Principal point row."""
    width: int
    height: int
    model: str = "none"
    coeffs: tuple[float, ...] = ()
    max_incidence: float = math.inf
    """Largest imaged angle from the optical axis, radians."""
    incidence_limit: float = field(init=False, default=0.0)
    """Where the distortion stops being monotonic, radians."""
    _k: F64 = field(init=False, repr=False, compare=False, default=None)  # type: ignore[arg-type]
    _table: InverseTable = field(init=False, repr=False, compare=False, default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise CameraError(f"unknown distortion model {self.model!r} (expected {list(MODELS)})")
        fx, fy, cx, cy, *coeffs = finite_numbers(
            [self.fx, self.fy, self.cx, self.cy, *self.coeffs], "intrinsics"
        )
        width, height = image_size(self.width, self.height)
        for name, value in (("fx", fx), ("fy", fy), ("cx", cx), ("cy", cy)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "coeffs", tuple(coeffs))
        object.__setattr__(self, "width", width)
        object.__setattr__(self, "height", height)
        if not (self.fx > 0 and self.fy > 0):
            raise CameraError(f"focal length must be > 0, got fx={self.fx}, fy={self.fy}")
        if len(self.coeffs) not in MODELS[self.model]:
            raise CameraError(
                f"{self.model} takes {' or '.join(map(str, MODELS[self.model]))} distortion "
                f"coefficients, got {len(self.coeffs)}"
            )
        if not self.max_incidence > 0:
            raise CameraError(f"max_incidence must be > 0 rad, got {self.max_incidence}")
        k = np.zeros(max(FULL_COEFFS[self.model], 1))
        k[: len(self.coeffs)] = self.coeffs
        if self.model == "none" or not k.any():
            limit = _RIGHT if self.model != "equidistant" else math.pi
        else:
            hi = _RIGHT - 1e-6 if self.model != "equidistant" else math.pi - 1e-6
            limit = monotonic_limit(self._slope_of(k), hi, _MIN_SLOPE, 20001)
        k.flags.writeable = False  # the camera is frozen and used as a cache key
        object.__setattr__(self, "_k", k)
        object.__setattr__(self, "incidence_limit", limit)
        object.__setattr__(self, "max_incidence", min(float(self.max_incidence), limit))
        if self.model != "none":
            self._build_table()

    @classmethod
    def from_fov(cls, width: int, height: int, hfov: float) -> PinholeCamera:
        """Return an ideal pinhole whose image spans `hfov` radians edge to edge horizontally.

        Square pixels; the principal point is the image centre ((w - 1) / 2, (h - 1) / 2).
        """
        if not 0 < hfov < math.pi:
            raise CameraError(f"horizontal field of view must be in (0, 180) deg, got {hfov} rad")
        f = (width / 2) / math.tan(hfov / 2)
        return cls(f, f, (width - 1) / 2, (height - 1) / 2, width, height)

    # --- the distortion as a function of the angle, radially --------------------------------

    def _radial(self, theta: F64) -> F64:
        """Return the distorted radius (normalised image plane) at incidence `theta`."""
        if self.model == "equidistant":
            return _equidistant(self._k, theta)[0]
        r = np.tan(theta)
        return np.asarray(r * _rational(self._k, r * r)[0], dtype=np.float64)

    def _slope_of(self, k: F64) -> Callable[[F64], F64]:
        """Return d(distorted radius)/d(incidence) as a function of the incidence."""

        def slope(theta: F64) -> F64:
            if self.model == "equidistant":
                return _equidistant(k, theta)[1]
            r = np.tan(theta)
            ratio, dratio, den = _rational(k, r * r)
            out = (ratio + 2 * r * r * dratio) * (1 + r * r)  # d(r * ratio)/dr * dr/dtheta
            return np.where(den > 0.05, out, np.nan)

        return slope

    def _build_table(self) -> None:
        """Tabulate the inverse at uniform distorted radius, up to the image corners.

        Equidistant: the incidence; rectilinear: the ratio undistorted / distorted radius.
        """
        corners_u = np.array([-0.5, self.width - 0.5]) - self.cx
        corners_v = np.array([-0.5, self.height - 0.5]) - self.cy
        rd_img = math.hypot(np.abs(corners_u / self.fx).max(), np.abs(corners_v / self.fy).max())
        top = self.max_incidence
        if self.model != "equidistant":
            top = min(top, _RIGHT - 1e-6)
        theta = np.linspace(0.0, top, 65537)
        rd = self._radial(theta)
        hi = min(float(rd[-1]), rd_img * 1.01)
        nodes = InverseTable.node_values(hi, _TABLE_SIZE)
        table = np.interp(nodes, rd, theta)
        if self.model != "equidistant":  # rectilinear: tabulate r_undistorted / r_distorted
            with np.errstate(invalid="ignore", divide="ignore"):
                table = np.where(nodes > 0, np.tan(table) / nodes, 1.0)
        object.__setattr__(self, "_table", InverseTable.of(table, hi))

    # --- the protocol -----------------------------------------------------------------------

    def linear_intrinsics(self) -> LinearIntrinsics | None:
        """Return (fx, fy, cx, cy) when distortion-free and valid on the whole image, else None."""
        if self.model == "equidistant" or (self.model != "none" and any(self.coeffs)):
            return None
        w, h = self.width, self.height
        corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
        if not np.isfinite(self.pixel_to_ray(corners)).all():
            return None
        return LinearIntrinsics(self.fx, self.fy, self.cx, self.cy)

    def pixel_to_ray(self, uv: Pixels) -> Rays:
        """Return unit optical-frame rays (N, 3) for pixels (N, 2); NaN outside the valid region."""
        return blockwise(self._pixel_to_ray, check_points(uv, 2, "uv"), 3)

    def ray_to_pixel(self, rays: Rays) -> Pixels:
        """Return pixels (N, 2) of optical-frame rays (N, 3) of any length; NaN where not imaged."""
        return blockwise(self._ray_to_pixel, check_points(rays, 3, "rays"), 2)

    def _ray_to_pixel(self, rays: Rays) -> Pixels:
        x, y, z = rays[:, 0], rays[:, 1], rays[:, 2]
        s = np.sqrt(x * x + y * y)
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.model == "equidistant":
                theta = np.arctan2(s, z)
                bad = ~(theta <= self.max_incidence + EDGE_SLACK) | ((s == 0) & ~(z > 0))
                scale = np.where(s > 0, self._radial(theta) / s, 0.0)
                xd, yd = x * scale, y * scale
            else:
                bad = ~(z > 0) | ~(s <= math.tan(min(self.max_incidence, _RIGHT)) * z * (1 + 1e-12))
                xn, yn = x / z, y / z
                xd, yd = self._distort(xn, yn)
        uv = np.empty((len(rays), 2))
        uv[:, 0] = self.fx * xd + self.cx
        uv[:, 1] = self.fy * yd + self.cy
        bad |= outside_image(uv[:, 0], uv[:, 1], self.width, self.height)
        uv[bad] = np.nan
        return uv

    def _distort(self, x: F64, y: F64) -> tuple[F64, F64]:
        """Apply plumb_bob / rational distortion to normalised coordinates (x, y) = (X/Z, Y/Z)."""
        if self.model == "none":
            return x, y
        p1, p2 = self._k[2], self._k[3]
        r2 = x * x + y * y
        ratio = _rational(self._k, r2)[0]
        xy = x * y
        return (
            x * ratio + 2 * p1 * xy + p2 * (r2 + 2 * x * x),
            y * ratio + p1 * (r2 + 2 * y * y) + 2 * p2 * xy,
        )

    def _pixel_to_ray(self, uv: Pixels) -> Rays:
        u, v = uv[:, 0], uv[:, 1]
        xd = (u - self.cx) / self.fx
        yd = (v - self.cy) / self.fy
        bad = outside_image(u, v, self.width, self.height)
        rays = np.empty((len(uv), 3))
        tan_max2 = math.tan(min(self.max_incidence, _RIGHT)) ** 2 * (1 + 1e-9)
        if self.model == "none":
            rays[:, 0], rays[:, 1], rays[:, 2] = xd, yd, 1.0
            bad |= ~(xd * xd + yd * yd <= tan_max2)
        else:
            rd = np.hypot(xd, yd)
            bad |= ~(rd * self._table.scale <= _TABLE_SIZE - 1 + EDGE_SLACK)
            start = self._table(np.where(bad, 0.0, rd))
            if self.model == "equidistant":
                theta = self._newton_equidistant(start, rd)
                with np.errstate(invalid="ignore", divide="ignore"):
                    k = np.where(rd > 0, np.sin(theta) / rd, 0.0)
                rays[:, 0], rays[:, 1], rays[:, 2] = xd * k, yd * k, np.cos(theta)
                resid = np.abs(self._radial(theta) - rd)
                bad |= ~(theta <= self.max_incidence + EDGE_SLACK)
            else:
                x, y, resid = self._newton_rectilinear(xd, yd, start)
                rays[:, 0], rays[:, 1], rays[:, 2] = x, y, 1.0
                bad |= ~(x * x + y * y <= tan_max2)
            bad |= ~(resid * max(self.fx, self.fy) <= _RESIDUAL_PX)
        x, y, z = rays[:, 0], rays[:, 1], rays[:, 2]
        inv = 1.0 / np.sqrt(x * x + y * y + z * z)
        inv[bad] = np.nan
        rays *= inv[:, None]
        return rays

    def _newton_equidistant(self, theta: F64, rd: F64) -> F64:
        for _ in range(_NEWTON_STEPS):
            f, df = _equidistant(self._k, theta)
            theta = theta - (f - rd) / df
        return theta

    def _newton_rectilinear(self, xd: F64, yd: F64, ratio0: F64) -> tuple[F64, F64, F64]:
        """Solve distort(x, y) = (xd, yd) by 2-D Newton from the radial-only inverse.

        Returns x, y and the residual |distort(x, y) - (xd, yd)| (normalised units).
        """
        p1, p2 = self._k[2], self._k[3]
        x, y = xd * ratio0, yd * ratio0
        for step in range(_NEWTON_STEPS + 1):
            xx, yy, xy = x * x, y * y, x * y
            r2 = xx + yy
            ratio, dratio, _ = _rational(self._k, r2)
            fx = x * ratio + 2 * p1 * xy + p2 * (r2 + 2 * xx) - xd
            fy = y * ratio + p1 * (r2 + 2 * yy) + 2 * p2 * xy - yd
            if step == _NEWTON_STEPS:
                return x, y, np.hypot(fx, fy)
            a = ratio + 2 * xx * dratio + 2 * p1 * y + 6 * p2 * x
            b = 2 * xy * dratio + 2 * p1 * x + 2 * p2 * y
            d = ratio + 2 * yy * dratio + 6 * p1 * y + 2 * p2 * x
            with np.errstate(invalid="ignore", divide="ignore"):
                det = a * d - b * b
                x = x - (d * fx - b * fy) / det
                y = y - (a * fy - b * fx) / det
        raise AssertionError("unreachable")


def _equidistant(k: F64, theta: F64) -> tuple[F64, F64]:
    """Return r_d = theta (1 + k1 theta^2 + ... + k4 theta^8) and d r_d / d theta."""
    k1, k2, k3, k4 = k
    t2 = theta * theta
    r = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    dr = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
    return np.asarray(r, dtype=np.float64), np.asarray(dr, dtype=np.float64)


def _rational(k: F64, r2: F64) -> tuple[F64, F64, F64]:
    """Return the radial factor, its derivative in r^2, and its denominator, at r^2."""
    k1, k2, _, _, k3 = k[:5]
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dnum = k1 + r2 * (2 * k2 + r2 * (3 * k3))
    if len(k) < 8:  # plumb_bob: no denominator
        return num, dnum, np.ones_like(r2)
    k4, k5, k6 = k[5:8]
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dden = k4 + r2 * (2 * k5 + r2 * (3 * k6))
    return num / den, (dnum * den - num * dden) / (den * den), den
