"""A PNG plot of a field map, north up, with the robot's track when one is given."""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray

from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import CROP, LANE

F64 = NDArray[np.float64]
_COLOURS = {CROP: (60, 160, 60), LANE: (120, 170, 210)}  # BGR: green crop, brown-ish lane
_SURVEYED, _GENERATED, _TRACK, _OFF_ROW = (20, 70, 20), (90, 120, 90), (40, 40, 220), (200, 60, 200)
_SHIFT = 4


def render_field(
    fieldmap: FieldMap,
    track: Sequence[F64] = (),
    on_row: Sequence[NDArray[np.bool_]] | None = None,
    size: int = 1600,
    margin: int = 40,
) -> NDArray[np.uint8]:
    """Return a BGR image of the map, north up, its longer side `size` pixels.

    `track` is a list of (N, 2+) local x, y polylines (one per recording); `on_row`, the
    same shapes of flags, draws stretches over no surveyed row in magenta instead of red.
    """
    # Frames without a pose are NaN: they bound nothing (and would make shapely warn).
    points = [t[np.isfinite(t[:, :2]).all(axis=1), :2] for t in track]
    geoms = [g.polygon for g in fieldmap.regions] + [
        shapely.multipoints(p) for p in points if len(p)
    ]
    xmin, ymin, xmax, ymax = shapely.total_bounds(geoms)
    span = max(xmax - xmin, ymax - ymin, 1e-3)
    scale = (size - 2 * margin) / span
    w = math.ceil((xmax - xmin) * scale) + 2 * margin
    h = math.ceil((ymax - ymin) * scale) + 2 * margin
    image = np.full((h, w, 3), 255, np.uint8)
    k = scale * (1 << _SHIFT)

    def px(xy: F64) -> NDArray[np.int32]:
        u = (xy[:, 0] - xmin) * k + margin * (1 << _SHIFT)
        v = (ymax - xy[:, 1]) * k + margin * (1 << _SHIFT)
        out: NDArray[np.int32] = np.rint(np.column_stack([u, v])).astype(np.int32)
        return out

    for label in (LANE, CROP):
        contours = [
            px(shapely.get_coordinates(ring))
            for g in fieldmap.regions
            if g.label == label
            for poly in shapely.get_parts(g.polygon)
            for ring in (poly.exterior, *poly.interiors)
        ]
        cv2.fillPoly(image, contours, _COLOURS[label], lineType=cv2.LINE_AA, shift=_SHIFT)
    for row in fieldmap.rows:
        colour, thick = (_SURVEYED, 2) if row.surveyed else (_GENERATED, 1)
        cv2.polylines(image, [px(row.line)], False, colour, thick, cv2.LINE_AA, _SHIFT)
    flags = on_row if on_row is not None else [np.ones(len(t), bool) for t in track]
    for t, flag in zip(track, flags, strict=True):
        ok = np.asarray(flag, dtype=bool)
        finite = np.asarray(np.isfinite(t[:, :2]).all(axis=1), dtype=bool)
        p = px(np.nan_to_num(t[:, :2]))
        seg = finite[:-1] & finite[1:]
        for mask, colour in ((seg & ok[:-1], _TRACK), (seg & ~ok[:-1], _OFF_ROW)):
            lines = np.stack([p[:-1][mask], p[1:][mask]], axis=1)
            cv2.polylines(image, list(lines), False, colour, 1, cv2.LINE_AA, _SHIFT)
    _scale_bar(image, scale, margin)
    return image


def _scale_bar(image: NDArray[np.uint8], scale: float, margin: int) -> None:
    """Draw a scale bar of a round length and an N arrow in the lower-left corner."""
    h = image.shape[0]
    target = 0.25 * (image.shape[1] - 2 * margin) / scale
    metres = 10 ** math.floor(math.log10(max(target, 1e-3)))
    metres *= 5 if 5 * metres <= target else 2 if 2 * metres <= target else 1
    x0, y0 = margin, h - margin // 2
    x1 = x0 + round(metres * scale)
    cv2.line(image, (x0, y0), (x1, y0), (0, 0, 0), 2)
    cv2.putText(image, f"{metres:g} m", (x0, y0 - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    ax = x1 + 30
    cv2.arrowedLine(image, (ax, y0), (ax, y0 - 24), (0, 0, 0), 2, tipLength=0.35)
    cv2.putText(image, "N", (ax + 6, y0 - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
