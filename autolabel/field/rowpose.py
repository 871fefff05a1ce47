"""Row-relative pose: where a robot base is relative to the nearest crop-row centreline.

For each base position the nearest point on any centreline (polylines in the local frame) is
found with a shapely STRtree over the centreline segments. The local row direction there is
the principal axis (a total-least-squares line fit) of the centreline sampled at `FIT_SAMPLES`
stations evenly spread over `window` metres of arc length centred on that point (slid inward
to stay on the row near its ends). A row's
direction of travel is whichever way the robot drives it: the fitted direction is flipped to
lie within 90 degrees of the robot's yaw.

The row frame has its origin on that fitted line where it passes abeam of the base, x along the
direction of travel, y left, z up, so the base sits at x = 0, y = `lateral_offset`, yaw =
`heading_error`. The origin is within millimetres of the nearest centreline point; exactly on
it when the fit and the nearest segment agree (a straight row).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from autolabel.transform import wrap_angle

F64 = NDArray[np.float64]
FIT_SAMPLES = 9


class RowPose(NamedTuple):
    """Row-relative poses of N bases; arrays (N,). Missing poses give row -1 and NaN."""

    row: NDArray[np.int64]
    """Id of the nearest row, -1 where the pose is missing."""
    lateral_offset: F64
    """Base y in the row frame (m): positive when left of the centreline looking along travel."""
    heading_error: F64
    """Robot yaw minus the row's direction of travel (rad), wrapped to (-pi, pi]."""
    along_row: F64
    """Arc length (m) of the nearest point from the row's first point; < 0 before it."""
    direction: F64
    """Local-frame yaw (rad) of the row frame's x axis: the row's direction of travel."""
    on_row: NDArray[np.bool_]
    """True where the base is over a surveyed row: within half a lane spacing of its
    centreline and between its ends."""


def _distinct(line: F64) -> F64:
    """Drop points that repeat the one before (a zero-length segment has no direction)."""
    keep = np.concatenate([[True], np.hypot(*np.diff(line, axis=0).T) > 1e-9])
    out: F64 = line[keep]
    return out


