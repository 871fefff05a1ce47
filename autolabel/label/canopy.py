"""Standing crop: a pixel whose ray meets a crop row's volume before the ground is that row's.

Crop rows of height H are the crop regions raised H above the ground (on a `Terrain`, H above
it); H may differ per row (`Layer`). A ray enters a row's layer where it meets its raised
surface (t_top) and leaves it at the ground (t_g). Between the two it is inside the row's
canopy wherever its (x, y) is inside that row's crop region: the first such point is where it
meets the canopy (at t_top: the top; later: a side), and the pixel is crop of that row, or
background when that row is not labelled (beyond the rows labelled, or outside the
look-ahead). A ray that meets no canopy labels as its ground point.

For straight rows (`StraightRows`, in their row frame) the first crossing is exact: the
ray's lateral position is linear in t, so the first crop edge after t_top is one division
(per row height, for the few rows next to it when heights differ). For the curved map's
labellers (`RasterLabeller`, its windowed form, `PolygonLabeller`) it is exact too: a ray's
(x, y) runs straight between t_top and t_g, so it meets a crop polygon's volume exactly when
its ground point is crop or that straight track crosses one of the polygon's edges within
the row's stretch (`autolabel.field.fan`, the edges of the polygons as the labeller clips them
to the look-ahead; the canopies of rows beyond those hide nothing). Any other labeller is
asked at `SAMPLES` points spread over the ray's stretch in the layer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.field.crossing import Segments
from autolabel.field.fan import Fan
from autolabel.field.ground import CROP, GroundLabeller, Labels, Shifted, StraightRows
from autolabel.field.maplabel import RasterLabeller
from autolabel.field.polylabel import PolygonLabeller
from autolabel.field.scratch import Scratch
from autolabel.field.terrain import Terrain
from autolabel.field.windowed import WindowedRaster
from autolabel.label.canopy_straight import straight, straight_rows

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Floats = NDArray[np.floating]

FAR = 1000.0
"""Beyond this distance (m) of the camera from the rows' origin, straight rows go float64."""
SAMPLES = 12
"""Points of a ray's stretch in the canopy layer a labeller without polygons is asked about."""
REACH = 20.0
"""Metres of a ray's stretch in the layer looked at, at most (beyond the terrain's span)."""


@dataclass(frozen=True)
class Layer:
    """One frame's canopy heights (m), as its labeller's rows: what `Projector.label` takes.

    `height` for every row; `rows`, when given, one height per row of the labeller instead:
    for `StraightRows` rows -n .. n (the field's rows beyond them stand `height` high), for a
    curved-map labeller its crop polygons in drawing order.
    """

    height: float = 0.0
    rows: tuple[float, ...] = ()

    @property
    def top(self) -> float:
        """The tallest row's height."""
        return max((self.height, *self.rows))

    @property
    def uniform(self) -> bool:
        """Every row stands `height` high."""
        return all(h == self.height for h in self.rows)

    def levels(self) -> tuple[tuple[float, ...], tuple[int, ...]]:
        """Return the distinct heights (`height` first) and each listed row's index among them."""
        heights = tuple(dict.fromkeys((self.height, *self.rows)))
        return heights, tuple(heights.index(h) for h in self.rows)


def layer_hits(
    origin: F64,
    rx: F32,
    ry: F32,
    rz: F32,
    terrain: Terrain | None,
    canopy: float,
    scratch: Scratch | None = None,
) -> tuple[F32, F32]:
    """Return (t_top, t_g): where each ray meets the canopy's top surface and the ground."""
    tops, t_g = layer_tops(origin, rx, ry, rz, terrain, (canopy,), scratch)
    return tops[0], t_g


def layer_tops(
    origin: F64,
    rx: F32,
    ry: F32,
    rz: F32,
    terrain: Terrain | None,
    heights: Sequence[float],
    scratch: Scratch | None = None,
) -> tuple[list[F32], F32]:
    """Return where each ray meets the top surface of each height, and where the ground."""
    f = rx.dtype.type
    h = float(origin[2])
    if terrain is None:
        with np.errstate(invalid="ignore", divide="ignore"):
            down = rz < 0
            t_g = np.where(down, f(-h) / rz, f(np.nan)).astype(rx.dtype)
            tops = [np.where(down, f(-(h - c)) / rz, f(np.nan)).astype(rx.dtype) for c in heights]
        return tops, t_g
    t_g, *raw = terrain.intersect_lifted(origin, rx, ry, rz, (0.0, *heights), scratch)
    # A ray that meets the ground went through the top first (the camera is above it); one
    # that meets the top but not the ground within the span stays in the layer past it.
    tops = [np.where(np.isfinite(t) & ~(t > t_g), t, t_g) for t in raw]
    t_g = np.where(np.isfinite(tops[-1]) & np.isnan(t_g), f(np.inf), t_g)
    return tops, t_g


