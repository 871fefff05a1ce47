"""Exact labels of ground points from one frame's clipped field-map polygons, in numpy.

The pose fit asks the curved map for the labels of the same few thousand points at 121
candidates a level, most of them near a row's edge, where a raster labeller must run its exact
test. `EdgeMap` holds what those questions need, computed once per frame from the polygons
clipped to the frame's look-ahead (`PolygonLabeller`, shapely's reference): their boundary
segments, bucketed on a grid aligned with the base, and which polygons hold each bucket's
centre. A point's polygons are its bucket centre's, each flipped by every boundary segment the
straight path from that centre to the point crosses (only segments of the point's bucket can),
so a label is a few array operations on the point and its bucket's segments. Crossings are
decided by the exact test's path crossing (`autolabel.field.crossing.crossing`); a path that
meets a vertex or runs within float64's reach of a segment's line is settled by the exact
test's ray crossing (`SegmentIndex`, GEOS's rule) instead. The labels are therefore shapely's
on the clipped polygons, as the raster labeller's are.

`near` finds the segments within a distance of points, for the fit's candidates around them
(`far` first rules most points out, from a raster of distance lower bounds).

Long because the buckets, the polygons at their centres, the clearance raster and the two
queries on them (labels, near segments) are built and read together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.crossing import SegmentIndex, Segments, crossing
from autolabel.field.ground import Labels
from autolabel.field.polylabel import PolygonLabeller

F64 = NDArray[np.float64]
Index = NDArray[np.intp]
Bits = NDArray[np.uint64]
MAX_PARTS = 64
"""Polygons an `EdgeMap` holds at most (one bit each)."""
BUCKET = 0.05
"""Bucket size (m) of the labels' grid: a bucket holds a few segments where an edge runs, none
elsewhere."""
SIZES = (BUCKET, 8 * BUCKET)
"""Bucket sizes (m) of the grids `near` looks in: each point in the finest one as coarse as
its reach (or the coarsest), so it mostly looks in at most 3 x 3 buckets."""
BLOCK = 16384
"""Points labelled at a time: temporaries this small are reused, not page-faulted in."""
CELL = 0.02
"""Cell size (m) of the clearance raster that rules most points out of `near`."""
_SHIFT = 8
"""Fractional bits of the segment ends handed to cv2.polylines."""
_TABLE = 12
"""Polygons up to which a label is looked up from its polygon bits in one table."""
_PAD = 1e-6
"""Metres a segment's bucket box is grown by (float rounding of the bucket coordinates)."""


def _expand(start: Index, count: Index) -> tuple[Index, Index]:
    """Return (owner, index) of `count[i]` consecutive indices from `start[i]`, for every i."""
    owner = np.repeat(np.arange(len(count)), count)
    first = np.cumsum(count) - count
    return owner, np.repeat(start - first, count) + np.arange(int(count.sum()))


