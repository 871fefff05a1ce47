"""Exact point-in-polygon, the one home: every exact label of a point against polygon edges.

Every labeller that must give shapely's labels near an edge (the raster's edge cells, the map
windows, the pose fit's edge map) decides them here, on one set of segments (`Segments`) and
one float64 sign test (`orientation`):

- `SegmentIndex.contains`: the test GEOS runs for shapely's `contains_xy`
  (`RayCrossingCounter`): a point is inside when a ray from it towards +x crosses the boundary
  an odd number of times, counting a segment when one end is strictly above the point and the
  other at or below it. A point on the boundary (on a segment or a vertex) is not contained
  (shapely's `contains`; `covers` adds the boundary). Segments are bucketed per polygon by y,
  so a point is tested only against the few segments of the polygons asked about whose
  y-range covers it.
- `sides`: the same answer from one segment's side, for a point no other edge comes near.
- `crossing`: whether the straight path between two points crosses a segment, to carry a
  known point's polygons to a point nearby (the pose fit's bucket centres).

The orientation of a point against a segment is taken in float64 with Shewchuk's error bound
for that determinant; the few points whose sign the bound cannot certify (within ~1e-16
relative of a segment's line) are tested again in exact rational arithmetic (`fractions`),
as GEOS's own exact orientation would. Only the points a caller's `slack` names stay unsure.

Long because it is the one home of the exact test: the segments, the sign test, the index and
its exact fallback are what every exact labeller shares, so they stay together.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

F64 = NDArray[np.float64]
Index = NDArray[np.intp]
_EPS = float(np.finfo(np.float64).eps) / 2.0
_ERRBOUND = (3.0 + 16.0 * _EPS) * _EPS
"""Shewchuk's `ccwerrboundA`: |det| above this times the sum of the products is exact in sign."""
MAX_BUCKETS = 4096
"""Buckets per polygon at most (the bucket height grows for tall polygons)."""


def polygon_segments(geom: BaseGeometry) -> tuple[F64, F64, F64, F64, NDArray[np.bool_]]:
    """Return (x1, y1, x2, y2) of every ring segment of a geometry's polygonal parts.

    Also returns, per segment, whether the polygon's interior lies to its left.
    """
    polys = [p for p in shapely.get_parts(geom) if isinstance(p, shapely.Polygon)]
    rings = [r for p in polys for r in shapely.get_rings(p)]
    if not rings:
        empty = np.empty(0)
        return empty, empty, empty, empty, np.empty(0, np.bool_)
    xy, ring = shapely.get_coordinates(rings, return_index=True)
    holes = np.array([i > 0 for p in polys for i in range(1 + len(p.interiors))])
    # Interior on the left: a counter-clockwise shell, or a clockwise hole.
    left = shapely.is_ccw(rings) != holes
    same = ring[1:] == ring[:-1]
    a, b = xy[:-1][same], xy[1:][same]
    return a[:, 0].copy(), a[:, 1].copy(), b[:, 0].copy(), b[:, 1].copy(), left[ring[1:][same]]


def orientation(
    x1: F64, y1: F64, x2: F64, y2: F64, px: F64, py: F64, slack: float | F64 = 0.0
) -> tuple[F64, NDArray[np.bool_]]:
    """Return the orientation determinant of (p1, p2, p), and whether float64 got its sign.

    The determinant is > 0 when p lies left of p1 -> p2. With `slack` > 0 the sign also counts
    as unknown for a point within about `slack` m of the line (|det| / L1 length <= slack);
    `slack` is one distance or one per segment.
    """
    det, bound = _determinant(x1, y1, x2, y2, px, py)
    if np.any(slack):
        bound += slack * (np.abs(x2 - x1) + np.abs(y2 - y1))
    return det, np.abs(det) > bound


