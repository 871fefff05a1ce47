"""Surveyed crop-row centrelines: reading CSV and GeoJSON files, and checking them.

A survey measures the centreline of each crop row with a GNSS receiver, a point about every
0.25 m. A CSV file has a header with `lat`, `lon` and optionally `alt` and `row` columns
(case-insensitive; `latitude`, `longitude`, `lng`, `height`, `row_id`... are understood). A
GeoJSON file holds LineString, MultiLineString or Point features whose `row` property names
the row; a legacy `crs` member naming another CRS is converted to WGS84 with pyproj.

Long because both survey formats share one column vocabulary, one row numbering and one
set of checks, which would otherwise be split across modules that must agree.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS, Geod, Transformer
from pyproj.exceptions import CRSError

from autolabel.errors import FieldMapError
from autolabel.field.survey_gis import GIS_SUFFIXES, read_gis

F64 = NDArray[np.float64]
_GEOD = Geod(ellps="WGS84")

MIN_STEP_M = 0.001
"""Consecutive points closer than this are duplicates."""
MAX_TURN_DEG = 60.0
"""A row that turns more than this between consecutive segments has its points out of order."""
MIN_TURN_STEP_M = 0.1
"""Segments shorter than this (a surveyor standing still, GNSS jitter) are not checked for turns."""

_LAT = {"lat", "latitude", "lat_deg", "latitude_deg", "phi"}
_LON = {"lon", "long", "lng", "longitude", "lon_deg", "longitude_deg", "lambda"}
_ALT = {"alt", "altitude", "alt_m", "altitude_m", "height", "height_m", "h", "ele", "elevation"}
_ROW = {"row", "row_id", "rowid", "row_no", "row_nr", "row_number", "crop_row", "rownumber"}
_WGS84 = {"urn:ogc:def:crs:ogc:1.3:crs84", "crs84", "epsg:4326", "urn:ogc:def:crs:epsg::4326"}


@dataclass(frozen=True, eq=False)
class Centreline:
    """One crop row's centreline: WGS84 points in survey order."""

    row: int
    """Row id, unique within a field."""
    lat: F64
    """Latitudes (N,), degrees."""
    lon: F64
    """Longitudes (N,), degrees."""
    alt: F64
    """Ellipsoidal heights (N,), metres; zeros when the survey has none (`has_alt` False)."""
    has_alt: bool = False
    source: str = ""
    """Where the row came from (a file name), for error messages."""

    def __post_init__(self) -> None:
        arrays = [np.array(a, dtype=np.float64).reshape(-1) for a in (self.lat, self.lon, self.alt)]
        if not arrays[0].shape == arrays[1].shape == arrays[2].shape:
            raise ValueError("lat, lon and alt must have the same length")
        for name, a in zip(("lat", "lon", "alt"), arrays, strict=True):
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    @classmethod
    def from_points(
        cls,
        row: int,
        lat: ArrayLike,
        lon: ArrayLike,
        alt: ArrayLike | None = None,
        source: str = "",
    ) -> Centreline:
        """Build from point arrays; `alt` None means the survey has no heights."""
        lat_a = np.asarray(lat, dtype=np.float64)
        lon_a = np.asarray(lon, dtype=np.float64)
        alt_a = np.zeros_like(lat_a) if alt is None else np.asarray(alt, dtype=np.float64)
        return cls(int(row), lat_a, lon_a, alt_a, alt is not None, source)

    def __len__(self) -> int:
        return int(self.lat.shape[0])

    @property
    def where(self) -> str:
        """'FILE: row N', the prefix of every error about this row."""
        return f"{self.source or 'survey'}: row {self.row}"


def read_centrelines(path: str | Path) -> list[Centreline]:
    """Read surveyed centrelines from a CSV, GeoJSON or GIS file, checked and in file order.

    GIS files (GeoPackage, Shapefile, ...: `GIS_SUFFIXES`) are read with pyogrio, their CRS
    honoured; see `survey_gis`.

    Raises:
        FieldMapError: naming the file (and row) for a missing, empty or malformed file, a row of
            one point, duplicate or out-of-order points, coordinates out of range (latitude and
            longitude swapped), or an unknown CRS.
    """
    p = Path(path)
    if not p.is_file():
        raise FieldMapError(f"{p}: survey file not found")
    if p.suffix.lower() in GIS_SUFFIXES:
        rows = _from_geojson(p, read_gis(p))
        for c in rows:
            check_centreline(c)
        return rows
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise FieldMapError(f"{p}: not a text file (give a CSV or GeoJSON survey)") from err
    if not text.strip():
        raise FieldMapError(f"{p}: empty file: no survey points")
    looks_json = p.suffix.lower() in {".geojson", ".json"} or text.lstrip().startswith("{")
    rows = _read_geojson(p, text) if looks_json else _read_csv(p, text)
    if not rows:
        raise FieldMapError(f"{p}: no survey points")
    for c in rows:
        check_centreline(c)
    return rows