class Polylines:
    """Centrelines (M_i, 2) in the local frame, indexed for nearest-point queries."""

    def __init__(self, ids: Sequence[int], lines: Sequence[F64], surveyed: Sequence[bool]) -> None:
        if not lines:
            raise ValueError("no centrelines")
        self.ids = np.asarray(ids, dtype=np.int64)
        self.surveyed = np.asarray(surveyed, dtype=bool)
        pts = [_distinct(np.asarray(line, dtype=np.float64)[:, :2]) for line in lines]
        seg_len = [np.hypot(*np.diff(p, axis=0).T) for p in pts]
        self.length = np.array([s.sum() for s in seg_len])
        # One concatenated station axis; rows are 1 m apart on it so none interpolates into
        # another.
        starts = np.concatenate([[0.0], np.cumsum(self.length + 1.0)[:-1]])
        self.start = starts
        self.vx = np.concatenate([p[:, 0] for p in pts])
        self.vy = np.concatenate([p[:, 1] for p in pts])
        self.vs = np.concatenate(
            [
                s0 + np.concatenate([[0.0], np.cumsum(s)])
                for s0, s in zip(starts, seg_len, strict=True)
            ]
        )
        first = np.cumsum([0] + [len(p) for p in pts])[:-1]
        # Segment k runs from vertex a[k] to a[k] + 1 and belongs to row index seg_row[k].
        self.seg_a = np.concatenate(
            [f + np.arange(len(p) - 1) for f, p in zip(first, pts, strict=True)]
        )
        self.seg_row = np.concatenate([np.full(len(p) - 1, i) for i, p in enumerate(pts)])
        self.seg_first = np.concatenate([np.arange(len(p) - 1) == 0 for p in pts])
        self.seg_last = np.concatenate([np.arange(len(p) - 1) == len(p) - 2 for p in pts])
        a = np.stack([self.vx[self.seg_a], self.vy[self.seg_a]], axis=1)
        b = np.stack([self.vx[self.seg_a + 1], self.vy[self.seg_a + 1]], axis=1)
        self.tree = shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1)))

    def nearest(self, x: F64, y: F64) -> tuple[NDArray[np.intp], F64]:
        """Return the nearest segment of each point and its parameter t along it.

        t is clipped to [0, 1] except before a row's first and after its last point, where the
        end segment is extended.
        """
        seg = np.zeros(x.shape, dtype=np.intp)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            idx = self.tree.query_nearest(shapely.points(x[ok], y[ok]), all_matches=False)
            seg[np.flatnonzero(ok)[idx[0]]] = idx[1]
        a, b = self.seg_a[seg], self.seg_a[seg] + 1
        dx, dy = self.vx[b] - self.vx[a], self.vy[b] - self.vy[a]
        t = ((x - self.vx[a]) * dx + (y - self.vy[a]) * dy) / (dx * dx + dy * dy)
        lo = np.where(self.seg_first[seg], -np.inf, 0.0)
        hi = np.where(self.seg_last[seg], np.inf, 1.0)
        t = np.clip(t, lo, hi)
        t[~ok] = np.nan
        return seg, t

    def fit_direction(self, seg: NDArray[np.intp], station: F64, window: float) -> F64:
        """Return the yaw (rad) of a line fit to each row over `window` m around `station`.

        `station` is on the concatenated axis; the fitted direction points the way the row's
        points are ordered.
        """
        r = self.seg_row[seg]
        # The window slides inside the row near its ends (and is the whole of a short row).
        half = np.minimum(0.5 * window, 0.5 * self.length[r])
        centre = np.clip(station, self.start[r] + half, self.start[r] + self.length[r] - half)
        s = centre[:, None] + np.linspace(-1.0, 1.0, FIT_SAMPLES)[None, :] * half[:, None]
        px = np.interp(s, self.vs, self.vx)
        py = np.interp(s, self.vs, self.vy)
        px -= px.mean(axis=1, keepdims=True)
        py -= py.mean(axis=1, keepdims=True)
        sxx, syy, sxy = (px * px).sum(1), (py * py).sum(1), (px * py).sum(1)
        angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        a = self.seg_a[seg]
        seg_yaw = np.arctan2(self.vy[a + 1] - self.vy[a], self.vx[a + 1] - self.vx[a])
        out: F64 = np.where(np.cos(angle - seg_yaw) < 0.0, angle + np.pi, angle)
        return out

    def pose(
        self,
        x: ArrayLike,
        y: ArrayLike,
        yaw: ArrayLike,
        *,
        window: float,
        half_width: float,
    ) -> RowPose:
        """Return the row-relative pose of bases at local (x, y) (m) with yaw (rad).

        `half_width` is how far from a surveyed centreline a base still counts as on it.
        """
        x_a, y_a, yaw_a = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (x, y, yaw))
        x_a, y_a, yaw_a = np.broadcast_arrays(x_a, y_a, yaw_a)
        seg, t = self.nearest(x_a, y_a)
        a = self.seg_a[seg]
        seg_len = self.vs[a + 1] - self.vs[a]
        station = self.vs[a] + np.nan_to_num(t) * seg_len
        fx = self.vx[a] + np.nan_to_num(t) * (self.vx[a + 1] - self.vx[a])
        fy = self.vy[a] + np.nan_to_num(t) * (self.vy[a + 1] - self.vy[a])
        fitted = self.fit_direction(seg, station, window)
        # The row's direction of travel is the way the robot faces along it.
        known_yaw = np.isfinite(yaw_a)
        back = known_yaw & (np.cos(yaw_a - fitted) < 0.0)
        direction = wrap_angle(np.where(back, fitted + np.pi, fitted))
        c, s = np.cos(direction), np.sin(direction)
        lateral = c * (y_a - fy) - s * (x_a - fx)
        heading = wrap_angle(yaw_a - direction)
        r = self.seg_row[seg]
        along = station - self.start[r]
        missing = ~np.isfinite(t)
        inside = (along >= 0.0) & (along <= self.length[r]) & (np.abs(lateral) <= half_width)
        on_row = ~missing & inside & self.surveyed[r]
        row = np.where(missing, -1, self.ids[r])
        for arr in (lateral, heading, along, direction):
            arr[missing] = np.nan
        return RowPose(row, lateral, heading, along, direction, on_row)
