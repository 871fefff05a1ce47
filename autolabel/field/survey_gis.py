"""Surveys from GIS files (GeoPackage, Shapefile, FlatGeobuf ...) through pyogrio.

QGIS and most GNSS survey tools save centrelines in these formats. pyogrio (an optional extra,
`pip install 'autolabel[gis]'`, which bundles GDAL) reads the first layer; its features, their
properties and the layer's CRS become the same GeoJSON-like mapping the GeoJSON reader takes,
so both formats share one vocabulary (a `row` property, LineStrings or Points) and one set of
checks.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import mapping

from autolabel.errors import FieldMapError

GIS_SUFFIXES = (".gpkg", ".shp", ".fgb", ".gml", ".kml", ".gpx")
"""Vector formats read through GDAL (anything else is CSV or GeoJSON)."""


def read_gis(p: Path) -> dict[str, Any]:
    """Return the first layer of a GIS file as a GeoJSON FeatureCollection mapping.

    The layer's CRS, when it has one, is carried as a named `crs` member (its WKT).

    Raises:
        FieldMapError: naming the file when pyogrio is missing or GDAL cannot read it.
    """
    try:
        import pyogrio
        from pyogrio.errors import DataLayerError, DataSourceError
    except ImportError as err:
        raise FieldMapError(
            f"{p}: reading {p.suffix} surveys needs pyogrio: pip install 'autolabel[gis]'"
        ) from err
    try:
        meta, _, wkb, fields = pyogrio.raw.read(p)
    except (DataSourceError, DataLayerError) as err:
        raise FieldMapError(f"{p}: not a readable GIS file ({err})") from err
    names = list(meta.get("fields", []))
    features = []
    for i, g in enumerate(wkb):
        geom = None if g is None else shapely.from_wkb(g)
        props = {n: _plain(column[i]) for n, column in zip(names, fields, strict=True)}
        features.append(
            {
                "type": "Feature",
                "geometry": None if geom is None else mapping(geom),
                "properties": props,
            }
        )
    data: dict[str, Any] = {"type": "FeatureCollection", "features": features}
    if meta.get("crs"):
        data["crs"] = {"type": "name", "properties": {"name": meta["crs"]}}
    return data


def _plain(value: Any) -> Any:
    """Return a numpy scalar as the Python value the GeoJSON reader expects."""
    return value.item() if isinstance(value, np.generic) else value
