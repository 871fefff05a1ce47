"""Synthetic surveyed rows of known geometry, in WGS84, for the field-map tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa

from autolabel.dataset import FRAMES, Dataset
from autolabel.field.survey import Centreline
from autolabel.geo import LocalFrame

DATUM = (59.66, 10.77, 95.0)
FRAME = LocalFrame.enu(*DATUM)
STEP = 0.25


def straight_xy(k: int, spacing: float, length: float, yaw: float, start=(3.0, -2.0)):
    """Row k of parallel straight rows: k lane spacings left of row 0, which starts at `start`."""
    u = np.array([np.cos(yaw), np.sin(yaw)])
    n = np.array([-u[1], u[0]])
    t = np.linspace(0.0, length, round(length / STEP) + 1)
    return np.asarray(start) + k * spacing * n + t[:, None] * u


def arc_xy(radius: float, angle: float, centre=(5.0, 40.0), start=-np.pi / 2):
    """A counter-clockwise arc of `radius` about `centre` from polar angle `start`."""
    n = round(radius * angle / STEP) + 1
    phi = start + np.linspace(0.0, angle, n)
    return np.asarray(centre) + radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)


def centreline(row: int, xy, frame: LocalFrame = FRAME, source: str = "rows.csv") -> Centreline:
    lla = frame.to_wgs84(np.column_stack([xy, np.zeros(len(xy))]))
    return Centreline.from_points(row, lla[:, 0], lla[:, 1], lla[:, 2], source=source)


def write_csv(path: Path, rows, header="lat,lon,alt,row") -> Path:
    lines = [header]
    for c in rows:
        for la, lo, al in zip(c.lat.tolist(), c.lon.tolist(), c.alt.tolist(), strict=True):
            lines.append(f"{la!r},{lo!r},{al!r},{c.row}")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_geojson_lines(path: Path, rows, crs=None, coords=None) -> Path:
    feats = []
    for i, c in enumerate(rows):
        xyz = coords[i] if coords is not None else np.column_stack([c.lon, c.lat, c.alt])
        geom = {"type": "LineString", "coordinates": np.asarray(xyz).tolist()}
        feats.append({"type": "Feature", "properties": {"Row": c.row}, "geometry": geom})
    data = {"type": "FeatureCollection", "features": feats}
    if crs:
        data["crs"] = {"type": "name", "properties": {"name": crs}}
    path.write_text(json.dumps(data))
    return path


def make_dataset(root: Path, x, y, yaw_deg, frame: LocalFrame = FRAME, recording=None) -> Path:
    """A minimal extracted dataset: a manifest with the local frame and a frames table."""
    n = len(x)
    ds = Dataset(root)
    ds.update_manifest(local_frame=frame.to_dict())
    table = pa.table(
        {
            "frame_id": pa.array(np.arange(n, dtype=np.int64)),
            "recording": pa.array(recording if recording is not None else ["r0"] * n),
            "stamp_ns": pa.array(np.arange(n, dtype=np.int64) * 100_000_000),
            "x_m": pa.array(np.asarray(x, dtype=np.float64)),
            "y_m": pa.array(np.asarray(y, dtype=np.float64)),
            "z_m": pa.array(np.zeros(n)),
            "yaw_deg": pa.array(np.asarray(yaw_deg, dtype=np.float64)),
        }
    )
    ds.write(FRAMES, table)
    return root