def check_centreline(c: Centreline) -> None:
    """Check one row: two or more points, in range, no duplicates, in order along the row.

    Out of order means a turn of more than `MAX_TURN_DEG` between consecutive segments of at
    least `MIN_TURN_STEP_M`; shorter steps (jitter while standing still) are not judged.

    Raises:
        FieldMapError: naming the file, the row and the problem.
    """
    if len(c) < 2:
        raise FieldMapError(f"{c.where}: only one point; a row needs at least two")
    finite = np.isfinite(c.lat) & np.isfinite(c.lon) & np.isfinite(c.alt)
    if not finite.all():
        i = int(np.argmin(finite))
        raise FieldMapError(f"{c.where}, point {i}: coordinate is not a finite number")
    bad_lat = np.abs(c.lat) > 90.0
    if bad_lat.any():
        i = int(np.argmax(bad_lat))
        raise FieldMapError(
            f"{c.where}, point {i}: latitude {c.lat[i]:.7g} is out of range [-90, 90]: "
            "are latitude and longitude swapped?"
        )
    bad_lon = np.abs(c.lon) > 180.0
    if bad_lon.any():
        i = int(np.argmax(bad_lon))
        raise FieldMapError(f"{c.where}, point {i}: longitude {c.lon[i]:.7g} is out of range")
    az, _, dist = _GEOD.inv(c.lon[:-1], c.lat[:-1], c.lon[1:], c.lat[1:])
    dist, az = np.atleast_1d(dist), np.atleast_1d(az)
    dup = dist < MIN_STEP_M
    if dup.any():
        i = int(np.argmax(dup))
        raise FieldMapError(
            f"{c.where}: points {i} and {i + 1} are at the same position (duplicate point); "
            "remove one"
        )
    turn = np.abs((np.diff(az) + 180.0) % 360.0 - 180.0)
    long = dist >= MIN_TURN_STEP_M
    back = (turn > MAX_TURN_DEG) & long[:-1] & long[1:]
    if back.any():
        i = int(np.argmax(back)) + 1
        raise FieldMapError(
            f"{c.where}: points out of order: the row turns {turn[i - 1]:.0f} deg at point {i}; "
            "sort the points along the row, and give each row its own row id"
        )


# --- CSV -----------------------------------------------------------------------------------


def _key(name: str) -> str:
    """Normalise a column name: lower case, units in brackets dropped, separators as '_'."""
    name = re.sub(r"[\(\[].*?[\)\]]", "", name.strip().lower())
    return re.sub(r"[^a-z0-9]+", "_", name).strip("_")


def _column(header: list[str], names: set[str]) -> int | None:
    keys = [_key(h) for h in header]
    hits = [i for i, k in enumerate(keys) if k in names]
    return hits[0] if hits else None


def _read_csv(p: Path, text: str) -> list[Centreline]:
    first = text.lstrip().splitlines()[0]
    delimiter = max(",;\t", key=first.count)
    if first.count(delimiter) == 0:
        delimiter = " "
    reader = csv.reader(text.splitlines(), delimiter=delimiter, skipinitialspace=True)
    # (line number in the file, fields): blank lines are skipped but still counted
    lines = [(reader.line_num, r) for r in reader if r and any(f.strip() for f in r)]
    if not lines:
        raise FieldMapError(f"{p}: empty file: no survey points")
    (header_line, header), body = lines[0], lines[1:]
    i_lat, i_lon = _column(header, _LAT), _column(header, _LON)
    if i_lat is None or i_lon is None:
        raise FieldMapError(
            f"{p}: line {header_line}: no {'latitude' if i_lat is None else 'longitude'} column "
            f"in the header {header!r}; expected columns lat, lon[, alt][, row]"
        )
    if not body:
        raise FieldMapError(f"{p}: empty file: a header but no survey points")
    i_alt, i_row = _column(header, _ALT), _column(header, _ROW)
    order: dict[int, list[tuple[float, float, float]]] = {}
    for n, fields in body:
        if delimiter == ";":  # spreadsheets that write decimal commas
            fields = [f.replace(",", ".") for f in fields]
        try:
            lat, lon = float(fields[i_lat]), float(fields[i_lon])
            alt = float(fields[i_alt]) if i_alt is not None else 0.0
        except (ValueError, IndexError) as err:
            raise FieldMapError(f"{p}: line {n}: not a number in {fields!r}") from err
        row = _row_id(fields[i_row] if i_row is not None and i_row < len(fields) else 0, p, n)
        order.setdefault(row, []).append((lat, lon, alt))
    out = []
    for row, pts in order.items():
        a = np.array(pts, dtype=np.float64)
        alt_a = a[:, 2] if i_alt is not None else None
        out.append(Centreline.from_points(row, a[:, 0], a[:, 1], alt_a, source=str(p)))
    return out


