"""The field-map stage: a survey (or a track) in, a field GeoJSON, a plot and pose columns out."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from numpy.typing import NDArray

from autolabel.dataset import FRAMES, GNSS, Dataset, sha256_of, write_png
from autolabel.errors import FieldMapError, GeoError
from autolabel.field.fieldmap import DEFAULT_WINDOW, FieldMap
from autolabel.field.geometry import Geometry
from autolabel.field.io import check_track, is_field_geojson, load_field, write_geojson
from autolabel.field.plot import render_field
from autolabel.geo import LocalFrame
from autolabel.rig import FieldDefaults
from autolabel.stages.runtime import add_row_pose

F64 = NDArray[np.float64]

STAGE = "fieldmap"


@dataclass(frozen=True)
class FieldMapResult:
    """What a run of the fieldmap stage made: the map's rows and, with a dataset, its frames."""

    rows_surveyed: int
    rows_generated: int
    regions: int
    """Crop and lane polygons."""
    lane_spacing_m: float
    crop_width_m: float
    rows_each_side: int
    frames: int = 0
    """Frames of the dataset annotated (0 without a dataset)."""
    posed: int = 0
    on_row: int = 0
    """Frames over a surveyed row."""


def make_fieldmap(
    survey: Path | None,
    output: Path,
    *,
    dataset: Path | None = None,
    from_track: Path | None = None,
    geometry: Geometry | None = None,
    rig: FieldDefaults | None = None,
    window: float | None = None,
    plot: Path | None = None,
    advance: Callable[[int], None] | None = None,
    overwrite: bool = False,
) -> FieldMapResult:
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
        overwrite: with a dataset, replace a map it was labelled with under other parameters
            (and with it every later stage's outputs); without, that is refused.

    Raises:
        FieldMapError: for a bad survey or geometry, a track that misses the rows, or other
            parameters than the dataset's map was made with (without `overwrite`).

    Returns:
        The map's rows and regions, and the dataset's frame counts.
    """
    step = advance or (lambda n: None)
    if Path(output).suffix.lower() not in (".geojson", ".json"):
        raise FieldMapError(f"{output}: a field map is GeoJSON; give a name ending in .geojson")
    if plot is not None and Path(plot).suffix.lower() != ".png":
        raise FieldMapError(f"{plot}: the plot is a PNG; give a name ending in .png")
    geometry, window, recorded = _as_recorded(dataset, survey, geometry, rig, window)
    if (survey is None) == (from_track is None):
        raise FieldMapError("give a centreline file or --from-track DATASET (one of them)")
    inputs = _inputs(survey, output, dataset, from_track, geometry, rig, window, plot) | recorded
    done = _unchanged(dataset, inputs, output, plot)
    if done is not None:
        step(5)
        return done
    # The plotted track is the dataset's, else that of the dataset the rows come from (whose
    # frame `FieldMap.from_track` uses anyway).
    source = dataset if dataset is not None else from_track
    frame, tracks = read_track(source) if source is not None else (None, [])
    step(1)
    if from_track is not None:
        fmap = FieldMap.from_track(
            *read_track(from_track), **geometry.resolved(rig), where=f"{from_track} (track)"
        )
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
    ds = Dataset(dataset) if dataset is not None and Dataset(dataset).exists() else None
    if ds is not None:
        params = {
            "field": ds.store_path(output),
            "survey": ds.portable_path(survey or from_track or "."),  # ".": the dataset's track
            "survey_sha256": inputs["survey"],  # hashed once, by _inputs
            "window_m": window,
            **fmap.geometry(),
        }
        # Before the map is written: a refused run leaves the dataset's map as it was.
        params, _ = ds.check_params(STAGE, params, overwrite, FieldMapError)
    write_geojson(fmap, output)
    counts: dict[str, int] = {}
    if ds is not None:
        if ds.path(FRAMES).is_file():
            counts = add_row_pose(ds.root, fmap, window)
        outputs = [ds.store_path(p) for p in (output, plot) if p is not None]
        inside = [p for p in outputs if not Path(p).is_absolute()]  # only what is the dataset's
    step(1)
    if plot is not None:
        flags = [fmap.row_pose(t[:, 0], t[:, 1], np.nan, window=window).on_row for t in tracks]
        write_png(plot, render_field(fmap, tracks, flags))
    step(1)
    result = FieldMapResult(
        rows_surveyed=sum(r.surveyed for r in fmap.rows),
        rows_generated=sum(not r.surveyed for r in fmap.rows),
        regions=len(fmap.regions),
        lane_spacing_m=fmap.lane_spacing,
        crop_width_m=fmap.crop_width,
        rows_each_side=fmap.rows_each_side,
        **counts,
    )
    if ds is not None:  # complete once the plot is written too; `result` is what a later run
        # with the same inputs returns at once
        entry = {"params": params, "complete": True, "counts": counts, "outputs": inside}
        ds.set_stage(STAGE, {**entry, "inputs": inputs, "result": asdict(result)})
    return result


def _inputs(
    survey: Path | None,
    output: Path,
    dataset: Path | None,
    from_track: Path | None,
    geometry: Geometry,
    rig: FieldDefaults | None,
    window: float,
    plot: Path | None,
) -> dict[str, Any]:
    """Return everything a map, its plot and the pose columns come from, as JSON values.

    The survey by content; a dataset's track by its extract stage's record (frames.parquet
    itself is widened by later stages).
    """
    tracks = [Dataset(d).stage("extract") if d is not None else None for d in (dataset, from_track)]
    # relative inside the dataset, as every path the manifest keeps: a moved copy still resumes
    where = Dataset(dataset).store_path if dataset is not None else lambda p: str(p.resolve())
    value = {
        "survey": sha256_of(survey) if survey else None,
        "output": where(Path(output)),
        "plot": where(Path(plot)) if plot else None,
        "tracks": tracks,
        # Survey smoothing only when given: a map made before it existed keeps its inputs.
        "geometry": {k: v for k, v in asdict(geometry).items() if k != "smooth_survey" or v},
        "rig": asdict(rig) if rig else None,
        "window": window,
    }
    out: dict[str, Any] = json.loads(json.dumps(value, default=str))
    return out


def _unchanged(
    dataset: Path | None, inputs: dict[str, Any], output: Path, plot: Path | None
) -> FieldMapResult | None:
    """Return the recorded result if the stage completed from these inputs, else None.

    Its outputs (the GeoJSON, the plot, the pose columns) must all still be there.
    """
    if dataset is None or not Dataset(dataset).path(FRAMES).is_file():
        return None
    entry = Dataset(dataset).stage(STAGE) or {}
    if not entry.get("complete") or entry.get("inputs") != inputs or "result" not in entry:
        return None
    if not output.is_file() or (plot is not None and not plot.is_file()):
        return None
    names = set(pq.read_schema(Dataset(dataset).path(FRAMES)).names)
    if not {"row", "lateral_offset_m", "heading_error_deg", "on_row"} <= names:
        return None
    return FieldMapResult(**entry["result"])


def _as_recorded(
    dataset: Path | None,
    survey: Path | None,
    geometry: Geometry | None,
    rig: FieldDefaults | None,
    window: float | None,
) -> tuple[Geometry, float, dict[str, Any]]:
    """Return the geometry and window to use: as given, else as the dataset's map was made.

    A re-run on a dataset without geometry options or rig (a field GeoJSON brings its own
    geometry) takes the lane spacing, crop width and rows the stage recorded, so it resumes
    instead of refusing; without a record, the defaults. The third value holds the recorded
    free-resume inputs of what was filled in, which stand for it (so such a re-run is free).
    """
    geometry = geometry or Geometry()
    entry: dict[str, Any] = {}
    if dataset is not None and Dataset(dataset).exists():
        entry = Dataset(dataset).stage(STAGE) or {}
    last, inputs = entry.get("params") or {}, entry.get("inputs") or {}
    filled: list[str] = []
    if window is None:
        window = float(last.get("window_m", DEFAULT_WINDOW))
        filled.append("window")
    raw = survey is None or not is_field_geojson(survey)
    if last and raw and rig is None and not geometry.given():
        geometry = Geometry(
            lane_spacing=last.get("lane_spacing_m"),
            crop_width=last.get("crop_width_m"),
            rows_each_side=last.get("rows_each_side"),
            smooth_survey=last.get("smooth_survey_m"),
        )
        filled.append("geometry")
    return geometry, window, {k: inputs[k] for k in filled if k in inputs}


def _params(fmap: FieldMap) -> dict[str, Any]:
    return {
        "lane_spacing": fmap.lane_spacing,
        "crop_width": fmap.crop_width,
        "rows_each_side": fmap.rows_each_side,
        "smooth_survey": fmap.smooth_survey,
    }


def read_track(root: str | Path) -> tuple[LocalFrame, list[F64]]:
    """Return a dataset's local frame and its base track, (N, 3) x, y, z (m) per recording.

    The track is frames.parquet's poses, or gnss.parquet's fixes for a track-only dataset.

    Raises:
        FieldMapError: when the dataset has no local frame or no positions.
    """
    ds = Dataset(root)
    manifest = ds.manifest()
    try:
        frame = LocalFrame.from_dict(manifest["local_frame"])
    except (KeyError, TypeError, GeoError) as err:
        raise FieldMapError(f"{ds.manifest_path}: no usable 'local_frame' entry: {err}") from err
    for name in (FRAMES, GNSS):
        if not ds.path(name).is_file():
            continue
        table = ds.read(name)
        if table.num_rows == 0 or not {"x_m", "y_m"} <= set(table.column_names):
            continue
        wanted = ("x_m", "y_m", "z_m", "recording", "stamp_ns")
        cols = {
            c: table.column(c).to_numpy(zero_copy_only=False)
            for c in wanted
            if c in table.column_names
        }
        n = table.num_rows
        z = np.asarray(cols.get("z_m", np.zeros(n)), dtype=np.float64)
        xyz = np.column_stack([cols["x_m"], cols["y_m"], z]).astype(np.float64)
        recording = cols.get("recording", np.zeros(n))
        stamp = cols.get("stamp_ns", np.arange(n))
        tracks = []
        for rec in dict.fromkeys(recording.tolist()):
            sel = np.flatnonzero(recording == rec)
            tracks.append(xyz[sel[np.argsort(stamp[sel], kind="stable")]])
        return frame, tracks
    raise FieldMapError(f"{ds.root}: no positions (x_m, y_m) in {FRAMES} or {GNSS}")
