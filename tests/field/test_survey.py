"""Surveyed centrelines: CSV and GeoJSON files, their vocabulary, row ids, CRSs and checks.

Every file is a real file in `tmp_path`; every error is pinned to start with the file's path
(and the row, line or feature it is about).
"""

import json
import math
import re

import numpy as np
import pytest
from field_synth import FRAME, arc_xy, centreline, straight_xy
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod, Transformer

from autolabel.errors import FieldMapError
from autolabel.field.survey import (
    MAX_TURN_DEG,
    MIN_STEP_M,
    MIN_TURN_STEP_M,
    Centreline,
    check_centreline,
    read_centrelines,
)

GEOD = Geod(ellps="WGS84")
ROW_A = centreline(3, straight_xy(0, 1.25, 5.0, 0.4))
ROW_B = centreline(8, arc_xy(20.0, 0.3, centre=(-10.0, 30.0)))


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def raises_at(path, message):
    """pytest.raises for a FieldMapError whose message starts with the file's path."""
    return pytest.raises(FieldMapError, match="^" + re.escape(str(path)) + ": " + message)


def csv_text(rows, header="lat,lon,alt,row", sep=",", alt=True, row=True):
    lines = [header]
    for c in rows:
        for la, lo, al in zip(c.lat.tolist(), c.lon.tolist(), c.alt.tolist(), strict=True):
            fields = (
                [repr(la), repr(lo)] + ([repr(al)] if alt else []) + ([str(c.row)] if row else [])
            )
            lines.append(sep.join(fields))
    return "\n".join(lines) + "\n"


def local(c):
    return FRAME.to_local(c.lat, c.lon, c.alt)


def assert_same_row(got, want, atol_m=1e-6):
    assert got.row == want.row
    np.testing.assert_allclose(got.lat, want.lat, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got.lon, want.lon, rtol=0, atol=1e-10)
    if got.has_alt:
        np.testing.assert_allclose(got.alt, want.alt, atol=atol_m)


# -- Centreline ------------------------------------------------------------------------------


def test_centreline_arrays_are_read_only_copies():
    lat = np.array([59.66, 59.6601])
    c = Centreline.from_points(2, lat, [10.77, 10.77], source="rows.csv")
    lat[0] = 0.0
    assert c.lat[0] == 59.66
    with pytest.raises(ValueError, match="read-only"):
        c.lat[0] = 1.0
    assert not c.has_alt
    np.testing.assert_array_equal(c.alt, [0.0, 0.0])
    assert len(c) == 2
    assert c.where == "rows.csv: row 2"
    assert Centreline.from_points(2, lat, lat).where == "survey: row 2"
    assert Centreline.from_points(1, [1.0], [2.0], [3.0]).has_alt
    with pytest.raises(ValueError, match="same length"):
        Centreline(1, np.zeros(2), np.zeros(3), np.zeros(2))


# -- CSV: columns, delimiters, rows -----------------------------------------------------------

LAT_NAMES = ["lat", "Latitude", "LAT_DEG", "latitude (deg)", "Latitude [°]", "phi"]
LON_NAMES = ["lon", "long", "LNG", "Longitude", "lon_deg", "longitude [deg]", "lambda"]
ALT_NAMES = ["alt", "Altitude", "height", "Height [m]", "h", "ele", "elevation", "alt_m"]
ROW_NAMES = ["row", "Row_ID", "row id", "rowid", "Row No", "row_nr", "row-number", "crop_row"]


@pytest.mark.parametrize(
    ("lat", "lon", "alt", "row"),
    [
        (
            la,
            LON_NAMES[i % len(LON_NAMES)],
            ALT_NAMES[i % len(ALT_NAMES)],
            ROW_NAMES[i % len(ROW_NAMES)],
        )
        for i, la in enumerate(LAT_NAMES)
    ]
    + [("lat", lo, "alt", "row") for lo in LON_NAMES]
    + [("lat", "lon", a, "row") for a in ALT_NAMES]
    + [("lat", "lon", "alt", r) for r in ROW_NAMES],
)
def test_csv_column_vocabulary(tmp_path, lat, lon, alt, row):
    p = write(tmp_path, "rows.csv", csv_text([ROW_A, ROW_B], header=f"{lat},{lon},{alt},{row}"))
    a, b = read_centrelines(p)
    assert_same_row(a, ROW_A)
    assert_same_row(b, ROW_B)
    assert a.has_alt
    assert a.source == str(p)