def _row_id(value: Any, p: Path, where: int | str) -> int:
    try:
        f = float(value)
    except (TypeError, ValueError):
        f = math.nan
    if not math.isfinite(f) or f != int(f):
        loc = f"line {where}" if isinstance(where, int) else where
        raise FieldMapError(f"{p}: {loc}: row id {value!r} is not a whole number")
    return int(f)


# --- GeoJSON -------------------------------------------------------------------------------


def _features(p: Path, data: Any) -> list[dict[str, Any]]:
    kind = data.get("type") if isinstance(data, dict) else None
    if kind == "FeatureCollection":
        feats = data.get("features")
        if not isinstance(feats, list):
            raise FieldMapError(f"{p}: a FeatureCollection without a 'features' list")
        return feats
    if kind == "Feature":
        return [data]
    if kind in {"LineString", "MultiLineString", "Point"}:
        return [{"type": "Feature", "geometry": data, "properties": {}}]
    raise FieldMapError(f"{p}: not GeoJSON (type {kind!r}); give a FeatureCollection of rows")


def _crs_transformer(p: Path, data: Any) -> Transformer | None:
    crs = data.get("crs") if isinstance(data, dict) else None
    if crs is None:
        return None
    name = crs.get("properties", {}).get("name") if isinstance(crs, dict) else None
    if not isinstance(name, str):
        raise FieldMapError(f"{p}: unknown CRS {crs!r}: expected {{'type': 'name', ...}}")
    if name.strip().lower() in _WGS84:
        return None
    try:
        src = CRS.from_user_input(name)
    except CRSError as err:
        msg = f"{p}: unknown CRS {name!r}; use WGS84 (RFC 7946) or a code such as EPSG:25832"
        raise FieldMapError(msg) from err
    return Transformer.from_crs(src, "EPSG:4979", always_xy=True)


def _props_row(props: dict[str, Any]) -> Any:
    for k, v in props.items():
        if _key(k) in _ROW:
            return v
    return None


def _coords(p: Path, where: str, coords: Any, depth: int) -> F64:
    try:
        a = np.array(coords, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise FieldMapError(f"{p}: {where}: coordinates are not numbers") from err
    if a.ndim != depth or a.shape[-1] not in (2, 3) or a.size == 0:
        raise FieldMapError(f"{p}: {where}: malformed coordinates (expected [lon, lat(, alt)])")
    return a.reshape(-1, a.shape[-1])


def _read_geojson(p: Path, text: str) -> list[Centreline]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise FieldMapError(f"{p}: not valid JSON: {err}") from err
    return _from_geojson(p, data)


def _from_geojson(p: Path, data: Any) -> list[Centreline]:
    """Return the rows of a parsed GeoJSON (or GIS layer) mapping."""
    transformer = _crs_transformer(p, data)
    lines: dict[int, F64] = {}
    points: dict[int, list[F64]] = {}
    n_line = 0
    for n, feat in enumerate(_features(p, data)):
        geom = feat.get("geometry") if isinstance(feat, dict) else None
        props = (feat.get("properties") or {}) if isinstance(feat, dict) else {}
        if not isinstance(geom, dict) or props.get("surveyed") is False:
            continue
        kind = geom.get("type")
        where = f"feature {n}"
        raw = _props_row(props)
        if kind in {"LineString", "MultiLineString"}:
            row = n_line if raw is None else _row_id(raw, p, where)
            n_line += 1
            if kind == "LineString":
                xyz = _coords(p, where, geom.get("coordinates"), 2)
            else:
                parts = geom.get("coordinates") or []
                xyz = np.concatenate([_coords(p, where, part, 2) for part in parts or [[]]])
            if row in lines or row in points:
                raise FieldMapError(f"{p}: {where}: row {row} appears in more than one feature")
            lines[row] = xyz
        elif kind == "Point":
            if raw is None:
                raise FieldMapError(f"{p}: {where}: a Point without a 'row' property")
            row = _row_id(raw, p, where)
            if row in lines:
                raise FieldMapError(f"{p}: {where}: row {row} appears in more than one feature")
            points.setdefault(row, []).append(_coords(p, where, geom.get("coordinates"), 1))
    merged = {**lines, **{r: np.concatenate(v) for r, v in points.items()}}
    if not merged:
        raise FieldMapError(f"{p}: empty file: no LineString, MultiLineString or Point rows")
    return [_centreline(p, row, xyz, transformer) for row, xyz in merged.items()]


def _centreline(p: Path, row: int, xyz: F64, transformer: Transformer | None) -> Centreline:
    has_alt = xyz.shape[1] == 3
    x, y = xyz[:, 0], xyz[:, 1]
    z = xyz[:, 2] if has_alt else np.zeros_like(x)
    if transformer is not None:
        x, y, z = (np.asarray(v, dtype=np.float64) for v in transformer.transform(x, y, z))
    return Centreline.from_points(row, y, x, z if has_alt else None, source=str(p))
