"""Which rays from one point meet a set of segments within a stretch of each ray.

A camera's rays all leave its position, so the ground track of every ray (its (x, y) as it
runs through a layer over the ground, on the plane or on a terrain) lies on a half-line out
of the camera's foot. The segments such a track can meet are those whose azimuth range, seen
from the foot, holds the ray's azimuth: `Fan` buckets segments (`autolabel.field.crossing`'s
`Segments`) by that range, as `SegmentIndex` buckets them by y, so each ray is tested only
against the few segments in its direction. The test solves the track's line against each
candidate segment in the rays' precision, one compiled pass per ray (numba) that stops at
the first segment met: a ray meets segment s where its parameter t lies in [t0, t1] (t0 per
ray and per polygon: a canopy layer's top may differ per row) and the crossing lies on the
segment (its ends included).

The canopy labeller (`autolabel.label.canopy`) asks this of the crop polygons' edges: a track
that starts outside every crop polygon enters one exactly where it first meets an edge.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.field.crossing import Index, Segments
from autolabel.field.newton import compile_kernel

F64 = NDArray[np.float64]
Floats = NDArray[np.floating]
BUCKETS = 2048
"""Azimuth buckets over the full turn (0.18 degrees each)."""


@dataclass(frozen=True, eq=False)
class Fan:
    """Segments relative to a centre, bucketed by the azimuth range they cover from it."""

    x1: F64
    y1: F64
    x2: F64
    y2: F64
    part: Index
    """(S,) the polygon each segment bounds."""
    starts: Index
    """(BUCKETS + 1,) CSR offsets into `entries` per azimuth bucket."""
    entries: Index

    @classmethod
    def of(cls, segs: Segments, centre: tuple[float, float]) -> Fan:
        """Bucket `segs` (their frame) by azimuth seen from `centre` (same frame)."""
        x1, y1 = segs.x1 - centre[0], segs.y1 - centre[1]
        x2, y2 = segs.x2 - centre[0], segs.y2 - centre[1]
        a1, a2 = np.arctan2(y1, x1), np.arctan2(y2, x2)
        lo, hi = np.minimum(a1, a2), np.maximum(a1, a2)
        # The shorter way round: a segment whose ends lie more than half a turn apart in
        # azimuth crosses the cut at +-pi (a segment through the centre: both ways, all of it).
        wraps = hi - lo > math.pi
        through = np.abs(x1 * y2 - y1 * x2) <= 1e-12 * (np.hypot(x1, y1) + np.hypot(x2, y2)) ** 2
        through &= x1 * x2 + y1 * y2 <= 0
        w = 2.0 * math.pi / BUCKETS
        first = np.floor((lo + math.pi) / w).astype(np.intp) - 1
        last = np.floor((hi + math.pi) / w).astype(np.intp) + 1
        # A wrapping segment covers [hi, pi] and [-pi, lo]: buckets last - 2 .. first + 2 + B.
        first, last = np.where(wraps, last - 2, first), np.where(wraps, first + 2 + BUCKETS, last)
        first = np.where(through, 0, first)
        last = np.where(through, BUCKETS - 1, last)
        n = last - first + 1
        seg = np.repeat(np.arange(len(x1)), n)
        bucket = (np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n) + first[seg]) % BUCKETS
        order = np.argsort(bucket, kind="stable")
        starts = np.zeros(BUCKETS + 1, np.intp)
        np.cumsum(np.bincount(bucket, minlength=BUCKETS), out=starts[1:])
        return cls(x1, y1, x2, y2, segs.part, starts, seg[order])

    def meets(
        self,
        dx: Floats,
        dy: Floats,
        t0: Floats,
        level: Index,
        t1: Floats,
        skip: NDArray[np.bool_] | None = None,
    ) -> NDArray[np.bool_]:
        """Return whether each ray's track meets a segment for t in [t0, t1].

        Args:
            dx: (N,) the rays' x per unit of t (from the centre).
            dy: (N,) their y.
            t0: (L, N) where each ray's stretch starts, per level of `level`.
            level: (K,) the row of `t0` that holds the start for each polygon.
            t1: (N,) where each stretch ends.
            skip: (N,) rays whose answer the caller does not need (False for them).
        """
        out = np.zeros(len(dx), np.bool_)
        skip = out if skip is None else skip
        if not len(self.entries):
            return out
        ex, ey = self.x2 - self.x1, self.y2 - self.y1
        # centre + t (px, py) = (x1, y1) + u (ex, ey): t = cross / den, with a cross per segment.
        cross = self.x1 * ey - self.y1 * ex
        lev = level[self.part]
        near, far = self._reach()
        # In the rays' precision: segment ends relative to the centre are metres, so float32
        # places a crossing within a micrometre or so.
        f = dx.dtype
        sx, sy, wx, wy, cr = (a.astype(f) for a in (ex, ey, self.x1, self.y1, cross))
        w = 2.0 * math.pi / BUCKETS
        with np.errstate(invalid="ignore"):
            r = np.hypot(dx, dy)
            b = np.floor((np.arctan2(dy, dx).astype(np.float64) + math.pi) / w).astype(np.intp)
            np.clip(b, 0, BUCKETS - 1, out=b)
        segs = (self.starts, self.entries, sx, sy, wx, wy, cr)
        t0 = np.ascontiguousarray(t0)
        _compiled()(dx, dy, r, b, t0, t1, skip, lev, near, far, *segs, out)
        return out

    def _reach(self) -> tuple[F64, F64]:
        """Return per bucket the least and greatest distance from the centre of its segments."""
        x1, y1, x2, y2 = self.x1, self.y1, self.x2, self.y2
        ex, ey = x2 - x1, y2 - y1
        length2 = ex * ex + ey * ey
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.clip(-(x1 * ex + y1 * ey) / length2, 0.0, 1.0)
        closest = np.hypot(x1 + u * ex, y1 + u * ey)
        farthest = np.maximum(np.hypot(x1, y1), np.hypot(x2, y2))
        bucket = np.repeat(np.arange(BUCKETS), np.diff(self.starts))
        near = np.full(BUCKETS, np.inf)
        far = np.full(BUCKETS, -np.inf)
        np.minimum.at(near, bucket, closest[self.entries])
        np.maximum.at(far, bucket, farthest[self.entries])
        # Rounding of the radii (the test itself is exact): a millimetre either way.
        return near - 1e-3, far + 1e-3


def _meets_pass(
    dx: Floats,
    dy: Floats,
    radius: Floats,
    bucket: Index,
    t0: Floats,
    t1: Floats,
    skip: NDArray[np.bool_],
    lev: Index,
    near: F64,
    far: F64,
    starts: Index,
    entries: Index,
    sx: Floats,
    sy: Floats,
    wx: Floats,
    wy: Floats,
    cr: Floats,
    out: NDArray[np.bool_],
) -> None:
    """The kernel of `Fan.meets`: per ray, its bucket's segments until one is met.

    A ray (its track's length per unit of t, its azimuth's bucket) is looked at only if its
    stretch reaches into the radii its direction's segments span. Per (ray, segment), in the
    rays' type: the track meets the segment where 0 <= u <= 1 and t0 <= t <= t1, all times
    |den| (the whole-array form's operations).
    """
    zero = sx.dtype.type(0.0)
    for ray in range(len(dx)):
        if skip[ray]:
            continue
        px, py, end, r, b = dx[ray], dy[ray], t1[ray], radius[ray], bucket[ray]
        start = t0[0, ray]
        for level in range(1, len(t0)):  # np.minimum's: NaN if any is
            v = t0[level, ray]
            start = v if (v < start or math.isnan(v)) else start
        if not (end * r >= near[b] and start * r <= far[b] and end >= start):
            continue
        for e in range(starts[b], starts[b + 1]):
            seg = entries[e]
            den = px * sy[seg] - py * sx[seg]
            u = wx[seg] * py - wy[seg] * px
            c = cr[seg]
            if den < zero:
                den, u, c = -den, -u, -c
            lo = t0[lev[seg], ray] if len(t0) > 1 else start
            if u >= zero and u <= den and c >= lo * den and c <= end * den:
                out[ray] = True
                break


@functools.cache
def _compiled() -> Any:
    """Return `_meets_pass` compiled (`autolabel.field.newton.compile_kernel`)."""
    return compile_kernel(_meets_pass)
