"""Field maps on disk: WGS84 GeoJSON out and back, and a loader for either kind of field file.

A field GeoJSON (RFC 7946, opens in QGIS) is a FeatureCollection of crop and lane polygons
(`label` 1 or 2, `row`, `rows`) and row centrelines (`kind` "centreline", `surveyed`). A
foreign member `autolabel` holds what rebuilds the map exactly: the format version, the
geometry (`lane_spacing_m`, `crop_width_m`, `rows_each_side`) and the local frame. Reading
rebuilds the polygons from the surveyed centrelines, so a map read back equals the map
written, and the polygons in the file are for people and GIS tools.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import mapping

from autolabel.atomic import write_bytes
from autolabel.errors import FieldMapError, GeoError
from autolabel.field.fieldmap import FieldMap, local_line
from autolabel.field.ground import LABELS
from autolabel.field.survey import Centreline, read_centrelines
from autolabel.geo import LocalFrame

F64 = NDArray[np.float64]
FORMAT = "autolabel-fieldmap"
VERSION = 1
MAX_TRACK_DISTANCE = 50.0
"""A survey whose rows all lie further than this (m) from the recorded track is an error."""


def to_geojson(fieldmap: FieldMap) -> dict[str, Any]:
    """Return the map as a WGS84 GeoJSON FeatureCollection (a JSON-able dict)."""
    frame = fieldmap.frame

    def to_lonlat(xy: F64) -> F64:
        lla = frame.to_wgs84(np.column_stack([xy, np.zeros(len(xy))]))
        return lla[:, [1, 0]]

    features: list[dict[str, Any]] = []
    for region in fieldmap.regions:
        geom = shapely.orient_polygons(shapely.transform(region.polygon, to_lonlat))
        props: dict[str, Any] = {
            "kind": LABELS[region.label],
            "label": region.label,
            "row": region.row,
            "rows": list(region.rows),
        }
        features.append({"type": "Feature", "properties": props, "geometry": mapping(geom)})
    surveyed = {c.row: c for c in fieldmap.centrelines}
    for row in fieldmap.rows:
        props = {"kind": "centreline", "row": row.id, "surveyed": row.surveyed}
        if row.surveyed:
            c = surveyed[row.id]
            cols = [c.lon, c.lat, c.alt] if c.has_alt else [c.lon, c.lat]
            coords = np.column_stack(cols).tolist()
        else:
            props |= {"parent": row.parent, "offset": row.offset}
            coords = to_lonlat(row.line).tolist()
        geometry = {"type": "LineString", "coordinates": coords}
        features.append({"type": "Feature", "properties": props, "geometry": geometry})
    meta = {"format": FORMAT, "version": VERSION, **fieldmap.geometry()}
    meta["local_frame"] = frame.to_dict()
    return {"type": "FeatureCollection", "autolabel": meta, "features": features}


def write_geojson(fieldmap: FieldMap, path: str | Path) -> None:
    """Write the map as WGS84 GeoJSON, atomically."""
    write_bytes(path, (json.dumps(to_geojson(fieldmap)) + "\n").encode())


def _meta(path: Path) -> dict[str, Any] | None:
    """Return the `autolabel` member of a field GeoJSON, None for any other file."""
    if path.suffix.lower() not in {".geojson", ".json"}:
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    meta = data.get("autolabel") if isinstance(data, dict) else None
    return meta if isinstance(meta, dict) and meta.get("format") == FORMAT else None


def is_field_geojson(path: str | Path) -> bool:
    """Return True when `path` is a field map written by `write_geojson`."""
    return _meta(Path(path)) is not None


def read_geojson(
    path: str | Path,
    frame: LocalFrame | None = None,
    **geometry: Any,
) -> FieldMap:
    """Rebuild a map written by `write_geojson`.

    Args:
        path: the field GeoJSON.
        frame: build in this local frame instead of the file's (e.g. a dataset's).
        **geometry: `lane_spacing`, `crop_width`, `crop_fraction`, `rows_each_side`,
            `smooth_survey` overriding the file's; None values are ignored.

    Raises:
        FieldMapError: for a file that is not a field map, or a bad geometry.
    """
    p = Path(path)
    meta = _meta(p)
    if meta is None:
        raise FieldMapError(f"{p}: not an autolabel field map GeoJSON (no 'autolabel' member)")
    if meta.get("version") != VERSION:
        raise FieldMapError(f"{p}: field map version {meta.get('version')!r}, expected {VERSION}")
    try:
        stored: dict[str, Any] = {
            "lane_spacing": float(meta["lane_spacing_m"]),
            "crop_width": float(meta["crop_width_m"]),
            "rows_each_side": int(meta["rows_each_side"]),
            "smooth_survey": float(meta.get("smooth_survey_m", 0.0)),
        }
        own_frame = LocalFrame.from_dict(meta["local_frame"])
    except (KeyError, TypeError, ValueError, GeoError) as err:
        raise FieldMapError(f"{p}: 'autolabel' member is incomplete or malformed: {err}") from err
    given = {k: v for k, v in geometry.items() if v is not None}
    if "crop_fraction" in given:
        stored.pop("crop_width")
    return FieldMap.build(read_centrelines(p), frame or own_frame, **(stored | given))


def load_field(
    path: str | Path,
    frame: LocalFrame | None = None,
    *,
    lane_spacing: float | None = None,
    crop_width: float | None = None,
    crop_fraction: float | None = None,
    rows_each_side: int | None = None,
    smooth_survey: float | None = None,
) -> FieldMap:
    """Load a field from a field GeoJSON or a centreline survey (CSV or GeoJSON).

    A field GeoJSON brings its own geometry, which the arguments override; a survey takes
    them from the arguments (None: lane spacing 1.25 m, crop fraction 0.49, one row each
    side, no survey smoothing). `frame` None uses the field file's frame, or ENU at the
    survey's first point.
    """
    p = Path(path)
    geometry: dict[str, Any] = {
        "lane_spacing": lane_spacing,
        "crop_width": crop_width,
        "crop_fraction": crop_fraction,
        "rows_each_side": rows_each_side,
        "smooth_survey": smooth_survey,
    }
    if _meta(p) is not None:
        return read_geojson(p, frame, **geometry)
    given = {k: v for k, v in geometry.items() if v is not None}
    return FieldMap.build(read_centrelines(p), frame, **given)


def check_track(fieldmap: FieldMap, x: F64, y: F64, track: str = "the track") -> None:
    """Check that a recorded track (local x, y in m) comes near the surveyed rows.

    Raises:
        FieldMapError: naming the survey when every row is more than `MAX_TRACK_DISTANCE`
            from the track, with a hint when swapping latitude and longitude would fit.
    """
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return
    src = fieldmap.centrelines[0].source or "survey"
    distance = _closest(fieldmap, fieldmap.centrelines, x[ok], y[ok])
    if distance <= MAX_TRACK_DISTANCE:
        return
    swapped = [
        Centreline.from_points(c.row, c.lon, c.lat, c.alt, c.source) for c in fieldmap.centrelines
    ]
    plausible = all(np.all(np.abs(c.lat) <= 90) for c in swapped)
    if plausible and _closest(fieldmap, swapped, x[ok], y[ok]) <= MAX_TRACK_DISTANCE:
        raise FieldMapError(
            f"{src}: the rows are {_km(distance)} from {track}, but would fit with "
            "latitude and longitude swapped: are the columns swapped?"
        )
    raise FieldMapError(
        f"{src}: the rows are {_km(distance)} from {track}: is this the survey of that field?"
    )


def _closest(
    fieldmap: FieldMap, rows: list[Centreline] | tuple[Centreline, ...], x: F64, y: F64
) -> float:
    frame = fieldmap.frame
    lines = [shapely.LineString(local_line(frame, c)) for c in rows]
    points = shapely.multipoints(np.column_stack([x, y]))
    return float(min(shapely.distance(points, line) for line in lines))


def _km(d: float) -> str:
    return f"{d / 1000:.1f} km" if d >= 1000 else f"{d:.0f} m"
