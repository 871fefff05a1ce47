"""Surveys from GIS files: a GeoPackage and a Shapefile written by GDAL (pyogrio) itself."""

import numpy as np
import pytest
import shapely
from pyproj import Transformer

from autolabel.errors import FieldMapError
from autolabel.field.survey import read_centrelines

pyogrio = pytest.importorskip("pyogrio")

LAT0, LON0 = 59.6639, 10.7620
UTM = Transformer.from_crs("EPSG:4326", "EPSG:25832", always_xy=True)


def _rows_utm():
    """Two 20 m rows 1.25 m apart, in UTM 32N (m), as QGIS would save them."""
    e0, n0 = UTM.transform(LON0, LAT0)
    return {
        3: np.array([[e0, n0], [e0 + 10.0, n0 + 0.01], [e0 + 20.0, n0]]),
        4: np.array([[e0, n0 + 1.25], [e0 + 20.0, n0 + 1.25]]),
    }


def _write(path, driver, crs="EPSG:25832"):
    rows = _rows_utm()
    wkb = np.array([shapely.to_wkb(shapely.LineString(xy)) for xy in rows.values()], dtype=object)
    row_ids = np.array(list(rows), dtype=np.int32)
    pyogrio.raw.write(
        path, wkb, [row_ids], fields=["row"], geometry_type="LineString", crs=crs, driver=driver
    )
    return rows


@pytest.mark.parametrize(
    ("name", "driver"), [("rows.gpkg", "GPKG"), ("rows.shp", "ESRI Shapefile")]
)
def test_gis_centrelines_keep_rows_and_honour_the_crs(tmp_path, name, driver):
    rows = _write(tmp_path / name, driver)
    lines = read_centrelines(tmp_path / name)
    assert [c.row for c in lines] == [3, 4]
    back = Transformer.from_crs("EPSG:4326", "EPSG:25832", always_xy=True)
    for c in lines:
        e, n = back.transform(c.lon, c.lat)
        np.testing.assert_allclose(np.column_stack([e, n]), rows[c.row], atol=1e-6)  # metres
    assert abs(lines[0].lat[0] - LAT0) < 1e-9
    assert abs(lines[0].lon[0] - LON0) < 1e-9


def test_an_unreadable_gis_file_names_itself(tmp_path):
    bad = tmp_path / "rows.gpkg"
    bad.write_bytes(b"not a geopackage")
    with pytest.raises(FieldMapError, match=r"rows\.gpkg: not a readable GIS file"):
        read_centrelines(bad)