def canopy_labels(
    labeller: GroundLabeller,
    origin: F64,
    rx: F32,
    ry: F32,
    rz: F32,
    terrain: Terrain | None,
    canopy: float | Layer,
    scratch: Scratch | None = None,
) -> Labels:
    """Return the label of each ray over crop rows standing `canopy` m high (see module).

    `scratch`: the terrain's work arrays to reuse (`Terrain.intersect`).
    """
    layer = canopy if isinstance(canopy, Layer) else Layer(float(canopy))
    heights, levels = layer.levels()
    labeller, (sx, sy) = _unshifted(labeller, layer)
    # Where the labeller is asked from: the camera, moved by a shifted labeller's shift.
    ox, oy = float(origin[0]) + sx, float(origin[1]) + sy
    far = max(abs(ox), abs(oy)) > FAR  # far from the rows' origin: float64
    if isinstance(labeller, StraightRows) and layer.uniform and not far:
        # The layer's hits go to the compiled labeller as they are solved (or, on the
        # plane, as the heights they come from).
        h = float(origin[2])
        hits: tuple[Floats, Floats] | tuple[float, float] = (h - heights[0], h)
        if terrain is not None:
            lifts = (0.0, heights[0])
            t_g, t_top = terrain.intersect_lifted(origin, rx, ry, rz, lifts, scratch)
            hits = (t_top, t_g)
        return straight(labeller, ox, oy, rx, ry, rz, hits)
    tops, t_g = layer_tops(origin, rx, ry, rz, terrain, heights, scratch)
    with np.errstate(invalid="ignore"):
        if isinstance(labeller, StraightRows):
            arrays: list[Floats] = [rx, ry, rz, t_g, *tops]
            if far:
                arrays = [a.astype(np.float64) for a in arrays]
            x, y, z, g, *t = arrays
            if layer.uniform:
                return straight(labeller, ox, oy, x, y, z, (t[0], g))
            return straight_rows(labeller, ox, oy, x, y, g, t, levels)
        ground = _ground_labels(labeller, ox, oy, rx, ry, t_g)
        parts = crop_parts(labeller)
        if parts is None:
            return _sampled(labeller, ox, oy, rx, ry, tops[0], t_g, ground)
        polys, at = parts
        if layer.rows and len(layer.rows) != len(polys):
            raise ValueError(
                f"{len(layer.rows)} canopy heights for a labeller of {len(polys)} crop polygons"
            )
        f = rx.dtype.type
        end = np.minimum(t_g, np.fmax.reduce(tops) + f(REACH))
        fan = Fan.of(Segments.of_polygons(polys), (ox + at[0], oy + at[1]))
        level = np.array(levels if layer.rows else [0] * len(polys), np.intp)
        # A ray whose ground point is crop is crop whatever it meets first.
        met = fan.meets(rx, ry, np.stack(tops), level, end, skip=ground == CROP)
    out = ground
    out[met] = CROP
    return out


def _unshifted(
    labeller: GroundLabeller, layer: Layer
) -> tuple[GroundLabeller, tuple[float, float]]:
    """Return the labeller a `Shifted` one wraps and its shift, when its canopy is exact.

    A shifted labeller's canopy is the wrapped one's from a camera moved by the shift (the
    rays' hits stay where they are): exact for a curved-map labeller, and for straight rows of
    differing heights. Straight rows of one height keep the samples they always had (their
    masks stay as they were); other labellers are left as they are.
    """
    if isinstance(labeller, Shifted):
        inner = labeller.labeller
        straight = isinstance(inner, StraightRows)
        if (straight and not layer.uniform) or (not straight and crop_parts(inner) is not None):
            return inner, (float(labeller.dx), float(labeller.dy))
    return labeller, (0.0, 0.0)


def crop_parts(labeller: GroundLabeller) -> tuple[list[BaseGeometry], tuple[float, float]] | None:
    """Return a curved-map labeller's crop polygons (local frame) and its origin, or None."""
    if isinstance(labeller, (PolygonLabeller, WindowedRaster)) or (
        isinstance(labeller, RasterLabeller) and labeller.index is not None
    ):
        parts = labeller.parts
        return [g for label, g in parts if label == CROP], labeller.origin
    return None


def _ground_labels(
    labeller: GroundLabeller, ox: float, oy: float, rx: F32, ry: F32, t_g: F32
) -> Labels:
    """Return the labels of the rays' ground points (NaN, beyond the span: background)."""
    t = np.where(np.isfinite(t_g), t_g, np.nan)
    if isinstance(labeller, RasterLabeller) and max(abs(ox), abs(oy)) <= FAR:
        # Float32 offsets, labelled as their float64 sums (the frame's raster is not drawn).
        return labeller.label_offsets(
            (ox, oy), (t * rx).astype(np.float32), (t * ry).astype(np.float32)
        )
    xy = np.empty((len(rx), 2))
    xy[:, 0] = ox + t * rx
    xy[:, 1] = oy + t * ry
    return np.asarray(labeller.label(xy), dtype=np.uint8)


def _sampled(
    labeller: GroundLabeller,
    ox: float,
    oy: float,
    rx: F32,
    ry: F32,
    t_top: F32,
    t_g: F32,
    ground: Labels,
) -> Labels:
    """The first crop of `SAMPLES` points along each ray's stretch (a labeller of no polygons)."""
    f = rx.dtype.type
    xy = np.empty((len(rx), 2))
    out = ground.copy()
    hit = np.zeros(len(rx), dtype=np.bool_)
    end = np.minimum(t_g, t_top + f(REACH))  # beyond the span: 20 m of the layer at most
    for k in range(SAMPLES):
        t = t_top + (end - t_top) * f(k / SAMPLES)
        xy[:, 0] = ox + t * rx
        xy[:, 1] = oy + t * ry
        crop = (np.asarray(labeller.label(xy)) == CROP) & ~hit
        out[crop] = CROP
        hit |= crop
    return out
