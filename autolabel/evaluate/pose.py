"""The row pose read from a label mask: the lateral offset and heading that best explain it.

Paper III reads the robot's heading and lateral offset from a network's predicted mask and
compares them with GNSS. Here the mask is fitted with the project stage's own geometry: for a
candidate shift `d` (m, along the ground's lateral axis) and turn `psi` (rad) of the base, the
field map's labeller is asked for the label of every sampled pixel's ground point, and the
candidate whose labels agree with the most mask pixels wins. The truth's pose therefore fits
its own mask exactly.

The ground point of a pixel in the *planar base frame* (origin under the base, x along its
heading, z up; roll and pitch applied) does not depend on the candidate, so it is computed once
per frame; a candidate only moves and turns those points in the ground plane, vectorised over
all candidates and pixels at once. The search is coarse to fine: a grid of candidates on a
coarse pixel grid, then finer grids on finer pixel grids around the best (ties: their mean).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.field.ground import (
    BACKGROUND,
    IGNORE,
    Ground,
    GroundLabeller,
    StraightRows,
    label_rows,
)
from autolabel.transform import Rigid, rot_z

F64 = NDArray[np.float64]
Mask = NDArray[np.uint8]
_CHUNK = 2_000_000
"""Ground points labelled per labeller call (bounds the temporaries)."""


@dataclass(frozen=True, slots=True)
class Search:
    """The coarse-to-fine search: half-ranges of the first grid, steps per axis, pixel budgets.

    Each level's grid spans one step of the level before on each side of its best candidate.
    """

    lateral: float = 0.5
    """Half-range of the first level's lateral shifts, m. Keep it under half the lane spacing:
    rows shifted by one spacing look alike, and the fit would snap to a neighbouring row."""
    heading: float = math.radians(10.0)
    """Half-range of the first level's turns, rad."""
    steps: tuple[int, ...] = (21, 11, 11)
    """Candidates per axis at each level (odd, so the centre is tried)."""
    pixels: tuple[int, ...] = (4_000, 16_000, 64_000)
    """Sampled pixels of each level (a regular grid of about that many)."""


@dataclass(frozen=True, slots=True)
class PoseFit:
    """The fitted pose relative to the reference pose the ground was built for."""

    lateral: float
    """Fitted minus reference lateral offset, m (NaN when the mask shows no crop or lane where
    the field map could be seen)."""
    heading: float
    """Fitted minus reference heading, rad (NaN likewise)."""
    agreement: float
    """Fraction of the scored pixels whose fitted label equals the mask's."""


@dataclass(frozen=True, slots=True)
class _Level:
    stride: int
    index: NDArray[np.intp]
    """Flat image indices of the sampled pixels that have a ray."""
    rays: F64
    """(N, 3) their rays in the optical frame."""