def test_csv_columns_in_any_order_with_extra_columns(tmp_path):
    lines = ["Row,quality,ALT,Lon,Lat,time"]
    for la, lo, al in zip(ROW_A.lat.tolist(), ROW_A.lon.tolist(), ROW_A.alt.tolist(), strict=True):
        lines.append(f"3,4,{al!r},{lo!r},{la!r},12:00:00")
    (got,) = read_centrelines(write(tmp_path, "x.csv", "\n".join(lines)))
    assert_same_row(got, ROW_A)


@pytest.mark.parametrize(
    ("sep", "decimal"),
    [(",", "."), (";", "."), (";", ","), ("\t", "."), (" ", "."), ("   ", ".")],
    ids=["comma", "semicolon", "semicolon-decimal-comma", "tab", "space", "spaces"],
)
def test_csv_delimiters(tmp_path, sep, decimal):
    text = csv_text([ROW_A, ROW_B], header=sep.join(["lat", "lon", "alt", "row"]), sep=sep)
    if decimal == ",":
        text = text.replace(".", ",")
    a, b = read_centrelines(write(tmp_path, "rows.txt", text))
    assert_same_row(a, ROW_A)
    assert_same_row(b, ROW_B)


def test_csv_byte_order_mark_and_windows_line_ends(tmp_path):
    p = tmp_path / "excel.csv"
    p.write_bytes(b"\xef\xbb\xbf" + csv_text([ROW_A]).replace("\n", "\r\n").encode())
    (got,) = read_centrelines(p)
    assert_same_row(got, ROW_A)


def test_csv_without_heights_or_row_column(tmp_path):
    p = write(tmp_path, "flat.csv", csv_text([ROW_A], header="lat,lon", alt=False, row=False))
    (got,) = read_centrelines(p)
    assert got.row == 0
    assert not got.has_alt
    np.testing.assert_array_equal(got.alt, np.zeros(len(ROW_A)))


def test_csv_rows_keep_first_appearance_order_and_gather_their_points(tmp_path):
    a, b = ROW_A, ROW_B
    lines = ["lat,lon,row"]
    # row 8's first point, then all of row 3, then the rest of row 8
    lines.append(f"{b.lat[0].item()!r},{b.lon[0].item()!r},8")
    lines += [
        f"{la!r},{lo!r},3.0" for la, lo in zip(a.lat.tolist(), a.lon.tolist(), strict=True)
    ]  # "3.0" is 3
    lines += [
        f"{la!r},{lo!r},8" for la, lo in zip(b.lat[1:].tolist(), b.lon[1:].tolist(), strict=True)
    ]
    got = read_centrelines(write(tmp_path, "mixed.csv", "\n".join(lines)))
    assert [c.row for c in got] == [8, 3]
    np.testing.assert_array_equal(got[0].lat, b.lat)
    np.testing.assert_array_equal(got[1].lon, a.lon)


@pytest.mark.parametrize(
    ("row", "shown"), [("A", "'A'"), ("2.5", "'2.5'"), ("nan", "'nan'"), ("", "''")]
)
def test_csv_row_ids_must_be_whole_numbers(tmp_path, row, shown):
    p = write(tmp_path, "ids.csv", f"lat,lon,row\n59.66,10.77,1\n59.6601,10.77,{row}\n")
    with raises_at(p, f"line 3: row id {re.escape(shown)} is not a whole number$"):
        read_centrelines(p)


def test_csv_errors_name_the_line(tmp_path):
    p = write(tmp_path, "bad.csv", "lat,lon\n59.66,10.77\n59.6601,ten\n")
    with raises_at(p, r"line 3: not a number in \['59.6601', 'ten'\]$"):
        read_centrelines(p)
    p = write(tmp_path, "short.csv", "lat,lon,alt\n59.66,10.77,90\n59.6601\n")
    with raises_at(p, r"line 3: not a number in \['59.6601'\]$"):
        read_centrelines(p)


def test_csv_errors_count_blank_lines(tmp_path):
    """Blank lines (between rows, or before the header) count: the line number is the file's."""
    p = write(tmp_path, "gaps.csv", "lat,lon,row\n59.66,10.77,1\n59.6601,10.77,1\n\n59.67,x,2\n")
    with raises_at(p, r"line 5: not a number in"):
        read_centrelines(p)
    p = write(tmp_path, "lead.csv", "\n\nlat,lon,row\n59.66,10.77,1\n59.6601,10.77,B\n")
    with raises_at(p, r"line 5: row id 'B' is not a whole number"):
        read_centrelines(p)
    p = write(tmp_path, "cols.csv", "\n\nx,y\n1,2\n")
    with raises_at(p, r"line 3: no latitude column"):
        read_centrelines(p)