def _determinant(x1: F64, y1: F64, x2: F64, y2: F64, px: F64, py: F64) -> tuple[F64, F64]:
    """Return the orientation determinant and the bound on its float64 error (Shewchuk's)."""
    left = (x1 - px) * (y2 - py)
    right = (y1 - py) * (x2 - px)
    det = left - right
    return det, _ERRBOUND * (np.abs(left) + np.abs(right))


def sides(
    segs: Segments, s: Index, x: F64, y: F64, slack: float | F64 = 0.0
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Return whether points (N,) lie left of their segments `s` (N,), and which signs are sure.

    A point no other edge comes near is inside a polygon that `s` bounds exactly when it lies
    on the polygon's side. `slack` as `orientation` (one distance, or one per segment of
    `segs`).
    """
    det, bound = _determinant(segs.x1[s], segs.y1[s], segs.x2[s], segs.y2[s], x, y)
    if np.any(slack):
        # `orientation`'s slack, formed per segment and then gathered (the points are many).
        bound += (slack * (np.abs(segs.x2 - segs.x1) + np.abs(segs.y2 - segs.y1)))[s]
    return det > 0, np.abs(det) > bound


def crossing(
    px: F64, py: F64, qx: F64, qy: F64, x1: F64, y1: F64, x2: F64, y2: F64
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Return whether paths p -> q cross segments (x1, y1) -> (x2, y2) properly, and the unsure.

    A crossing is certain when both pairs of orientation signs are certain and opposite; no
    crossing when either pair is certain and alike. Anything else (a path through a vertex,
    an end on a segment's line) is unsure.
    """
    o1, s1 = orientation(x1, y1, x2, y2, px, py)
    o2, s2 = orientation(x1, y1, x2, y2, qx, qy)
    o3, s3 = orientation(px, py, qx, qy, x1, y1)
    o4, s4 = orientation(px, py, qx, qy, x2, y2)
    known12, known34 = s1 & s2, s3 & s4
    apart12, apart34 = (o1 > 0) != (o2 > 0), (o3 > 0) != (o4 > 0)
    cross = known12 & known34 & apart12 & apart34
    sure = cross | (known12 & ~apart12) | (known34 & ~apart34)
    return cross, ~sure


@dataclass(frozen=True, eq=False)
class Segments:
    """The boundary segments of K polygons (local frame), zero-length ones left out."""

    x1: F64
    y1: F64
    x2: F64
    y2: F64
    part: Index
    """(S,) the polygon (0 .. K - 1) each segment bounds."""
    left: NDArray[np.bool_]
    """(S,) whether that polygon's interior lies left of (x1, y1) -> (x2, y2)."""
    count: int
    """K, the number of polygons."""

    @classmethod
    def of(cls, segs: Sequence[tuple[F64, F64, F64, F64, NDArray[np.bool_]]]) -> Segments:
        """Join K polygons' `polygon_segments`, in order.

        A zero-length segment changes no answer (its point is its neighbours' vertex).
        """
        empty = (*(np.empty(0),) * 4, np.empty(0, np.bool_))
        x1, y1, x2, y2, left = (
            np.concatenate([np.asarray(s[i]) for s in segs] + [empty[i]]) for i in range(5)
        )
        part = np.repeat(np.arange(len(segs)), [len(s[0]) for s in segs])
        keep = (x1 != x2) | (y1 != y2)
        return cls(x1[keep], y1[keep], x2[keep], y2[keep], part[keep], left[keep], len(segs))

    @classmethod
    def of_polygons(cls, geoms: Sequence[BaseGeometry]) -> Segments:
        """Return the segments of K geometries' polygonal parts."""
        return cls.of([polygon_segments(g) for g in geoms])


