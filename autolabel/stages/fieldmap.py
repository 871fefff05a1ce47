"""The field-map stage: a survey (or a track) in, a field GeoJSON, a plot and pose columns out."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.dataset.manifest import FRAMES, Dataset
from autolabel.errors import FieldMapError
from autolabel.field.geometry import DEFAULT_CROP_FRACTION
from autolabel.field.io import add_row_pose, check_track, is_field_geojson, load_field, write_geojson
from autolabel.field.fieldmap import DEFAULT_WINDOW, FieldMap
from autolabel.field.plot import plot_field
from autolabel.field.from_track import read_track
from autolabel.geo import LocalFrame
from autolabel.rig import FieldDefaults, parse_field

STAGE = "fieldmap"


@dataclass(frozen=True)
class Geometry:
    """Field geometry as the user gave it; None means: from the field file, rig or default."""

    lane_spacing: float | None = None
    crop_width: float | None = None
    crop_fraction: float | None = None
    rows_each_side: int | None = None

    def given(self) -> dict[str, Any]:
        """Return the values that were given."""
        return {k: v for k, v in self.__dict__.items() if v is not None}

    def resolved(self, rig: FieldDefaults | None) -> dict[str, Any]:
        """Return all values: given ones first, then the rig's, then the defaults."""
        out: dict[str, Any] = {
            "lane_spacing": (
                self.lane_spacing
                if self.lane_spacing is not None
                else (rig.lane_spacing if rig else 1.25)
            ),
            "rows_each_side": (
                self.rows_each_side
                if self.rows_each_side is not None
                else (rig.rows_each_side if rig else 1)
            ),
        }
        if self.crop_width is not None:
            out["crop_width"] = self.crop_width
        elif self.crop_fraction is not None:
            out["crop_fraction"] = self.crop_fraction
        elif rig is not None:
            out["crop_width"] = rig.crop_width
        else:
            out["crop_fraction"] = DEFAULT_CROP_FRACTION
        return out


def make_fieldmap(
    survey: Path | None,
    output: Path,
    *,
    dataset: Path | None = None,
    from_track: Path | None = None,
    geometry: Geometry | None = None,
    rig: FieldDefaults | None = None,
    window: float = DEFAULT_WINDOW,
    plot: Path | None = None,
    advance: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Build a field map, write it as GeoJSON, and annotate a dataset's frames with it.

    Args:
        survey: centreline CSV/GeoJSON or a field GeoJSON; None with `from_track`.
        output: field GeoJSON to write.
        dataset: a dataset whose local frame the map uses, whose track must pass over the
            rows, and whose frames.parquet gains the row-relative pose columns.
        from_track: a dataset whose own track gives the rows (instead of a survey).
        geometry: lane spacing, crop width or fraction, rows each side as given.
        rig: the rig's field defaults, used for what `geometry` leaves out (surveys only;
            a field GeoJSON brings its own).
        window: arc length (m) of centreline fitted for the row direction.
        plot: PNG of the map (with the dataset's track) to write.
        advance: progress callback, one unit per step (5 steps).

    Returns:
        A summary: rows surveyed and generated, regions, and frame counts.
    """
    step = advance or (lambda n: None)
    geometry = geometry or Geometry()
    if (survey is None) == (from_track is None):
        raise FieldMapError("give a centreline file or --from-track DATASET (one of them)")
    # The plotted track is the dataset's, else that of the dataset the rows come from (whose
    # frame `FieldMap.from_track` uses anyway).
    source = dataset if dataset is not None else from_track
    frame, tracks = read_track(source) if source is not None else (None, [])
    step(1)
    if from_track is not None:
        fmap = FieldMap.from_track(from_track, **geometry.resolved(rig))
        if frame is not None and frame != fmap.frame:
            fmap = FieldMap.build(fmap.centrelines, frame, **_params(fmap))
    elif survey is not None and is_field_geojson(survey):
        fmap = load_field(survey, frame, **geometry.given())
    else:
        assert survey is not None
        fmap = load_field(survey, frame, **geometry.resolved(rig))
    step(1)
    if dataset is not None:
        xy = np.concatenate(tracks) if tracks else np.zeros((0, 3))
        check_track(fmap, xy[:, 0], xy[:, 1], f"the track of {dataset}")
    step(1)
    write_geojson(fmap, output)
    summary: dict[str, Any] = {
        "rows_surveyed": sum(r.surveyed for r in fmap.rows),
        "rows_generated": sum(not r.surveyed for r in fmap.rows),
        "regions": len(fmap.regions),
        **fmap.geometry(),
    }
    if dataset is not None and Dataset(dataset).path(FRAMES).is_file():
        counts = add_row_pose(dataset, fmap, window)
        summary |= counts
        params = {
            "field": Dataset(dataset).store_path(output),
            "survey": str(survey or from_track),
            "window_m": window,
            **fmap.geometry(),
        }
        entry = {"params": params, "complete": True, "counts": counts}
        Dataset(dataset).set_stage(STAGE, entry)
    step(1)
    if plot is not None:
        flags = [fmap.row_pose(t[:, 0], t[:, 1], np.nan, window=window).on_row for t in tracks]
        plot_field(fmap, plot, tracks, flags)
    step(1)
    return summary


def _params(fmap: FieldMap) -> dict[str, Any]:
    return {
        "lane_spacing": fmap.lane_spacing,
        "crop_width": fmap.crop_width,
        "rows_each_side": fmap.rows_each_side,
    }


def dataset_field(manifest: dict[str, Any], field: str | Path, where: str) -> FieldMap:
    """Load the field map a dataset's later stages label against.

    The map is built in the dataset's local frame. A field GeoJSON brings its own geometry; a
    raw survey takes lane spacing, crop width and rows each side from the rig the dataset was
    extracted with (its copy in dataset.json), else the defaults.
    """
    frame = LocalFrame.from_dict(manifest["local_frame"]) if "local_frame" in manifest else None
    if is_field_geojson(Path(field)):
        return load_field(field, frame)
    rig = manifest.get("rig")
    defaults = parse_field(rig, f"{where} (its copy of the rig)") if rig else None
    return load_field(field, frame, **Geometry().resolved(defaults))