def test_csv_header_errors(tmp_path):
    p = write(tmp_path, "xy.csv", "x,y,z\n1,2,3\n")
    with raises_at(
        p,
        re.escape("line 1: no latitude column in the header ['x', 'y', 'z']; expected columns "
                  "lat, lon[, alt][, row]") + "$",
    ):  # fmt: skip
        read_centrelines(p)
    p = write(tmp_path, "nolon.csv", "lat,east\n59.66,3\n")
    with raises_at(p, "line 1: no longitude column in the header"):
        read_centrelines(p)
    p = write(tmp_path, "header.csv", "lat,lon,row\n\n\n")
    with raises_at(p, "empty file: a header but no survey points$"):
        read_centrelines(p)


def test_files_that_are_not_surveys(tmp_path):
    with raises_at(tmp_path / "none.csv", "survey file not found$"):
        read_centrelines(tmp_path / "none.csv")
    (tmp_path / "folder.csv").mkdir()
    with raises_at(tmp_path / "folder.csv", "survey file not found$"):
        read_centrelines(tmp_path / "folder.csv")
    p = tmp_path / "photo.csv"
    p.write_bytes(b"\xff\xd8\xff\xe0\x00\x10JFIF\x00\xff")
    with raises_at(p, r"not a text file \(give a CSV or GeoJSON survey\)$"):
        read_centrelines(p)
    p = write(tmp_path, "blank.csv", "  \n\n ")
    with raises_at(p, "empty file: no survey points$"):
        read_centrelines(p)


# -- GeoJSON ---------------------------------------------------------------------------------


def line_feature(c, props=None, kind="LineString", coords=None):
    xyz = np.column_stack([c.lon, c.lat, c.alt]) if coords is None else coords
    return {
        "type": "Feature",
        "properties": {"row": c.row} if props is None else props,
        "geometry": {"type": kind, "coordinates": np.asarray(xyz).tolist()},
    }


def collection(*features, **extra):
    return json.dumps({"type": "FeatureCollection", "features": list(features), **extra})


@pytest.mark.parametrize("key", ["row", "ROW", "Row_ID", "row no", "crop_row"])
def test_geojson_row_property_spellings(tmp_path, key):
    p = write(tmp_path, "rows.geojson", collection(line_feature(ROW_A, {key: 3, "name": "x"})))
    (got,) = read_centrelines(p)
    assert_same_row(got, ROW_A)
    assert got.has_alt


def test_geojson_shapes_feature_collection_feature_and_bare_geometry(tmp_path):
    feature = line_feature(ROW_A)
    for name, data in (
        ("feature.geojson", feature),
        ("geometry.json", feature["geometry"]),  # no properties: the first line is row 0
    ):
        (got,) = read_centrelines(write(tmp_path, name, json.dumps(data)))
        assert got.row == (3 if name.startswith("feature") else 0)
        np.testing.assert_array_equal(got.lat, ROW_A.lat)
    # A file that starts with '{' is GeoJSON whatever its name.
    (got,) = read_centrelines(write(tmp_path, "rows.txt", collection(feature)))
    assert got.row == 3


def test_geojson_lines_without_a_row_are_numbered_in_feature_order(tmp_path):
    a, b = line_feature(ROW_A, {}), line_feature(ROW_B, {"name": "north"})
    point = {
        "type": "Feature",
        "properties": {},
        "geometry": {"type": "Polygon", "coordinates": []},
    }
    got = read_centrelines(write(tmp_path, "n.geojson", collection(a, point, b)))
    assert [c.row for c in got] == [0, 1]
    np.testing.assert_array_equal(got[1].lon, ROW_B.lon)


def test_geojson_two_dimensional_coordinates_have_no_heights(tmp_path):
    f = line_feature(ROW_A, coords=np.column_stack([ROW_A.lon, ROW_A.lat]))
    (got,) = read_centrelines(write(tmp_path, "2d.geojson", collection(f)))
    assert not got.has_alt
    np.testing.assert_array_equal(got.alt, 0.0)


def test_geojson_multilinestring_parts_join_in_order(tmp_path):
    xyz = np.column_stack([ROW_B.lon, ROW_B.lat, ROW_B.alt])
    f = line_feature(ROW_B, kind="MultiLineString", coords=None)
    f["geometry"]["coordinates"] = [xyz[:8].tolist(), xyz[8:16].tolist(), xyz[16:].tolist()]
    (got,) = read_centrelines(write(tmp_path, "m.geojson", collection(f)))
    assert_same_row(got, ROW_B)


