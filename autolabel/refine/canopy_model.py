"""Crop rows as standing volumes in a frame's row frame, labelled for many canopies at once.

The canopy fit (`refine.canopy_fit`) scores candidate canopy heights H and crop widths W
against the image; every candidate relabels the same rays, so they are labelled together as
(M, N) arrays. The rows are those of the paper's local model (`StraightRows`: centred at
y = k * spacing in the row frame, x along the row from 0 to `extent`) bent by the row's
curvature c (rows curving left: c > 0), y_k(x) = k * spacing + c x^2 / 2, so a frame of a
curved row is not read as rows that drift sideways ahead.

Each row is a volume over the ground: a box (|y - y_k| <= W / 2, 0 <= z <= H: the labeller's
`label.canopy`) or a mound, the half-ellipse ((y - y_k) / (W / 2))^2 + (z / H)^2 <= 1, z >= 0
(a rounded cross-section, as strawberry plants are). A ray meets each row's volume where an
interval (box) or a quadratic (mound) says, computed in closed form in the row's bent
coordinates, the bend linearised along the ray at its ground point and then again at its
first hit (one fixed-point step: the bend's error is then second order in the distance from
the hit, c dx^2 / 2). The first
volume met decides: crop of that row when it is labelled (|k| <= rows_each_side) and the hit
lies in the look-ahead, else background; a ray meeting none labels as its ground point does
(`StraightRows`). Besides the labels, the index k of the row a crop pixel belongs to is
returned, so the agreement can be split by row.

On a frame's terrain (`RowRays.terrain`: `--ground track` or `survey`) the rows stand on it,
their heights measured vertically above it: a ray's ground point is its exact hit, and each
row's volume is met by the same closed forms with the ray's height above the terrain
linearised along it too, at a reference point of that row's own (where the ray crosses the
row's middle, then the entry found: `PASSES`), so the error is second order in the distance
from it, as the bend's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import BACKGROUND, CROP, LANE
from autolabel.field.terrain import Terrain

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

SHAPES = ("mound", "box")
"""Canopy cross-sections the model labels."""
FLAT = 1e-4
"""Canopy heights (m) below this are labelled as flat strips."""
NO_ROW = np.int8(-128)
"""Row index of pixels that are not crop."""
PASSES = 1
"""Re-linearisations of a row's volume over a terrain at the entry found (`_terrain_hit`)."""