@dataclass(frozen=True, eq=False)
class SegmentIndex:
    """The boundary segments of K polygons, bucketed per polygon by y."""

    x1: F64
    y1: F64
    x2: F64
    y2: F64
    y0: float
    step: float
    """Bucket b covers y in y0 + [b, b + 1) * step."""
    buckets: int
    starts: Index
    """(K * buckets + 1,) CSR offsets into `entries` of key polygon * buckets + bucket."""
    entries: Index
    count: int
    """K, the number of polygons."""

    @classmethod
    def of(
        cls, segs: Segments | Sequence[tuple[F64, F64, F64, F64, Any]], step: float = 0.01
    ) -> SegmentIndex:
        """Index K polygons' segments in buckets `step` high.

        `segs`: their `Segments`, or per polygon `polygon_segments`.
        """
        joined = segs if isinstance(segs, Segments) else Segments.of(segs)
        x1, y1, x2, y2, part = joined.x1, joined.y1, joined.x2, joined.y2, joined.part
        k = joined.count
        if not len(x1):
            zero = np.zeros(k + 1, np.intp)
            return cls(x1, y1, x2, y2, 0.0, 1.0, 1, zero, np.empty(0, np.intp), k)
        lo, hi = np.minimum(y1, y2), np.maximum(y1, y2)
        span = float(hi.max() - lo.min())
        step = max(step, span / (MAX_BUCKETS - 4))
        y0 = float(lo.min()) - 2.0 * step
        buckets = int(span / step) + 5
        # One bucket of slack on each side: a point's bucket is found in float arithmetic.
        first = np.maximum(np.floor((lo - y0) / step).astype(np.intp) - 1, 0)
        last = np.minimum(np.floor((hi - y0) / step).astype(np.intp) + 1, buckets - 1)
        n = last - first + 1
        seg = np.repeat(np.arange(len(x1)), n)
        bucket = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n) + first[seg]
        key = part[seg] * buckets + bucket
        order = np.argsort(key, kind="stable")
        starts = np.zeros(k * buckets + 1, np.intp)
        np.cumsum(np.bincount(key, minlength=k * buckets), out=starts[1:])
        return cls(x1, y1, x2, y2, y0, step, buckets, starts, seg[order], k)

    def contains(
        self, x: F64, y: F64, point: Index, polygon: Index, slack: float | F64 = 0.0
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Return whether each asked polygon contains its point, and which points are unsure.

        Args:
            x: (N,) point x, in the polygons' frame.
            y: (N,) point y.
            point: (M,) the pairs asked: point index...
            polygon: (M,) ...and polygon index.
            slack: Points within about this distance (m) of a crossed segment's line are
                unsure (`orientation`): one distance, or one per segment (as `x1`).

        Returns:
            (M,) True where the polygon's interior holds the point (exact); (N,) True for the
            points within `slack` of a segment (to some pair), whose answer is left open.
        """
        unsure = np.zeros(len(x), np.bool_)
        inside = np.zeros(len(point), np.bool_)
        if not len(point) or not len(self.entries):
            return inside, unsure
        qx, qy = x[point], y[point]
        with np.errstate(invalid="ignore"):
            b = np.clip((qy - self.y0) / self.step, 0, self.buckets - 1)
        key = polygon * self.buckets + np.nan_to_num(b).astype(np.intp)
        start, n = self.starts[key], self.starts[key + 1] - self.starts[key]
        pair = np.repeat(np.arange(len(point)), n)
        seg = self.entries[np.arange(len(pair)) - np.repeat(np.cumsum(n) - n, n) + start[pair]]
        px, py = qx[pair], qy[pair]
        x1, y1, x2, y2 = self.x1[seg], self.y1[seg], self.x2[seg], self.y2[seg]
        above1, above2 = y1 > py, y2 > py
        cross = above1 != above2
        # GEOS skips a segment wholly left of the point; the rest that straddle are tested.
        cross &= (x1 >= px) | (x2 >= px)
        c = np.flatnonzero(cross)
        near = slack[seg[c]] if isinstance(slack, np.ndarray) else slack
        det, sure = orientation(x1[c], y1[c], x2[c], y2[c], px[c], py[c], near)
        # An upward segment (y2 > y1) is crossed when the point is on its left (det > 0).
        hit = sure & ((det > 0) == above2[c])
        odd = np.bincount(pair[c[hit]], minlength=len(point)) % 2 == 1
        # An uncertain sign against a segment with slack is unsure either way (within rounding
        # of its line is within the slack); against one without, exact arithmetic settles it.
        c_bad = c[~sure]
        moved_c = np.broadcast_to(slack, self.x1.shape)[seg[c_bad]] > 0
        doubt = pair[c_bad[moved_c]]
        bad = pair[c_bad[~moved_c]]
        # A point on a vertex, or on a horizontal segment, is on the boundary: never inside
        # (a straddled segment through the point is caught above as unsure). On a horizontal
        # segment with slack (one the caller's clip may move), it is unsure.
        on_y = np.flatnonzero((y1 == py) | (y2 == py))
        if len(on_y):
            ex, ey = px[on_y], py[on_y]
            sx1, sy1, sx2, sy2 = x1[on_y], y1[on_y], x2[on_y], y2[on_y]
            vertex = ((sx1 == ex) & (sy1 == ey)) | ((sx2 == ex) & (sy2 == ey))
            flat = (sy1 == sy2) & (np.minimum(sx1, sx2) <= ex) & (ex <= np.maximum(sx1, sx2))
            odd[pair[on_y[vertex | flat]]] = False
            if isinstance(slack, np.ndarray) or slack:
                moved = np.broadcast_to(slack, self.x1.shape)[seg[on_y]] > 0
                doubt = np.concatenate([doubt, pair[on_y[flat & moved]]])
        inside[:] = odd
        unsure[point[doubt]] = True
        if len(bad):
            # The few pairs float64 could not settle, again in exact arithmetic.
            again = np.unique(bad)
            inside[again], doubt = self._exact_pairs(qx[again], qy[again], key[again], slack)
            unsure[point[again[doubt]]] = True
        return inside, unsure

    def _exact_pairs(
        self, x: F64, y: F64, key: Index, slack: float | F64
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Return whether each point is inside its bucket's polygon, in exact arithmetic.

        GEOS's ray-crossing rule with exact orientation signs (Python `Fraction`s of the
        float64 coordinates), one point at a time: for the few points float64 left unsure.
        Also returns which points lie within `slack` of a crossed segment's line (or on a
        horizontal segment with slack): those the caller's clip may move, still unsure.
        """
        inside = np.zeros(len(x), np.bool_)
        doubt = np.zeros(len(x), np.bool_)
        near = np.broadcast_to(np.asarray(slack, np.float64), self.x1.shape)
        for m in range(len(x)):
            px, py = float(x[m]), float(y[m])
            fx, fy = Fraction(px), Fraction(py)
            crossings, on = 0, False
            for g in self.entries[self.starts[key[m]] : self.starts[key[m] + 1]].tolist():
                x1, y1 = float(self.x1[g]), float(self.y1[g])
                x2, y2 = float(self.x2[g]), float(self.y2[g])
                if x1 < px and x2 < px:
                    continue
                if (y1 > py) == (y2 > py):
                    if (x1, y1) == (px, py) or (x2, y2) == (px, py):
                        on = True
                    elif y1 == py == y2 and min(x1, x2) <= px <= max(x1, x2):
                        on = True
                        doubt[m] |= near[g] > 0
                    continue
                det = (Fraction(x1) - fx) * (Fraction(y2) - fy) - (Fraction(y1) - fy) * (
                    Fraction(x2) - fx
                )
                if near[g] > 0 and abs(det) <= Fraction(near[g] * (abs(x2 - x1) + abs(y2 - y1))):
                    doubt[m] = True
                if det == 0:
                    on = True
                elif (det > 0) == (y2 > py):
                    crossings += 1
            inside[m] = crossings % 2 == 1 and not on
        return inside, doubt