def test_geojson_points_gather_into_rows_in_file_order(tmp_path):
    feats = []
    for c in (ROW_A, ROW_B):
        for la, lo in zip(c.lat, c.lon, strict=True):
            feats.append(
                {
                    "type": "Feature",
                    "properties": {"Row": str(c.row)},
                    "geometry": {"type": "Point", "coordinates": [lo, la]},
                }
            )
    feats = feats[len(ROW_A) :][:1] + feats[: len(ROW_A)] + feats[len(ROW_A) + 1 :]
    got = read_centrelines(write(tmp_path, "p.geojson", collection(*feats)))
    assert [c.row for c in got] == [8, 3]
    np.testing.assert_array_equal(got[0].lat, ROW_B.lat)
    assert not got[0].has_alt


def test_geojson_skips_generated_rows_of_a_field_file(tmp_path):
    gen = line_feature(ROW_B, {"row": 9, "surveyed": False})
    got = read_centrelines(write(tmp_path, "f.geojson", collection(line_feature(ROW_A), gen)))
    assert [c.row for c in got] == [3]


@pytest.mark.parametrize(
    "name", ["CRS84", "urn:ogc:def:crs:OGC:1.3:CRS84", "EPSG:4326", "urn:ogc:def:crs:EPSG::4326"]
)
def test_geojson_wgs84_crs_names_are_taken_as_lon_lat(tmp_path, name):
    crs = {"type": "name", "properties": {"name": name}}
    (got,) = read_centrelines(
        write(tmp_path, "w.geojson", collection(line_feature(ROW_A), crs=crs))
    )
    assert_same_row(got, ROW_A)


@pytest.mark.parametrize(
    ("code", "dims"), [("EPSG:25832", 3), ("urn:ogc:def:crs:EPSG::32632", 2), ("EPSG:3035", 2)]
)
def test_geojson_projected_crs_is_converted_to_wgs84(tmp_path, code, dims):
    name = code.replace("urn:ogc:def:crs:EPSG::", "EPSG:")
    to = Transformer.from_crs("EPSG:4979", name, always_xy=True)
    x, y, z = to.transform(ROW_B.lon, ROW_B.lat, ROW_B.alt)
    coords = np.column_stack([x, y, z][:dims])
    crs = {"type": "name", "properties": {"name": code}}
    f = line_feature(ROW_B, coords=coords)
    (got,) = read_centrelines(write(tmp_path, "p.geojson", collection(f, crs=crs)))
    assert got.has_alt == (dims == 3)
    err = np.abs(local(got)[:, :2] - local(ROW_B)[:, :2]).max()
    assert err < 1e-3  # metres


def test_geojson_errors_name_the_file_and_feature(tmp_path):
    a = line_feature(ROW_A)
    cases = [
        ("{not json", r"not valid JSON: "),
        (json.dumps([1, 2]), r"not GeoJSON \(type None\); give a FeatureCollection of rows$"),
        (json.dumps({"type": "Topology"}), r"not GeoJSON \(type 'Topology'\)"),
        (
            json.dumps({"type": "FeatureCollection"}),
            r"a FeatureCollection without a 'features' list$",
        ),
        (collection(), r"empty file: no LineString, MultiLineString or Point rows$"),
        (collection(a, a), r"feature 1: row 3 appears in more than one feature$"),
        (
            collection(a, {"type": "Feature", "properties": {"row": 3},
                           "geometry": {"type": "Point", "coordinates": [10.7, 59.6]}}),
            r"feature 1: row 3 appears in more than one feature$",
        ),
        (
            collection({"type": "Feature", "properties": {"row": 3},
                        "geometry": {"type": "Point", "coordinates": [10.7, 59.6]}}, a),
            r"feature 1: row 3 appears in more than one feature$",
        ),
        (
            collection({"type": "Feature", "properties": {},
                        "geometry": {"type": "Point", "coordinates": [10.7, 59.6]}}),
            r"feature 0: a Point without a 'row' property$",
        ),
        (
            collection(line_feature(ROW_A, {"row": "first"})),
            r"feature 0: row id 'first' is not a whole number$",
        ),
        (
            collection(line_feature(ROW_A, coords=[["a", "b"], ["c", "d"]])),
            r"feature 0: coordinates are not numbers$",
        ),
        (
            collection(a, line_feature(ROW_B, coords=[[1, 2, 3, 4], [5, 6, 7, 8]])),
            re.escape("feature 1: malformed coordinates (expected [lon, lat(, alt)])") + "$",
        ),
        (
            collection(line_feature(ROW_B, kind="MultiLineString", coords=[])),
            r"feature 0: malformed coordinates",
        ),
        (
            collection(a, crs={"type": "name", "properties": {"name": "EPSG:99999"}}),
            r"unknown CRS 'EPSG:99999'; use WGS84 \(RFC 7946\) or a code such as EPSG:25832$",
        ),
        (
            collection(a, crs={"type": "link", "properties": {"href": "x.prj"}}),
            r"unknown CRS \{.*\}: expected \{'type': 'name', \.\.\.\}$",
        ),
    ]  # fmt: skip
    for i, (text, message) in enumerate(cases):
        p = write(tmp_path, f"bad{i}.geojson", text)
        with raises_at(p, message):
            read_centrelines(p)


