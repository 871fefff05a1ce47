"""The raster's one-segment cells: where only one polygon edge comes near, and which one.

Most points of a raster labeller's edge cells lie near one boundary segment only (a crop's edge,
which the lane beside it shares). `EdgeSides` draws every segment's edge band into two
grids of segment ids, once in order and once in reverse: where both agree, exactly one
segment's band covers the cell (kept as one grid per label: the segment, or `MANY`). A point in
such a cell is inside each polygon that segment bounds exactly when it lies on the polygon's
side of the segment (`autolabel.field.crossing.sides`, the exact test's one-segment case), and
inside any other polygon exactly when that polygon holds the cell's centre (no other edge
comes near). Points in cells of two or more segments, or too close to a segment's line for
float64, are left to the general test (`autolabel.field.crossing.SegmentIndex`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.band import THIN, WIDE, mark_vertices
from autolabel.field.crossing import Segments, sides

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]


MANY = -2
"""Segment id of a cell that two or more segments' bands cover (-1: none)."""


@dataclass(frozen=True, eq=False)
class EdgeSides:
    """Boundary segments (local frame), the polygon on their inner side, and their bands."""

    segments: Segments
    left: U8
    """Bit k set when polygon k's interior lies left of the segment (x1, y1) -> (x2, y2)."""
    right: U8
    one: tuple[NDArray[np.signedinteger[Any]], ...]
    """Per group of polygons (one per label id), (H, W) id (int16 when the ids fit) of the one
    segment whose band covers the cell, -1 for none, `MANY` for more."""
    labels: U8
    """(256,) label id of each set of polygons holding a point (the last one drawn wins)."""

    x1 = property(lambda self: self.segments.x1)
    y1 = property(lambda self: self.segments.y1)
    x2 = property(lambda self: self.segments.x2)
    y2 = property(lambda self: self.segments.y2)

    @classmethod
    def draw(
        cls,
        segments: Segments | Sequence[tuple[F64, F64, F64, F64, NDArray[np.bool_]]],
        labels: Sequence[int],
        shape: tuple[int, int],
        to_pixels: Callable[[F64, F64], tuple[NDArray[np.int32], NDArray[np.int32]]],
        thin: bool,
        shift: int,
    ) -> EdgeSides:
        """Collect the segments of up to 8 polygons and draw their bands.

        Args:
            segments: The polygons' `Segments`, or per polygon `polygon_segments` (local
                frame).
            labels: Label id of each polygon, in drawing order.
            shape: The raster's (H, W).
            to_pixels: Local (x, y) -> fixed-point raster coordinates (`shift` bits).
            thin: The thin band or the wide one (`autolabel.field.band`), as the raster's.
            shift: Fractional bits of the pixel coordinates.
        """
        segs = segments if isinstance(segments, Segments) else Segments.of(segments)
        x1, y1, x2, y2 = segs.x1, segs.y1, segs.x2, segs.y2
        bit = (np.uint8(1) << segs.part.astype(np.uint8)).astype(np.uint8)
        left = np.where(segs.left, bit, np.uint8(0))
        right = np.where(segs.left, np.uint8(0), bit)
        ua, va = to_pixels(x1, y1)
        ub, vb = to_pixels(x2, y2)
        pixels = np.column_stack([ua, va, ub, vb])
        ends = pixels.tolist()
        width = THIN if thin else WIDE
        # Polygons of one label rarely come near each other (crops are apart, and so are
        # lanes), but a crop's edge runs along its lane's: each label draws its own bands.
        # (Two polygons of one label sharing a segment make its cells two-segment ones.)
        group = np.asarray(labels, np.intp)[segs.part]
        one: list[NDArray[np.signedinteger[Any]]] = []
        # int16 ids when they fit: half the memory to clear and draw.
        ids = np.int16 if len(x1) < np.iinfo(np.int16).max else np.int32
        for label in sorted(set(labels)):
            mine = np.flatnonzero(group == label).tolist()
            drawn = []
            for order in (mine, mine[::-1]):
                grid = np.full(shape, -1, ids)
                for g in order:
                    pu, pv, qu, qv = ends[g]
                    cv2.line(grid, (pu, pv), (qu, qv), g, width, cv2.LINE_8, shift)
                drawn.append(grid)
            first, last = drawn
            first[first != last] = MANY
            if thin:
                # A thin line's caps can miss a cell centre 0.72 cells from its end: the
                # cells around every segment end go to the general test instead.
                mark_vertices(first, pixels[mine].reshape(-1, 2), MANY, shift)
            one.append(first)
        table = np.zeros(256, np.uint8)
        sets = np.arange(256)
        for k, label in enumerate(labels):
            table[(sets >> k) & 1 == 1] = label
        return cls(segs, left, right, tuple(one), table)

    def label(
        self, cell: NDArray[np.intp], x: F64, y: F64, inside: U8, slack: float | F64 = 0.0
    ) -> tuple[U8, NDArray[np.bool_]]:
        """Return ids of local-frame points (N,) in raster cells, and which ones are settled.

        Args:
            cell: (N,) flat raster cells of the points.
            x: (N,) local-frame x.
            y: (N,) local-frame y.
            inside: (N,) bit k set where polygon k holds the cell's centre.
            slack: Points within about this distance (m) of their segment's line are left
                unsettled (as `autolabel.field.crossing.orientation`): one distance, or one per
                segment (as `x1`).
        """
        held = inside.copy()
        settled = np.ones(len(cell), np.bool_)
        if not len(cell):
            return self.labels[held], settled
        for one in self.one:
            g = one.ravel()[cell]
            settled &= g != MANY
            i = np.flatnonzero(settled & (g >= 0))
            s = g[i]
            on_left, sure = sides(self.segments, s, x[i], y[i], slack)
            side = np.where(on_left, self.left[s], self.right[s])
            held[i] = (held[i] & ~(self.left[s] | self.right[s])) | side
            settled[i[~sure]] = False
        return self.labels[held], settled
