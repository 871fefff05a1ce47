"""The project stage's geometry of a dataset, read back for fitting row poses to masks.

The camera, its mount, the field map and the project stage's parameters come from
`dataset.json`, exactly as the stage used them, so a mask the stage would draw for a pose is
fitted by that pose: they are read with the stages' own loaders (`stages.runtime`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.camera.base import CameraModel
from autolabel.dataset import Dataset
from autolabel.errors import EvaluateError
from autolabel.evaluate.edgemap import MAX_PARTS, EdgeMap
from autolabel.evaluate.pose import PoseFit, PoseFitter
from autolabel.field.fieldmap import DEFAULT_WINDOW, FieldMap
from autolabel.field.ground import Ground, GroundLabeller
from autolabel.field.polylabel import PolygonLabeller
from autolabel.stages.runtime import dataset_camera, dataset_field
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
    """What the project stage labelled a dataset's frames with."""

    camera: CameraModel
    mount: Rigid
    """T_base_camera."""
    field: FieldMap
    geometry: str
    extent: float
    attitude: bool
    window: float

    @classmethod
    def of(cls, dataset: str | Path) -> DatasetGeometry:
        """Read a dataset's camera, field map and project parameters.

        Raises:
            EvaluateError: when the project stage has not run or its inputs are gone.
        """
        ds = Dataset(dataset)
        manifest = ds.manifest()
        params = ds.stage_params("project")
        field = ds.stored_path(params.get("field"))
        if not params or field is None or not field.is_file():
            raise EvaluateError(
                f"{ds.root}: no project stage with a readable field map; run "
                "'autolabel project' first (the pose is read with its geometry)"
            )
        camera, mount, _ = dataset_camera(ds)
        return cls(
            camera,
            mount,
            dataset_field(manifest, field, str(ds.manifest_path)),
            str(params.get("geometry", "local")),
            float(params.get("extent_m", 5.0)),
            bool(params.get("attitude", False)),
            float(params.get("window_m", DEFAULT_WINDOW)),
        )

    def fitter(self) -> PoseFitter:
        """Return a pose fitter for the dataset's camera and mount."""
        return PoseFitter(self.camera, self.mount)

    def fit(self, fitter: PoseFitter, mask: Any, pose: tuple[float, ...]) -> PoseFit:
        """Fit a frame's mask around its GNSS pose (x, y, yaw, roll, pitch; m and rad)."""
        x, y, yaw, roll, pitch = pose
        tilt = Rigid.from_xyz_rpy([0.0, 0.0, 0.0], [roll, pitch, 0.0])
        if self.geometry == "local":
            g = self.field.ground(x, y, yaw, extent=self.extent, window=self.window)
            T = g.T_ground_base @ tilt if self.attitude else g.T_ground_base
            return fitter.fit(mask, Ground(T, g.labeller))
        c, s = math.cos(yaw), math.sin(yaw)
        at = (x - _PAD * c, y - _PAD * s, yaw)
        extent = self.extent + 2 * _PAD
        # The clipped polygons (shapely's labeller), labelled in numpy by an edge map.
        g = self.field.ground(
            *at, geometry="map", extent=extent, window=self.window, resolution=None
        )
        labeller: GroundLabeller = g.labeller
        if isinstance(labeller, PolygonLabeller) and len(labeller.parts) <= MAX_PARTS:
            labeller = EdgeMap.of(labeller, yaw)
        else:
            labeller = self.field.ground(
                *at, geometry="map", extent=extent, window=self.window, resolution=_RESOLUTION
            ).labeller
        T = Rigid(rot_z(yaw), np.array([_PAD * c, _PAD * s, 0.0]))
        T = T @ tilt if self.attitude else T
        direction = float(self.field.row_pose([x], [y], [yaw], window=self.window).direction[0])
        axis = (-math.sin(direction), math.cos(direction))
        return fitter.fit(mask, Ground(T, labeller), axis, clip_extent=self.extent)