@dataclass(frozen=True, slots=True)
class RowRays:
    """One frame's rays in its row frame: where the camera is and where each pixel looks."""

    origin: F64
    """(3,) camera centre in the row frame, m (z: height above the ground)."""
    dirs: F32
    """(N, 3) unit ray directions in the row frame."""
    spacing: float
    rows_each_side: int
    extent: float
    curvature: float = 0.0
    """Of the rows, 1/m, positive when they curve left."""
    terrain: Terrain | None = None
    """The frame's ground in the row frame (z = 0 at the base's ground point; None: the plane
    z = 0); the rows stand on it."""

    def labels(
        self, heights: F64, widths: F64, shape: str = "mound"
    ) -> tuple[NDArray[np.uint8], NDArray[np.int8]]:
        """Return (M, N) labels and crop-row indices for M (height, width) candidates.

        `heights` and `widths` are (M,), every row alike, or (M, 2n + 3): one per relative
        row -(n + 1) .. n + 1 (n = `rows_each_side`; the outer two stand unlabelled).
        """
        if shape not in SHAPES:
            raise ValueError(f"unknown canopy shape {shape!r}: give 'mound' or 'box'")
        r = 2 * self.rows_each_side + 3
        h, a = (
            np.broadcast_to(np.asarray(v, np.float32).reshape(len(v), -1), (len(v), r))
            for v in (heights, 0.5 * np.asarray(widths))
        )
        ox, oy, _ = (np.float32(v) for v in self.origin)
        dx, dy = self.dirs[None, :, 0], self.dirs[None, :, 1]
        c = np.float32(self.curvature)
        # inf: rays that meet no ground (up, or beyond a terrain's span)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t_g = self.ground_t()  # (1, N)
            if self.terrain is None:
                x_ref = np.broadcast_to(ox + t_g * dx, (len(h), self.dirs.shape[0]))
                t_hit, k_hit = self._first_hit(x_ref, t_g, h, a, shape, c)
                x_ref = np.where(np.isfinite(t_hit), ox + t_hit * dx, x_ref)
                t_hit, k_hit = self._first_hit(x_ref, t_g, h, a, shape, c)
            else:
                t_hit, k_hit = self._terrain_hit(t_g, h, a, shape, c)
            hit = np.isfinite(t_hit)
            x_hit = ox + t_hit * dx
            inside = hit & (np.abs(k_hit) <= self.rows_each_side) & (x_hit >= 0)
            inside &= x_hit <= self.extent
            ground = self._ground(ox + t_g * dx, oy + t_g * dy, a, c)
            # Crop not met in a volume: flat strips (or a ray grazing a volume's foot).
            nearest = self._nearest(oy + t_g * dy, ox + t_g * dx, c)
        out = np.where(hit, np.uint8(BACKGROUND), ground)
        out[inside] = CROP
        rows = np.where(inside, k_hit, np.where(out == CROP, nearest, NO_ROW))
        return out.astype(np.uint8), rows.astype(np.int8)

    def ground_t(self) -> F32:
        """(1, N) ray parameter of each ray's ground point (inf: none, or beyond the terrain)."""
        dz = self.dirs[None, :, 2]
        if self.terrain is None:
            with np.errstate(divide="ignore"):
                return np.where(dz < -1e-6, -np.float32(self.origin[2]) / dz, np.float32(np.inf))
        d = self.dirs
        t = self.terrain.intersect(self.origin, d[:, 0], d[:, 1], d[:, 2])
        return np.where(np.isfinite(t), t, np.float32(np.inf)).astype(np.float32)[None]

    def _terrain_hit(
        self, t_g: F32, heights: F32, halves: F32, shape: str, c: np.float32
    ) -> tuple[F32, NDArray[np.int8]]:
        """`_first_hit` over the terrain: each row linearised along the ray at its own entry.

        A row's volume stands on the ground; along a ray, the bent lateral and the height
        above the ground are linearised at a reference point (`_along`): first where the ray
        crosses the row's middle before its ground point (else the ground point), then
        `PASSES` times at the entry found (a fixed point: the error is second order in the
        step, the ground's and the bend's curvature times its square).
        """
        assert self.terrain is not None
        ground = np.isfinite(t_g)
        t0 = np.where(ground, t_g, np.float32(0.0))
        y0, dy, _, _ = self._along(t0, c)
        s, n = np.float32(self.spacing), self.rows_each_side + 1
        shape_mn = (len(heights), self.dirs.shape[0])
        best = np.full(shape_mn, np.inf, np.float32)
        row = np.full(shape_mn, NO_ROW, np.int8)
        for k in range(-n, n + 1):
            h, a = heights[:, k + n : k + n + 1], halves[:, k + n : k + n + 1]
            if not (h >= FLAT).any():
                continue
            t_mid = (np.float32(k) * s - y0) / dy
            ref = np.where((t_mid > 0) & (t_mid < t0), t_mid, t0)
            for _ in range(1 + PASSES):
                ry0, rdy, oz, dz = self._along(ref, c)
                enter, ok = _entry(ry0 - np.float32(k) * s, rdy, oz, dz, t_g, h, a, shape)
                ref = np.where(ok, enter, ref)
            closer = ok & (enter < best)
            best = np.where(closer, enter, best)
            row = np.where(closer, np.int8(k), row)
        return best, row

    def _along(self, t: F32, c: np.float32) -> tuple[F32, F32, F32, F32]:
        """Linearise a ray's bent lateral and height above the terrain at parameter t.

        Returns (y0, dy, z0, dz): lateral ``y0 + t dy`` and height ``z0 + t dz``, exact at t.
        """
        assert self.terrain is not None
        ter = self.terrain
        ox, oy, oz = (np.float32(v) for v in self.origin)
        dx, dy, dz = (self.dirs[None, :, i] for i in range(3))
        x, y = ox + t * dx, oy + t * dy
        rate_y = dy - c * x * dx
        cs, sn = np.float32(math.cos(ter.heading)), np.float32(math.sin(ter.heading))
        ex, ey = x - np.float32(ter.origin[0]), y - np.float32(ter.origin[1])
        along, lat = cs * ex + sn * ey, cs * ey - sn * ex
        rs, rl = cs * dx + sn * dy, cs * dy - sn * dx
        h, dh = _poly(ter.height, along)
        cr, dcr = _poly(ter.cross, along)
        rate_z = dz - ((dh + dcr * lat) * rs + cr * rl)
        z = oz + t * dz - (h + cr * lat)
        return y - 0.5 * c * x * x - t * rate_y, rate_y, z - t * rate_z, rate_z

    def _bent(self, y: F32, x: F32, c: np.float32) -> F32:
        return np.asarray(y - 0.5 * c * x * x, np.float32)

    def _nearest(self, y: F32, x: F32, c: np.float32) -> NDArray[np.int8]:
        k = np.rint(np.nan_to_num(self._bent(y, x, c) / np.float32(self.spacing)))
        return np.asarray(np.clip(k, -100, 100), np.int8)

    def _ground(self, x: F32, y: F32, a: F32, c: np.float32) -> NDArray[np.uint8]:
        """(M, N) `StraightRows` labels of the rays' ground points, for half-widths a (M, R)."""
        s, n = np.float32(self.spacing), self.rows_each_side
        yb = self._bent(y, x, c)
        k = np.rint(np.nan_to_num(yb / s))
        d = np.abs(yb - k * s)
        ahead = (x >= 0) & (x <= self.extent)
        col = np.clip(k + n + 1, 0, 2 * n + 2).astype(np.intp)
        half = np.take_along_axis(a, np.broadcast_to(col, (len(a), col.shape[1])), axis=1)
        crop = ahead & (d <= half) & (np.abs(k) <= n)
        lane = ahead & ~crop & (np.abs(yb) < n * s)
        return np.where(crop, np.uint8(CROP), np.where(lane, np.uint8(LANE), np.uint8(0)))

    def _first_hit(
        self, x_ref: F32, t_g: F32, heights: F32, halves: F32, shape: str, c: np.float32
    ) -> tuple[F32, NDArray[np.int8]]:
        """(M, N) first entry into a row volume (inf: none before the ground) and its row.

        `heights`, `halves`: (M, 2n + 3) each relative row's height and half-width.
        """
        ox, oy, oz = (np.float32(v) for v in self.origin)
        dx, dz = self.dirs[None, :, 0], self.dirs[None, :, 2]
        # The bent lateral y - c x^2 / 2 along each ray, linearised at x_ref: y0 + t dy.
        dy = self.dirs[None, :, 1] - c * x_ref * dx
        y0 = oy - c * x_ref * ox + 0.5 * c * x_ref * x_ref
        s, n = np.float32(self.spacing), self.rows_each_side + 1
        best = np.full(x_ref.shape, np.inf, np.float32)
        row = np.full(x_ref.shape, NO_ROW, np.int8)
        for k in range(-n, n + 1):
            h, a = heights[:, k + n : k + n + 1], halves[:, k + n : k + n + 1]
            rel = y0 - np.float32(k) * s
            enter, ok = _entry(rel, dy, oz, dz, t_g, h, a, shape)
            closer = ok & (enter < best)
            best = np.where(closer, enter, best)
            row = np.where(closer, np.int8(k), row)
        return best, row


