"""Render a synthetic scene through a camera, with its true labels, from one ray cast.

The rays of every pixel are computed once per camera. The ideal scene (`World()`: strips on
flat ground) is rendered as it always was: each ray meets the plane z = 0, the procedural
texture of `texture.ground_colour` is evaluated there and the labels are
`FieldScene.labels`. Any other scene casts each ray against its terrain and plants
(`raycast.cast`); the first surface met gives the colour (`paint.field_colour`) and the
label, in code apart from autolabel's labeller:

- a plant of row k (its canopy, top or side, or the ground inside its outline) is crop when
  k is one of the labelled rows (|k| <= rows_each_side) and background otherwise;
- other ground between the outer labelled rows' centrelines is lane;
- everything else, and every point beyond the look-ahead, is background.

The look-ahead keeps points whose x in the planar base frame (origin under the base, x along
its heading) lies in [0, extent], as the field map's `map` geometry clips its polygons.
Beside the mask, `edge_distance` gives each pixel's lateral distance on the ground to the
nearest row edge, which the demo's score uses to say where the labels' errors lie.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel, pixel_grid
from autolabel.field.ground import CROP, LANE
from autolabel.synth.paint import field_colour
from autolabel.synth.raycast import CANOPY, GROUND, Hits, cast, outlines_of
from autolabel.synth.texture import ground_colour, sky_colour
from autolabel.transform import Rigid

if TYPE_CHECKING:
    from autolabel.synth.scene import FieldScene

F64 = NDArray[np.float64]
Mask = NDArray[np.uint8]


class Frame(NamedTuple):
    """One rendered frame: the image, its true labels and every pixel's distance to an edge."""

    image: NDArray[np.uint8]
    """(H, W, 3) BGR."""
    truth: Mask
    """(H, W) label ids."""
    edge_distance: F64
    """(H, W) lateral distance (m) on the ground to the nearest row edge; inf off the rows."""


class Renderer:
    """Ray-cast a scene through one camera; the rays of every pixel are computed once."""

    def __init__(self, scene: FieldScene, camera: CameraModel) -> None:
        self.scene, self.camera = scene, camera
        self.rays = camera.pixel_to_ray(pixel_grid(camera.width, camera.height))
        self.valid = np.isfinite(self.rays).all(axis=1)

    def _plane(self, T_field_camera: Rigid, d: F64) -> Hits:
        """Return every valid pixel's ray (`d`, field frame) met with the plane z = 0."""
        origin = T_field_camera.translation
        if origin[2] <= 0:
            raise ValueError(f"camera below the ground: z = {origin[2]:.3f} m")
        hit = d[:, 2] < -1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(hit, -origin[2] / d[:, 2], np.nan)
        xyz = origin + lam[:, None] * d
        s, lat = self.scene.to_row(xyz[:, 0], xyz[:, 1])
        kind = np.where(hit, GROUND, 0).astype(np.uint8)
        return Hits(kind, xyz, s, lat, lam, np.zeros(lam.size, dtype=np.int64))

    def cast(self, T_field_camera: Rigid) -> Hits:
        """Return what every valid pixel's ray meets first."""
        return self._cast(T_field_camera, T_field_camera.rotate(self.rays[self.valid]))

    def _cast(self, T_field_camera: Rigid, d: F64) -> Hits:
        """Return what the valid pixels' rays `d` (in the field frame) meet first."""
        if self.scene.world.ideal:
            return self._plane(T_field_camera, d)
        return cast(self.scene, np.asarray(T_field_camera.translation, dtype=np.float64), d)

    def frame(
        self, T_field_camera: Rigid, T_field_base: Rigid, rows_each_side: int, extent: float
    ) -> Frame:
        """Return the image, the true mask and the edge distances of one pose, cast once."""
        d = T_field_camera.rotate(self.rays[self.valid])
        hits = self._cast(T_field_camera, d)
        return Frame(
            self._image(d, hits),
            self._labels(hits, T_field_base, rows_each_side, extent),
            self._grid(outlines_of(self.scene).edge_distance(hits.s, hits.lat), np.inf),
        )

    def render(self, T_field_camera: Rigid) -> NDArray[np.uint8]:
        """Return the BGR image (height, width, 3) seen by a camera at `T_field_camera`."""
        d = T_field_camera.rotate(self.rays[self.valid])
        return self._image(d, self._cast(T_field_camera, d))

    def truth(
        self, T_field_camera: Rigid, T_field_base: Rigid, rows_each_side: int, extent: float
    ) -> Mask:
        """Return the true label mask (height, width) of uint8 ids."""
        return self._labels(self.cast(T_field_camera), T_field_base, rows_each_side, extent)

    def _grid(self, values: F64, fill: float) -> F64:
        out = np.full(self.valid.size, fill)
        out[self.valid] = values
        return out.reshape(self.camera.height, self.camera.width)

    def _image(self, d: F64, hits: Hits) -> NDArray[np.uint8]:
        """Return the image of the hits of the valid pixels' rays `d` (field frame)."""
        met = hits.kind != 0
        colour = np.empty((d.shape[0], 3))
        if self.scene.world.ideal:
            colour[met] = ground_colour(self.scene, hits.s[met], hits.lat[met], hits.distance[met])
        else:
            colour[met] = field_colour(self.scene, hits, met)
        colour[~met] = sky_colour(d[~met], self.scene.seed)
        out = np.zeros((self.valid.size, 3))
        out[self.valid] = colour
        image = np.clip(out, 0, 255).astype(np.uint8)
        return image.reshape(self.camera.height, self.camera.width, 3)

    def _labels(self, hits: Hits, T_field_base: Rigid, rows_each_side: int, extent: float) -> Mask:
        yaw = T_field_base.rpy()[2]
        base = T_field_base.translation
        x, y = hits.xyz[:, 0], hits.xyz[:, 1]
        with np.errstate(invalid="ignore"):
            ahead = (x - base[0]) * math.cos(yaw) + (y - base[1]) * math.sin(yaw)
            keep = (ahead >= 0.0) & (ahead <= extent)
        out = np.zeros(self.valid.size, dtype=np.uint8)
        if self.scene.world.ideal:
            out[self.valid] = self.scene.labels(hits.s, hits.lat, rows_each_side, keep)
        else:
            out[self.valid] = _labels(self.scene, hits, rows_each_side, keep)
        return out.reshape(self.camera.height, self.camera.width)


def _labels(scene: FieldScene, hits: Hits, rows_each_side: int, keep: NDArray[np.bool_]) -> Mask:
    """Return the true ids of the hits of a realistic scene (see the module's rules)."""
    in_row, k = outlines_of(scene).inside(hits.s, hits.lat)
    canopy = hits.kind == CANOPY
    plant = canopy | ((hits.kind == GROUND) & in_row)
    row = np.where(canopy, hits.row, k)
    with np.errstate(invalid="ignore"):
        on_rows = (hits.s >= 0.0) & (hits.s <= scene.row_length) & keep
        crop = plant & (np.abs(row) <= rows_each_side) & on_rows
        lane = (
            (hits.kind == GROUND)
            & ~plant
            & (np.abs(hits.lat) < rows_each_side * scene.lane_spacing)
            & on_rows
        )
    out = np.zeros(hits.kind.size, dtype=np.uint8)
    out[lane] = LANE
    out[crop] = CROP
    return out
