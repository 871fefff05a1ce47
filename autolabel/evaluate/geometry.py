"""The project stage's scene of a dataset, read back for fitting row poses to masks.

The camera, its mount, the field map, the ground and the project stage's parameters come from
`dataset.json` through the stages' own `Scene`, exactly as the stage used them, so a mask the
stage would draw for a pose is fitted by that pose, on the same ground (`--ground track` or
`survey`: each frame's terrain, rebuilt from the same tables).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from autolabel.dataset import FramePoses
from autolabel.errors import EvaluateError
from autolabel.evaluate.edgemap import MAX_PARTS, EdgeMap
from autolabel.evaluate.pose import PoseFit, PoseFitter
from autolabel.field.ground import Ground, GroundLabeller, placed
from autolabel.field.polylabel import PolygonLabeller
from autolabel.field.terrain import Terrain
from autolabel.stages.runtime import Pose
from autolabel.stages.scene import Scene
from autolabel.transform import Rigid, rot_z

_PAD = 1.0
"""Metres the `map` labeller reaches behind the base and past the look-ahead, so candidate
poses near the reference still find every polygon they need (the fit clips itself)."""
_RESOLUTION = 0.02
"""Cell size (m) of the `map` labeller's raster when the look-ahead holds more polygons than an
`EdgeMap` does. Its labels are exact at any cell size (edge cells are tested against the
polygons), so they equal the project stage's and the edge map's."""


@dataclass(frozen=True, eq=False)
class DatasetGeometry:
    """What the project stage labelled a dataset's frames with: its scene."""

    scene: Scene

    @classmethod
    def of(cls, dataset: str | Path) -> DatasetGeometry:
        """Read a dataset's scene as the project stage resolved it.

        Raises:
            EvaluateError: when the project stage has not run or its inputs are gone.
        """
        return cls(Scene.of_project(dataset, EvaluateError))

    def poses(self, table: pa.Table) -> list[Pose]:
        """Return every frame's recorded pose with the ground the project stage gave it."""
        p = FramePoses.of(table)
        terrains: list[Terrain | None] = [None] * table.num_rows
        if self.scene.ground != "plane" and p.posed.any():
            terrains = self.scene.grounds(table, p).terrains
        columns = zip(p.x, p.y, p.yaw, p.roll, p.pitch, terrains, strict=True)
        return [
            Pose(float(a), float(b), float(c), float(d), float(e), t)
            for a, b, c, d, e, t in columns
        ]

    def fitter(self) -> PoseFitter:
        """Return a pose fitter for the dataset's camera and mount."""
        return PoseFitter(self.scene.camera, self.scene.mount)

    def fit(self, fitter: PoseFitter, mask: Any, pose: Pose) -> PoseFit:
        """Fit a frame's mask around its GNSS pose, on its ground (terrain, attitude)."""
        scene = self.scene
        if scene.geometry == "local":
            return fitter.fit(mask, scene.ground_for(pose))
        x, y, yaw = pose.x, pose.y, pose.yaw
        field, extent, window = scene.fmap, scene.extent, scene.window
        c, s = math.cos(yaw), math.sin(yaw)
        at = (x - _PAD * c, y - _PAD * s, yaw)
        reach = extent + 2 * _PAD
        # The clipped polygons (shapely's labeller), labelled in numpy by an edge map.
        g = field.ground(*at, geometry="map", extent=reach, window=window, resolution=None)
        labeller: GroundLabeller = g.labeller
        if isinstance(labeller, PolygonLabeller) and len(labeller.parts) <= MAX_PARTS:
            labeller = EdgeMap.of(labeller, yaw)
        else:
            labeller = field.ground(
                *at, geometry="map", extent=reach, window=window, resolution=_RESOLUTION
            ).labeller
        T = Rigid(rot_z(yaw), np.array([_PAD * c, _PAD * s, 0.0]))
        attitude = (pose.roll, pose.pitch) if scene.attitude else None
        ground = placed(Ground(T, labeller), pose.terrain, yaw, attitude)
        direction = float(field.row_pose([x], [y], [yaw], window=window).direction[0])
        axis = (-math.sin(direction), math.cos(direction))
        return fitter.fit(mask, ground, axis, clip_extent=extent)
