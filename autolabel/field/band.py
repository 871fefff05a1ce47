"""The edge bands of the map rasters: every cell an edge may cross, marked for the exact test.

A cell holds points on both sides of an edge only when its centre lies within half its
diagonal (0.71 cell) of the edge, so a raster marks a band around every edge that holds at
least those cells; the points in it get the exact label. Two widths:

- wide (`WIDE`, a frame's own raster, whose edge cells pose refinement and calibration leave
  out of their agreement): OpenCV lines 3 cells thick, which mark every cell centre within
  1.5 cells of the edge.
- thin (the map windows the projection looks points up in): lines 2 cells thick mark every
  centre within 1 cell of a segment away from its ends, but OpenCV draws a thick line's
  round caps around its end points rounded to a cell centre, which left a centre 0.715
  cells from a vertex unmarked in a sampling: too close to 0.71 to rely on. So the 3 x 3
  cells around every vertex are marked too, which holds every centre within 1.5 cells of
  it. The band holds every centre within 1 cell of an edge and is about 40 % narrower
  than the wide one, so fewer points reach the exact test.

Contours are OpenCV fixed-point int32 (`SHIFT` fractional bits), cell centres at integers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["SHIFT", "THIN", "WIDE", "draw_band", "mark_vertices"]

SHIFT = 8
"""Fractional bits of the vertex coordinates handed to OpenCV's drawing."""
WIDE = 3
"""Line thickness (cells) of the wide band."""
THIN = 2
"""Line thickness (cells) of the thin band (with the 3 x 3 cells around every vertex)."""
_BLOCK = np.array([(du, dv) for dv in (-1, 0, 1) for du in (-1, 0, 1)], np.int64)
"""The 3 x 3 cells around the cell nearest a vertex."""

Contour = NDArray[np.int32]


def draw_band(
    img: NDArray[np.uint8], contours: Sequence[Contour], value: int, thin: bool = False
) -> None:
    """Mark `value` along closed fixed-point `contours`: the wide band, or the thin one."""
    if not contours:
        return
    if not thin:
        cv2.polylines(img, contours, True, value, WIDE, cv2.LINE_8, SHIFT)
        return
    cv2.polylines(img, contours, True, value, THIN, cv2.LINE_8, SHIFT)
    vertices = np.concatenate([np.asarray(c).reshape(-1, 2) for c in contours])
    mark_vertices(img, vertices, value, SHIFT)


def mark_vertices(img: NDArray[Any], points: NDArray[np.int32], value: int, shift: int) -> None:
    """Mark `value` on the 3 x 3 cells around each fixed-point point (N, 2) (off-image: none).

    A cell centre (at integers) within 1.5 cells of a point lies in that block around the
    centre nearest the point: what a thin band adds at its vertices.
    """
    if not len(points):
        return
    near = (points.reshape(-1, 2).astype(np.int64) + (1 << (shift - 1))) >> shift
    u = (near[:, 0, None] + _BLOCK[:, 0]).ravel()
    v = (near[:, 1, None] + _BLOCK[:, 1]).ravel()
    h, w = img.shape[:2]
    on = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    img[v[on], u[on]] = value