class PoseFitter:
    """Fit row poses to masks of one camera on one mount; sampled rays are computed once.

    Args:
        camera: The frames' camera.
        T_base_camera: The camera mount (optical frame in the base frame).
        search: The search grids.
    """

    def __init__(self, camera: CameraModel, T_base_camera: Rigid, search: Search | None = None):
        self.search = search or Search()
        if len(self.search.steps) != len(self.search.pixels) or not self.search.steps:
            raise ValueError("give one pixel budget per search level")
        self.width, self.height = int(camera.width), int(camera.height)
        self.mount = T_base_camera
        self._levels = [self._level(camera, n) for n in self.search.pixels]

    def _level(self, camera: CameraModel, budget: int) -> _Level:
        stride = max(1, math.ceil(math.sqrt(self.width * self.height / budget)))
        u, v = np.meshgrid(
            np.arange(0, self.width, stride, dtype=np.float64),
            np.arange(0, self.height, stride, dtype=np.float64),
        )
        rays = camera.pixel_to_ray(np.stack([u.ravel(), v.ravel()], axis=1))
        ok = np.isfinite(rays).all(axis=1)
        index = (v.ravel()[ok] * self.width + u.ravel()[ok]).astype(np.intp)
        return _Level(stride, index, rays[ok])

    def fit(
        self,
        mask: Mask,
        ground: Ground,
        lateral_axis: tuple[float, float] = (0.0, 1.0),
        clip_extent: float | None = None,
    ) -> PoseFit:
        """Return the shift and turn of the base that best explain a mask.

        Args:
            mask: (H, W) uint8 ids of the camera's image (255: not scored).
            ground: The reference pose's ground (`T_ground_base` and labeller), as the
                project stage builds it.
            lateral_axis: Unit ground-frame direction a positive lateral shift moves the base
                (the row frame's y: (0, 1) for the `local` geometry).
            clip_extent: Label only ground points whose planar base-frame x is in
                [0, clip_extent] (the `map` geometry's look-ahead, which moves with the base);
                None when the labeller clips itself.
        """
        if mask.shape != (self.height, self.width):
            raise ValueError(f"mask {mask.shape} is not the camera's {(self.height, self.width)}")
        T = ground.T_ground_base
        R = T.rotation
        yaw0 = math.atan2(R[1, 0], R[0, 0])
        # The camera in the planar base frame: the base's roll and pitch, its height.
        tilt = Rigid(rot_z(-yaw0) @ R, np.array([0.0, 0.0, T.translation[2]])) @ self.mount
        origin = np.asarray(T.translation[:2], dtype=np.float64)
        axis = np.asarray(lateral_axis, dtype=np.float64)
        flat = mask.reshape(-1)
        best = (0.0, 0.0)
        lat, head = self.search.lateral, self.search.heading
        agreement = math.nan
        for i, (level, steps) in enumerate(zip(self._levels, self.search.steps, strict=True)):
            points, inside, const = self._footprint(level, tilt, flat, clip_extent)
            want = flat[level.index][inside]
            scored = want != IGNORE
            d = best[0] + np.linspace(-lat, lat, steps)
            psi = best[1] + np.linspace(-head, head, steps)
            dd, pp = (a.ravel() for a in np.meshgrid(d, psi, indexing="ij"))
            hits = self._agreement(
                points[scored], want[scored], origin, axis, yaw0, dd, pp, ground.labeller
            )
            top = hits == hits.max()
            if i == 0 and (top.all() or not (want[scored] != BACKGROUND).any()):
                return PoseFit(math.nan, math.nan, math.nan)  # no crop or lane to fit
            best = (float(dd[top].mean()), float(pp[top].mean()))
            total = int(np.count_nonzero(flat[level.index] != IGNORE))
            agreement = (int(hits.max()) + const) / total if total else math.nan
            lat, head = 2 * lat / (steps - 1), 2 * head / (steps - 1)
        return PoseFit(best[0], best[1], agreement)

    def _footprint(
        self, level: _Level, tilt: Rigid, flat: Mask, clip: float | None
    ) -> tuple[F64, NDArray[np.bool_], int]:
        """Return planar base-frame ground points of the level's pixels that can be labelled.

        Also the mask of those pixels among the level's, and how many of the others the mask
        scores as background (they agree with every candidate).
        """
        d = tilt.rotate(level.rays)
        c = tilt.translation  # the camera's optical centre
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(d[:, 2] < 0, -c[2] / d[:, 2], np.nan)
        xy = c[:2] + lam[:, None] * d[:, :2]
        inside = np.isfinite(lam)
        if clip is not None:
            with np.errstate(invalid="ignore"):
                inside &= (xy[:, 0] >= 0.0) & (xy[:, 0] <= clip)
        const = int(np.count_nonzero(flat[level.index][~inside] == BACKGROUND))
        return xy[inside], inside, const

    def _agreement(
        self,
        points: F64,
        want: Mask,
        origin: F64,
        axis: F64,
        yaw0: float,
        shifts: F64,
        turns: F64,
        labeller: GroundLabeller,
    ) -> NDArray[np.int64]:
        """Return, per candidate, how many points the labeller labels as `want`."""
        n = len(points)
        out = np.zeros(len(shifts), dtype=np.int64)
        if n == 0:
            return out
        per = max(1, _CHUNK // n)
        # Work buffers reused by every chunk (fresh temporaries this large cost page faults);
        # straight rows label the coordinates in place (as their `label` does on copies).
        rows = labeller if isinstance(labeller, StraightRows) else None
        bx, by, bt = (np.empty(per * n, dtype=np.float64) for _ in range(3))
        work = [np.empty(per * n, dtype=np.bool_) for _ in range(5)] if rows else []
        px, py = points[:, 0], points[:, 1]
        for start in range(0, len(shifts), per):
            s, t = shifts[start : start + per], yaw0 + turns[start : start + per]
            c, sn = np.cos(t)[:, None], np.sin(t)[:, None]
            m = len(s) * n
            x, y, tmp = (b[:m].reshape(len(s), n) for b in (bx, by, bt))
            # x = origin + s * axis + c * px - sn * py, y = ... + sn * px + c * py, evaluated
            # in that order (a + b == b + a exactly), into the buffers.
            np.multiply(c, px, out=x)
            x += origin[0] + s[:, None] * axis[0]
            x -= np.multiply(sn, py, out=tmp)
            np.multiply(sn, px, out=y)
            y += origin[1] + s[:, None] * axis[1]
            y += np.multiply(c, py, out=tmp)
            if rows is not None:
                labels = label_rows(rows, x.reshape(-1), y.reshape(-1), bt[:m], work)
            else:
                labels = labeller.label(np.stack([x.ravel(), y.ravel()], axis=1))
            same = labels.reshape(len(s), n) == want
            out[start : start + len(s)] = np.count_nonzero(same, axis=1)
        return out