@dataclass(frozen=True, eq=False)
class _Grid:
    """Boundary segments bucketed on a grid in the bucket frame (turned by the map's yaw)."""

    size: float
    corner: tuple[float, float]
    """Bucket-frame (u, v) of the grid's first corner, m."""
    shape: tuple[int, int]
    """Buckets (rows along v, columns along u)."""
    start: Index
    """(rows * columns + 1,) where each bucket's segments begin in `segments`."""
    segments: Index
    """Segment ids of every bucket (each segment in every bucket its box meets)."""
    count: Index
    """(rows * columns,) segments of each bucket."""
    area: Index
    """(rows + 1, columns + 1) summed-area table of `count`."""
    box: tuple[Index, Index, Index, Index]
    """Per segment, the first and last bucket column and row its box meets."""

    @classmethod
    def of(cls, u: tuple[F64, F64], v: tuple[F64, F64], size: float) -> _Grid:
        """Bucket segments of bucket-frame boxes u in [u[0], u[1]], v in [v[0], v[1]].

        One empty bucket is kept around the boxes: a point off the grid is in no polygon.
        """
        u0 = (math.floor(float(u[0].min(initial=0.0)) / size) - 1) * size
        v0 = (math.floor(float(v[0].min(initial=0.0)) / size) - 1) * size
        nu = math.floor((float(u[1].max(initial=0.0)) - u0) / size) + 2
        nv = math.floor((float(v[1].max(initial=0.0)) - v0) / size) + 2
        iu0, iu1 = (((a - u0) // size).astype(np.intp) for a in u)
        iv0, iv1 = (((a - v0) // size).astype(np.intp) for a in v)
        width = iu1 - iu0 + 1
        seg, k = _expand(np.zeros(len(width), np.intp), width * (iv1 - iv0 + 1))
        bucket = (iv0[seg] + k // width[seg]) * nu + iu0[seg] + k % width[seg]
        order = np.argsort(bucket, kind="stable")
        start = np.searchsorted(bucket[order], np.arange(nu * nv + 1))
        count = np.diff(start)
        area = np.zeros((nv + 1, nu + 1), np.intp)
        area[1:, 1:] = count.reshape(nv, nu).cumsum(0).cumsum(1)
        return cls(size, (u0, v0), (nv, nu), start, seg[order], count, area, (iu0, iu1, iv0, iv1))

    def rectangles(self, u: F64, v: F64, reach: F64) -> tuple[Index, Index]:
        """Return (point, segment) of the segments in the buckets within `reach` of points.

        Bucket-frame points; a segment in several of a point's buckets comes once per bucket.
        """
        (nv, nu), (u0, v0), size = self.shape, self.corner, self.size
        inv = 1.0 / size
        lo_u = np.fmin(np.fmax((u - reach - u0) * inv, 0.0), nu).astype(np.intp)
        hi_u = np.fmin(np.fmax((u + reach - u0) * inv + 1.0, 0.0), nu).astype(np.intp)
        lo_v = np.fmin(np.fmax((v - reach - v0) * inv, 0.0), nv).astype(np.intp)
        hi_v = np.fmin(np.fmax((v + reach - v0) * inv + 1.0, 0.0), nv).astype(np.intp)
        a = self.area
        held = a[hi_v, hi_u] - a[lo_v, hi_u] - a[hi_v, lo_u] + a[lo_v, lo_u]
        ask = np.flatnonzero(held)
        width = (hi_u - lo_u)[ask]
        point, k = _expand(np.zeros(len(ask), np.intp), width * (hi_v - lo_v)[ask])
        b = (lo_v[ask][point] + k // width[point]) * nu + lo_u[ask][point] + k % width[point]
        owner, idx = _expand(self.start[b], self.count[b])
        return ask[point[owner]], self.segments[idx]


@dataclass(frozen=True, eq=False)
class EdgeMap:
    """One frame's clipped polygons as bucketed boundary segments; labels ground-frame points.

    Build it with `EdgeMap.of`. Ground-frame points are local-frame points less `origin`.
    """

    reference: PolygonLabeller
    """The clipped polygons (later over earlier), and the ground frame's origin."""
    segments: Segments
    """Their boundary segments, for the exact test of the unsure points."""
    x1: F64
    y1: F64
    x2: F64
    y2: F64
    """(M,) boundary segments, local frame."""
    bit: Bits
    """(M,) the bit of each segment's polygon (polygon k: 1 << k)."""
    ids: NDArray[np.uint8]
    """(K + 1,) label id of a point whose highest polygon is k - 1 (0: background)."""
    table: NDArray[np.uint8]
    """Label id of every set of polygon bits, for up to `_TABLE` polygons (else empty)."""
    turn: tuple[float, float]
    """(cos, sin) of the bucket frame's yaw in the ground frame."""
    grids: tuple[_Grid, ...]
    """The segments bucketed at each of `SIZES`; the first one labels points."""
    cx: F64
    cy: F64
    """(rows * columns,) local-frame centre of each bucket of the first grid."""
    held: NDArray[np.unsignedinteger[Any]]
    """(rows * columns,) bits of the polygons that hold each of those centres."""
    clear: NDArray[np.float32]
    """(rows, columns) raster of `CELL` m cells over the first grid (bucket frame, rows along
    v): a lower bound of the distance (m) from any point of a cell to every segment."""

    @classmethod
    def of(cls, reference: PolygonLabeller, yaw: float) -> EdgeMap:
        """Bucket a clipped-polygon labeller's boundary on grids turned by `yaw` (rad).

        Raises:
            ValueError: for more than `MAX_PARTS` polygons.
        """
        parts = reference.parts
        if len(parts) > MAX_PARTS:
            raise ValueError(f"{len(parts)} polygons: an EdgeMap holds {MAX_PARTS} at most")
        segs = Segments.of_polygons([g for _, g in parts])
        x1, y1, x2, y2 = segs.x1, segs.y1, segs.x2, segs.y2
        part = segs.part.astype(np.uint64)
        ids = np.array([0, *(label for label, _ in parts)], np.uint8)
        table = np.empty(0, np.uint8)
        if len(parts) <= _TABLE:
            table = ids[_top(np.arange(1 << len(parts), dtype=np.uint64))]
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = reference.origin
        u1, u2 = (c * (x - ox) + s * (y - oy) for x, y in ((x1, y1), (x2, y2)))
        v1, v2 = (c * (y - oy) - s * (x - ox) for x, y in ((x1, y1), (x2, y2)))
        u = (np.minimum(u1, u2) - _PAD, np.maximum(u1, u2) + _PAD)
        v = (np.minimum(v1, v2) - _PAD, np.maximum(v1, v2) + _PAD)
        grids = tuple(_Grid.of(u, v, size) for size in SIZES)
        dtype = next(
            t
            for t in (np.uint8, np.uint16, np.uint32, np.uint64)
            if len(parts) <= 8 * np.dtype(t).itemsize
        )
        bit = np.left_shift(1, part.astype(dtype)).astype(dtype)
        g = grids[0]
        nv, nu = g.shape
        bu, bv = np.meshgrid(
            g.corner[0] + (np.arange(nu) + 0.5) * g.size,
            g.corner[1] + (np.arange(nv) + 0.5) * g.size,
        )
        cx, cy = (ox + c * bu - s * bv).ravel(), (oy + s * bu + c * bv).ravel()
        clear = _clearance(g, ((u1, u2), (v1, v2)))
        out = cls(
            reference, segs, x1, y1, x2, y2, bit, ids, table, (c, s), grids, cx, cy, bit[:0], clear
        )
        object.__setattr__(out, "held", out._centres())
        return out

    def _centres(self) -> NDArray[np.unsignedinteger[Any]]:
        """Return the polygons holding every bucket centre, walking each row of the grid.

        The first column lies off every polygon; each step to the next centre flips the
        polygons whose boundary it crosses, which are among those whose box meets one of the
        two buckets the step runs through. A row with an unsure step is asked of the exact test.
        """
        g = self.grids[0]
        nv, nu = g.shape
        iu0, iu1, iv0, iv1 = g.box
        # Steps j (centre j to j + 1) of the rows a segment's box meets, from the column
        # before its first to its last.
        j0, j1 = np.maximum(iu0 - 1, 0), np.minimum(iu1, nu - 2)
        width = j1 - j0 + 1
        seg, k = _expand(np.zeros(len(width), np.intp), width * (iv1 - iv0 + 1))
        a = (iv0[seg] + k // width[seg]) * nu + j0[seg] + k % width[seg]
        cross, unsure = crossing(
            self.cx[a],
            self.cy[a],
            self.cx[a + 1],
            self.cy[a + 1],
            self.x1[seg],
            self.y1[seg],
            self.x2[seg],
            self.y2[seg],
        )
        flips = np.zeros(nv * nu, self.bit.dtype)
        np.bitwise_xor.at(flips, a[cross] + 1, self.bit[seg[cross]])
        held = np.bitwise_xor.accumulate(flips.reshape(nv, nu), axis=1).ravel()
        bad = np.unique(a[unsure] // nu)
        if len(bad):
            rows = (bad[:, None] * nu + np.arange(nu)).ravel()
            held[rows] = self._exact_bits(self.cx[rows], self.cy[rows]).astype(held.dtype)
        return held

    @cached_property
    def _index(self) -> SegmentIndex:
        """The exact ray-crossing test's index of the segments (built when first needed)."""
        return SegmentIndex.of(self.segments, BUCKET)

    def _exact_bits(self, lx: F64, ly: F64) -> Bits:
        """Return the bits of the polygons holding local-frame points, by the exact test."""
        k = self.segments.count
        point = np.repeat(np.arange(len(lx)), k)
        polygon = np.tile(np.arange(k), len(lx))
        inside, _ = self._index.contains(lx, ly, point, polygon)
        weights = np.left_shift(np.uint64(1), np.arange(k, dtype=np.uint64))
        out: Bits = (inside.reshape(len(lx), k) * weights).sum(1, dtype=np.uint64)
        return out

    def _uv(self, x: F64, y: F64) -> tuple[F64, F64]:
        """Return the bucket-frame coordinates of ground-frame points."""
        c, s = self.turn
        return c * x + s * y, c * y - s * x

    def bucket(self, x: F64, y: F64) -> Index:
        """Return the flat first-grid bucket of ground-frame points (off it and NaN: a border one).

        The grid's border buckets hold no segment and their centres no polygon, as points
        off the grid.
        """
        g = self.grids[0]
        c, s = self.turn
        nv, nu = g.shape
        inv = 1.0 / g.size
        u0, v0 = g.corner
        # fmax maps NaN to 0.
        iu = np.fmin(np.fmax((c * inv) * x + (s * inv) * y - u0 * inv, 0.0), nu - 1.0)
        iv = np.fmin(np.fmax((c * inv) * y - (s * inv) * x - v0 * inv, 0.0), nv - 1.0)
        out: Index = iv.astype(np.intp) * nu + iu.astype(np.intp)
        return out

    def far(self, x: F64, y: F64, reach: F64) -> NDArray[np.bool_]:
        """Return which ground-frame points have no boundary segment within `reach` (m).

        False is only a maybe: `near` tells.
        """
        # A point off the raster is no nearer to a segment than its clamp onto it.
        cell, _ = self._cells(*self._uv(x, y))
        out: NDArray[np.bool_] = self.clear.ravel()[cell] > reach
        return out

    def _cells(self, u: F64, v: F64) -> tuple[Index, NDArray[np.bool_]]:
        """Return the flat raster cell of bucket-frame points (clamped), and which are on it."""
        g = self.grids[0]
        h, w = self.clear.shape
        inv = 1.0 / CELL
        with np.errstate(invalid="ignore"):
            fu, fv = (u - g.corner[0]) * inv, (v - g.corner[1]) * inv
            on = (fu >= 0) & (fu < w) & (fv >= 0) & (fv < h)
        # fmax maps NaN to 0.
        iu = np.fmin(np.fmax(fu, 0.0), w - 1.0).astype(np.intp)
        iv = np.fmin(np.fmax(fv, 0.0), h - 1.0).astype(np.intp)
        return iv * w + iu, on

    def label(self, xy: F64) -> Labels:
        """Return uint8 ids (N,) of ground-frame points (N, 2); NaN points are background."""
        out = np.empty(len(xy), np.uint8)
        for start in range(0, len(xy), BLOCK):
            out[start : start + BLOCK] = self._label(xy[start : start + BLOCK])
        return out

    def _label(self, xy: F64) -> Labels:
        """Return `label` of up to `BLOCK` points.

        A point of a bucket without segments has the bucket centre's polygons (a point off
        the grid: those of the border bucket it is clamped to, none); the others are walked
        to from their bucket's centre, past its segments; a walk float64 cannot settle goes
        to the exact test.
        """
        x, y = xy[:, 0], xy[:, 1]
        g = self.grids[0]
        b = self.bucket(x, y)
        held = self.held[b]
        slow = np.flatnonzero(g.count[b])
        if len(slow):
            point, idx = _expand(g.start[b[slow]], g.count[b[slow]])
            seg, pb, sp = g.segments[idx], b[slow][point], slow[point]
            origin = self.reference.origin
            cross, unsure = crossing(
                self.cx[pb],
                self.cy[pb],
                x[sp] + origin[0],
                y[sp] + origin[1],
                self.x1[seg],
                self.y1[seg],
                self.x2[seg],
                self.y2[seg],
            )
            np.bitwise_xor.at(held, sp[cross], self.bit[seg[cross]])
            ask = np.unique(sp[unsure])
        out = self.table[held] if len(self.table) else self.ids[_top(held.astype(np.uint64))]
        if len(slow) and len(ask):
            origin = self.reference.origin
            bits = self._exact_bits(xy[ask, 0] + origin[0], xy[ask, 1] + origin[1])
            out[ask] = self.table[bits] if len(self.table) else self.ids[_top(bits)]
        return out

    def near(self, x: F64, y: F64, reach: F64) -> tuple[Index, Index]:
        """Return (point, segment) pairs whose distance is at most `reach` (m, per point).

        The points are ground-frame; pairs come sorted by point, then segment.
        """
        step = BLOCK
        found = [
            self._near(x[i : i + step], y[i : i + step], reach[i : i + step])
            for i in range(0, len(x), step)
        ]
        point = np.concatenate(
            [f[0] + i * step for i, f in enumerate(found)] + [np.empty(0, np.intp)]
        )
        seg = np.concatenate([f[1] for f in found] + [np.empty(0, np.intp)])
        return point, seg

    def _near(self, x: F64, y: F64, reach: F64) -> tuple[Index, Index]:
        """Return `near` of up to `BLOCK` points."""
        u, v = self._uv(x, y)
        sizes = np.array([g.size for g in self.grids])
        level = np.minimum(np.searchsorted(sizes, reach), len(sizes) - 1)
        found = [np.empty(0, np.intp)], [np.empty(0, np.intp)]
        for k, g in enumerate(self.grids):
            mine = np.flatnonzero(level == k)
            if len(mine):
                point, seg = g.rectangles(u[mine], v[mine], reach[mine])
                found[0].append(mine[point])
                found[1].append(seg)
        point, seg = np.concatenate(found[0]), np.concatenate(found[1])
        ox, oy = self.reference.origin
        ax, ay = self.x1[seg] - ox, self.y1[seg] - oy
        dx, dy = self.x2[seg] - self.x1[seg], self.y2[seg] - self.y1[seg]
        t = np.fmin(
            np.fmax(((x[point] - ax) * dx + (y[point] - ay) * dy) / (dx * dx + dy * dy), 0.0), 1.0
        )
        gap = np.hypot(x[point] - ax - t * dx, y[point] - ay - t * dy)
        keep = gap <= reach[point]
        m = max(1, len(self.x1))
        key = np.unique(point[keep] * m + seg[keep])
        return key // m, key % m


def _clearance(g: _Grid, ends: tuple[tuple[F64, F64], tuple[F64, F64]]) -> NDArray[np.float32]:
    """Return `EdgeMap.clear` of the segments with bucket-frame ends ((u1, u2), (v1, v2)).

    The segments are drawn into cells of `CELL` m and every cell's chamfer distance to a
    drawn one taken (OpenCV's 3 x 3 L2 mask, within 5 % of the Euclidean one). A point of a
    segment is within one cell of a drawn cell's centre, and a point of a cell within 0.71
    of its own centre: 2 cells less than the distance are a lower bound.
    """
    (nv, nu), (u0, v0) = g.shape, g.corner
    h, w = (math.ceil(n * g.size / CELL - 1e-9) for n in (nv, nu))
    image = np.full((h, w), 255, np.uint8)
    scale, half = (1 << _SHIFT) / CELL, 1 << (_SHIFT - 1)
    (ua, ub), (va, vb) = ends
    lines = np.stack(
        [
            np.stack([(ua - u0) * scale - half, (va - v0) * scale - half], 1),
            np.stack([(ub - u0) * scale - half, (vb - v0) * scale - half], 1),
        ],
        1,
    )
    cv2.polylines(image, list(np.rint(lines).astype(np.int32)), False, 0, 1, cv2.LINE_8, _SHIFT)
    chamfer = cv2.distanceTransform(image, cv2.DIST_L2, 3)
    out: NDArray[np.float32] = (chamfer / np.float32(1.05) - np.float32(2.0)) * np.float32(CELL)
    return out


def _top(bits: Bits) -> Index:
    """Return 1 + the index of each value's highest set bit (0 for none)."""
    v = bits.copy()
    for shift in (1, 2, 4, 8, 16, 32):
        v |= v >> np.uint64(shift)
    return np.bitwise_count(v).astype(np.intp)