# -- checks on each row ----------------------------------------------------------------------


def row_of(lat, lon, row=5, source="s.csv"):
    return Centreline.from_points(row, lat, lon, source=source)


def test_check_needs_two_points():
    with pytest.raises(
        FieldMapError, match=r"^s\.csv: row 5: only one point; a row needs at least two$"
    ):
        check_centreline(row_of([59.66], [10.77]))


def test_check_finite_and_in_range():
    with pytest.raises(FieldMapError, match=r"^s\.csv: row 5, point 1: coordinate is not a finite"):
        check_centreline(row_of([59.66, math.nan, 59.67], [10.77] * 3))
    with pytest.raises(
        FieldMapError,
        match=r"^s\.csv: row 5, point 2: latitude -90\.5 is out of range \[-90, 90\]: "
        r"are latitude and longitude swapped\?$",
    ):
        check_centreline(row_of([-89.9, -89.95, -90.5], [10.77] * 3))
    with pytest.raises(
        FieldMapError, match=r"^s\.csv: row 5, point 0: longitude 181 is out of range$"
    ):
        check_centreline(row_of([59.66, 59.67], [181.0, 179.0]))
    check_centreline(row_of([89.99, 90.0], [-180.0, 180.0]))  # the limits themselves are fine


def test_check_duplicate_points():
    lat = [59.66, 59.66001, 59.66001 + 0.5 * MIN_STEP_M / 111_000, 59.66003]
    with pytest.raises(
        FieldMapError,
        match=r"^s\.csv: row 5: points 1 and 2 are at the same position \(duplicate point\); "
        "remove one$",
    ):
        check_centreline(row_of(lat, [10.77] * 4))


def bent_row(turn_deg, step=1.0, n_before=4, n_after=4):
    """A row north for n_before steps, then turned `turn_deg` to the right (clockwise)."""
    lon, lat = [10.77], [59.66]
    az = 0.0
    for i in range(n_before + n_after):
        if i == n_before:
            az += turn_deg
        lo, la, _ = GEOD.fwd(lon[-1], lat[-1], az, step)
        lon.append(lo)
        lat.append(la)
    return row_of(lat, lon)


@settings(max_examples=25, deadline=None)
@given(turn=st.floats(-MAX_TURN_DEG + 0.5, MAX_TURN_DEG - 0.5))
def test_bends_up_to_the_limit_pass(turn):
    check_centreline(bent_row(turn))


@settings(max_examples=25, deadline=None)
@given(turn=st.floats(MAX_TURN_DEG + 0.5, 179.0), sign=st.sampled_from([1, -1]))
def test_sharper_turns_are_points_out_of_order(turn, sign):
    with pytest.raises(
        FieldMapError,
        match=r"^s\.csv: row 5: points out of order: the row turns (\d+) deg at point 4; "
        "sort the points along the row, and give each row its own row id$",
    ) as err:
        check_centreline(bent_row(sign * turn))
    shown = int(re.search(r"turns (\d+) deg", str(err.value)).group(1))
    assert abs(shown - turn) <= 0.51


def test_short_steps_are_not_judged_for_turns():
    # A surveyor standing still: a step back shorter than MIN_TURN_STEP_M is jitter.
    row = bent_row(180.0, step=0.5 * MIN_TURN_STEP_M, n_before=1, n_after=1)
    check_centreline(row)
    lat = np.concatenate([bent_row(0.0).lat[:3], [bent_row(0.0).lat[1]]])  # back 2 m: not jitter
    with pytest.raises(FieldMapError, match="the row turns 180 deg at point 2"):
        check_centreline(row_of(lat, [10.77] * 4))


def test_read_centrelines_checks_every_row_and_names_it(tmp_path):
    good = csv_text([ROW_A])
    p = write(tmp_path, "one.csv", good + "59.7,10.8,90.0,4\n")
    with raises_at(p, "row 4: only one point; a row needs at least two$"):
        read_centrelines(p)
    p = write(
        tmp_path,
        "far.geojson",
        collection(line_feature(ROW_A, coords=[[10.77, 99.0], [10.77, 99.1]])),
    )
    with raises_at(p, r"row 3, point 0: latitude 99 is out of range"):
        read_centrelines(p)
