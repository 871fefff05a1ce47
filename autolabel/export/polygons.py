"""A label mask as polygons painted in order, and as COCO run lengths: what annotators correct.

`mask_polygons` turns an (H, W) mask of label ids into one outline per connected region of a
class, vertices at the centres of the region's boundary pixels (integer at pixel centres, the
Labelme convention). Painted in the order returned, each outline filled with its class, later
over earlier, they give back the mask: a region's filled outline covers its holes too, so the
regions inside a hole (a later, smaller outline) are painted after it, and background regions
that are holes (not touching the image border) are outlines of their own. Regions of
background touching the border are left unpainted (unpainted pixels are background).

`coco_rle` is a class's pixels as COCO's uncompressed run lengths (column-major, starting with
a run of zeros), exact by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import BACKGROUND, IGNORE, LABELS

NAMES = {**LABELS, IGNORE: "ignore"}
"""Label id -> the class name written in annotation files (read back by `autolabel evaluate`)."""


@dataclass(frozen=True)
class Outline:
    """One region's outline: its label id and (N, 2) vertices (x, y), integer at pixel centres."""

    label: int
    points: NDArray[np.float64]
    area: float
    """The outline's polygon area, px² (its paint order: larger first)."""


def mask_polygons(mask: NDArray[np.uint8]) -> list[Outline]:
    """Return the outlines of a mask's regions in paint order (see the module docstring).

    Regions are 4-connected, so a region of one class never reaches diagonally across the
    boundary of another: each region lies wholly inside a hole of another region's outline or
    wholly outside it, and larger-first is an order in which every outline is painted before
    the ones inside it.
    """
    h, w = mask.shape
    out: list[Outline] = []
    for k in np.unique(mask).tolist():
        n, regions, stats, _ = cv2.connectedComponentsWithStats(
            (mask == k).astype(np.uint8), connectivity=4
        )
        for r in range(1, n):
            x, y, bw, bh = (int(v) for v in stats[r, :4])
            if k == BACKGROUND and (x == 0 or y == 0 or x + bw == w or y + bh == h):
                continue  # unpainted pixels are background already
            bits = (regions[y : y + bh, x : x + bw] == r).astype(np.uint8)
            contours, _ = cv2.findContours(
                bits, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(x, y)
            )
            c = max(contours, key=len)
            pts = c.reshape(-1, 2)
            if len(pts) < 3:  # one pixel or a straight run: a degenerate polygon still paints it
                pts = np.concatenate([pts, pts[-1:].repeat(3 - len(pts), axis=0)])
            out.append(Outline(int(k), pts.astype(np.float64), float(cv2.contourArea(c))))
    out.sort(key=lambda o: -o.area)
    return out


def paint_outlines(outlines: list[Outline], shape: tuple[int, int]) -> NDArray[np.uint8]:
    """Return the mask the outlines paint (the inverse of `mask_polygons`), for checks."""
    out = np.zeros(shape, dtype=np.uint8)
    for o in outlines:
        cv2.fillPoly(out, [np.rint(o.points).astype(np.int32)], o.label, cv2.LINE_8)
    return out


def coco_rle(bits: NDArray[np.bool_]) -> dict[str, list[int]]:
    """Return a boolean mask as COCO's uncompressed RLE: `size` [H, W] and `counts`."""
    flat = np.ascontiguousarray(bits.T).ravel().view(np.uint8)
    edges = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], edges, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat.size and flat[0]:
        counts.insert(0, 0)  # runs start with zeros
    return {"size": [int(bits.shape[0]), int(bits.shape[1])], "counts": counts}