def _poly(coef: tuple[float, ...], u: F32) -> tuple[F32, F32]:
    """Return a polynomial (ascending coefficients) and its derivative at u, float32 (Horner)."""
    p = np.zeros_like(u)
    dp = np.zeros_like(u)
    for a in reversed(coef):
        dp = dp * u + p
        p = p * u + np.float32(a)
    return p, dp


def _entry(
    rel: F32, dy: F32, oz: F32 | np.float32, dz: F32, t_g: F32, h: F32, a: F32, shape: str
) -> tuple[F32, NDArray[np.bool_]]:
    """Where a ray enters one row's volume, and whether it does before the ground.

    The ray in the row's coordinates: lateral offset from the row's middle ``rel + t dy``,
    height above the ground ``oz + t dz``; `h`, `a` the row's height and half-width.
    """
    tall = h >= FLAT
    if shape == "box":
        t_top = np.where(dz < -1e-6, (h - oz) / dz, np.float32(np.inf))
        lo = np.where(dy != 0, (-a - rel) / dy, np.where(np.abs(rel) <= a, -np.inf, np.inf))
        hi = np.where(dy != 0, (a - rel) / dy, np.where(np.abs(rel) <= a, np.inf, -np.inf))
        enter = np.maximum(t_top, np.minimum(lo, hi))
        ok = enter <= np.minimum(t_g, np.maximum(lo, hi))
    else:
        hh = np.where(tall, h, np.float32(1.0))
        qa = (dy / a) ** 2 + (dz / hh) ** 2
        qb = 2 * (rel * dy / (a * a) + oz * dz / (hh * hh))
        qc = (rel / a) ** 2 + (oz / hh) ** 2 - 1
        disc = qb * qb - 4 * qa * qc
        enter = (-qb - np.sqrt(np.maximum(disc, 0))) / (2 * qa)
        ok = (disc >= 0) & (enter > 0) & (enter <= t_g)
    return enter, ok & tall
