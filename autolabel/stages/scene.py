"""A dataset's scene, resolved once: the field map, the camera and its mount, and the ground.

Every stage that casts rays onto the field (project, views, calibrate, refine, evaluate's pose
fit) labels through the same scene. `SceneOptions` is what a user may give (None: as recorded);
`Scene.resolve` fills the rest from the run a stage follows and the dataset's defaults, checks
it, and is what the stages receive, so a new ground option touches this module and the
labeller, not every stage's signature.

Resolution, per setting: the value given, else the stage's own last run, else the run it
follows (the project stage's, for the stages after it), else the dataset's default (the rig's
`[field]`, the map's kind). The field map: the one given, else the followed run's, else the
stage's own last one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from autolabel.camera.base import CameraModel
from autolabel.dataset import Dataset, FramePoses
from autolabel.errors import AutolabelError
from autolabel.field.fieldmap import DEFAULT_WINDOW, FieldMap
from autolabel.field.ground import Ground
from autolabel.field.terrain_fit import GROUNDS
from autolabel.label.canopy import Layer
from autolabel.label.rowheights import RowHeights, frame_layer, recorded, row_heights
from autolabel.stages.grounds import FrameGrounds, frame_grounds
from autolabel.stages.runtime import (
    Pose,
    dataset_camera,
    dataset_field,
    default_geometry,
    ground_for,
    input_hashes,
)
from autolabel.transform import Rigid

GEOMETRIES = ("local", "map")


@dataclass(frozen=True)
class SceneOptions:
    """What a stage may be told about the scene; None leaves a setting as recorded."""

    field: str | Path | None = None
    """Field GeoJSON or centreline survey."""
    geometry: str | None = None
    """`local` (straight rows from the row pose) or `map` (the map's polygons)."""
    extent: float | None = None
    """Look-ahead labelled, m."""
    attitude: bool | None = None
    """Tilt the ground by the recorded roll and pitch."""
    ground: str | None = None
    """`plane`, `track` or `survey` (`stages.grounds`)."""
    canopy_height: float | None = None
    """Height of the crop rows' canopy, m (0: flat strips)."""
    canopy_heights: Mapping[int, float] | None = None
    """Canopy height per field row id, m (rows not listed: `canopy_height`)."""

    def given(self) -> dict[str, Any]:
        """Return the settings given (not None), by name."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) is not None
        }


def followed(ds: Dataset, *, project: bool = True) -> dict[str, Any]:
    """Return the recorded parameters a stage's scene follows (`Scene.resolve`'s `follows`).

    The fieldmap stage's map and window; for the stages after the project stage (`project`),
    overlaid by the parameters that stage recorded.
    """
    fieldmap_stage = ds.stage_params("fieldmap")
    out = {k: fieldmap_stage.get(k) for k in ("field", "window_m")}
    if project:
        out |= {k: v for k, v in ds.stage_params("project").items() if v is not None}
    return out


SCENE_OPTIONS = tuple(f.name for f in dataclasses.fields(SceneOptions))
"""The settings `SceneOptions` holds, by name (the pipeline tables' keys that go into it)."""


@dataclass(frozen=True, eq=False)
class Scene:
    """A dataset's field map, camera, mount and ground settings, as a labelling stage uses them."""

    ds: Dataset
    field: Path | None
    """The field map's file (None: none, for stages that can do without one)."""
    camera: CameraModel
    mount: Rigid
    """T_base_camera."""
    camera_entry: dict[str, Any]
    """dataset.json's camera entry the model and mount were read from."""
    geometry: str
    extent: float
    attitude: bool
    window: float
    """The field map's row-pose window, m."""
    ground: str
    canopy_height: float
    canopy_rows: RowHeights = ()
    """(field row id, height m) of the rows whose canopy is not `canopy_height` high."""
    _cache: dict[str, Any] = dataclasses.field(default_factory=dict, repr=False, compare=False)
    """The field map once built."""

    @classmethod
    def resolve(
        cls,
        dataset: str | Path | Dataset,
        options: SceneOptions | None = None,
        *,
        follows: dict[str, Any] | None = None,
        own: dict[str, Any] | None = None,
        error: type[AutolabelError],
        need_field: bool = True,
    ) -> Scene:
        """Resolve a stage's scene (module docstring) and check it.

        Args:
            dataset: The dataset.
            options: What the user gave.
            follows: The recorded parameters of the run the stage follows.
            own: The stage's own last parameters.
            error: The stage's error class.
            need_field: Raise when there is no field map (else `field` is None).

        Raises:
            error: no field map (when needed), an unknown geometry or ground, a look-ahead
                not above 0, or a negative canopy height (of any row).
            ProjectError: no usable camera entry in dataset.json (`runtime.dataset_camera`).
        """
        ds = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
        given = (options or SceneOptions()).given()
        follows, own = follows or {}, own or {}
        rig_field = (ds.manifest().get("rig") or {}).get("field") or {}

        def pick(key: str, name: str, default: Any) -> Any:
            for source in (given.get(name), own.get(key), follows.get(key)):
                if source is not None:
                    return source
            return default

        if "field" in given:
            path: Path | None = Path(given["field"]).resolve()
        else:
            path = ds.stored_path(follows.get("field") or own.get("field"))
        if path is None and need_field:
            raise error(
                f"{ds.root}: no field map; give --field FIELD.geojson (or a centreline survey), "
                "or run 'autolabel fieldmap ... --dataset' first"
            )
        geometry = pick("geometry", "geometry", None) or default_geometry(ds, "field" in given)
        if geometry not in GEOMETRIES:
            raise error(f"unknown geometry {geometry!r}: give 'local' or 'map'")
        extent = float(pick("extent_m", "extent", rig_field.get("extent_m", 5.0)))
        if not extent > 0:
            raise error(f"extent {extent} m: the look-ahead must be > 0 m (give --extent)")
        ground = str(pick("ground", "ground", "plane"))
        if ground not in GROUNDS:
            raise error(f"unknown ground {ground!r}: give 'plane', 'track' or 'survey'")
        canopy = float(
            pick("canopy_height_m", "canopy_height", rig_field.get("canopy_height_m", 0))
        )
        if not 0 <= canopy < np.inf:
            raise error(f"canopy height {canopy} m: give 0 or more (--canopy-height)")
        table = pick("canopy_heights_m", "canopy_heights", rig_field.get("canopy_heights"))
        try:
            per_row = row_heights(table, "canopy heights per row ([field] canopy_heights)")
        except ValueError as err:
            raise error(str(err)) from None
        camera, mount, entry = dataset_camera(ds)
        return cls(
            ds,
            path,
            camera,
            mount,
            entry,
            str(geometry),
            extent,
            bool(pick("attitude", "attitude", False)),
            float(follows.get("window_m") or own.get("window_m") or DEFAULT_WINDOW),
            ground,
            canopy,
            per_row,
        )

    @classmethod
    def of_project(cls, dataset: str | Path | Dataset, error: type[AutolabelError]) -> Scene:
        """Return the scene the project stage labelled a dataset with (for the stages after it).

        Raises:
            error: when the project stage has not run, or its field map is gone.
        """
        ds = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
        params = ds.stage_params("project")
        path = ds.stored_path(params.get("field"))
        if not params or path is None or not path.is_file():
            raise error(
                f"{ds.root}: no project stage with a readable field map; run "
                "'autolabel project' first (its scene is read back)"
            )
        return cls.resolve(ds, follows=params, error=error)

    @property
    def ground_params(self) -> dict[str, Any]:
        """The settings `runtime.ground_for` reads, and the canopy, by their recorded names."""
        out: dict[str, Any] = {
            "geometry": self.geometry,
            "extent_m": self.extent,
            "attitude": self.attitude,
            "window_m": self.window,
        }
        if self.ground != "plane":
            out["ground"] = self.ground
        if self.canopy_height > 0:
            out["canopy_height_m"] = self.canopy_height
        if self.canopy_rows:
            out["canopy_heights_m"] = recorded(self.canopy_rows)
        return out

    def params(self) -> dict[str, Any]:
        """Return the scene as a stage records it: settings, camera entry and input hashes.

        The ground and the canopy are recorded only when not the defaults, so records made
        before they existed stay equal.
        """
        return {
            "field": self.ds.store_path(self.field) if self.field is not None else None,
            **self.ground_params,
            "camera": self.camera_entry,
            **input_hashes(self.ds, self.field, self.camera_entry),
        }

    @property
    def fmap(self) -> FieldMap:
        """The field map, built once (a stage with nothing to do never builds it)."""
        if "fmap" not in self._cache:
            if self.field is None:
                raise ValueError("this scene has no field map")
            manifest = self.ds.manifest()
            self._cache["fmap"] = dataset_field(manifest, self.field, str(self.ds.manifest_path))
        fmap: FieldMap = self._cache["fmap"]
        return fmap

    def grounds(self, table: pa.Table, poses: FramePoses | None = None) -> FrameGrounds:
        """Return every frame's ground surface (`stages.grounds.frame_grounds`)."""
        poses = poses or FramePoses.of(table)
        return frame_grounds(
            table, self.fmap, poses, self.ground, self.extent, self.window, str(self.field)
        )

    def ground_for(self, pose: Pose) -> Ground:
        """Return the ground a frame's camera sees at `pose` (its terrain, if any)."""
        return ground_for(self.fmap, pose, self.ground_params)


def frame_canopy(
    fmap: FieldMap, pose: Pose, ground: Ground, params: dict[str, Any]
) -> float | Layer:
    """Return the canopy a frame is labelled with, from a stage's recorded `ground_params`.

    The single height, or with per-row heights a `Layer` of the frame's labeller's rows.
    """
    height = float(params.get("canopy_height_m", 0.0))
    rows = row_heights(params.get("canopy_heights_m"), "canopy_heights_m")
    base = (float(pose.x), float(pose.y), float(pose.yaw))
    return frame_layer(fmap, ground, base, height, rows, float(params["window_m"]))
