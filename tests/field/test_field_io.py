import json
import re

import numpy as np
import pytest
import shapely
from field_synth import (
    FRAME,
    arc_xy,
    centreline,
    make_dataset,
    straight_xy,
    write_csv,
    write_geojson_lines,
)
from pyproj import Transformer

from autolabel.dataset import FRAMES, Dataset
from autolabel.errors import FieldMapError
from autolabel.field.fieldmap import FieldMap, read_centrelines
from autolabel.field.io import (
    check_track,
    is_field_geojson,
    load_field,
    read_geojson,
    write_geojson,
)
from autolabel.field.plot import render_field
from autolabel.geo import LocalFrame
from autolabel.stages.fieldmap import read_track
from autolabel.stages.runtime import add_row_pose

SPACING = 1.25


def two_rows():
    return [
        centreline(1, straight_xy(0, SPACING, 12.0, 0.4)),
        centreline(2, arc_xy(20.0, 0.6, centre=(-10.0, 30.0))),
    ]


def same_rows(got, want, tol_m=1e-3):
    assert [c.row for c in got] == [c.row for c in want]
    for g, w in zip(got, want, strict=True):
        a = FRAME.to_local(g.lat, g.lon, g.alt)
        b = FRAME.to_local(w.lat, w.lon, w.alt)
        assert np.abs(a - b).max() < tol_m


def test_csv_round_trip_and_header_spellings(tmp_path):
    rows = two_rows()
    same_rows(read_centrelines(write_csv(tmp_path / "a.csv", rows)), rows)
    p = write_csv(tmp_path / "b.csv", rows, header="Latitude (deg), LONGITUDE ,Height [m],Row_ID")
    got = read_centrelines(p)
    same_rows(got, rows)
    assert got[0].has_alt
    assert got[0].source == str(p)


def test_csv_semicolons_decimal_commas_and_no_row_column(tmp_path):
    c = centreline(1, straight_xy(0, SPACING, 3.0, 0.0))
    text = "lat;lng\n" + "".join(
        f"{la:.9f};{lo:.9f}\n".replace(".", ",") for la, lo in zip(c.lat, c.lon, strict=True)
    )
    (tmp_path / "s.csv").write_text(text)
    (got,) = read_centrelines(tmp_path / "s.csv")
    assert got.row == 0
    assert not got.has_alt
    np.testing.assert_allclose(got.lat, c.lat, atol=1e-9)


def test_geojson_lines_multilines_and_points(tmp_path):
    rows = two_rows()
    same_rows(read_centrelines(write_geojson_lines(tmp_path / "l.geojson", rows)), rows)
    a, b = rows
    xyz = np.column_stack([a.lon, a.lat, a.alt])
    features = [
        {
            "type": "Feature",
            "properties": {"row": 1},
            "geometry": {
                "type": "MultiLineString",
                "coordinates": [xyz[:20].tolist(), xyz[20:].tolist()],
            },
        }
    ]
    features += [
        {
            "type": "Feature",
            "properties": {"ROW": "2"},
            "geometry": {"type": "Point", "coordinates": [lo, la, al]},
        }
        for la, lo, al in zip(b.lat, b.lon, b.alt, strict=True)
    ]
    (tmp_path / "m.geojson").write_text(
        json.dumps({"type": "FeatureCollection", "features": features})
    )
    same_rows(read_centrelines(tmp_path / "m.geojson"), rows)


def test_geojson_in_a_projected_crs(tmp_path):
    rows = two_rows()
    to_utm = Transformer.from_crs("EPSG:4979", "EPSG:25832", always_xy=True)
    coords = [np.column_stack(to_utm.transform(c.lon, c.lat, c.alt)) for c in rows]
    p = write_geojson_lines(
        tmp_path / "utm.geojson", rows, crs="urn:ogc:def:crs:EPSG::25832", coords=coords
    )
    same_rows(read_centrelines(p), rows)


BAD = [
    ("empty.csv", "", r"empty file: no survey points"),
    ("header.csv", "lat,lon,row\n", r"empty file: a header but no survey points"),
    (
        "one.csv",
        "lat,lon,row\n59.66,10.77,4\n59.67,10.77,5\n59.6701,10.77,5\n",
        r"row 4: only one point",
    ),
    (
        "dup.csv",
        "lat,lon,row\n59.66,10.77,1\n59.66001,10.77,1\n59.66001,10.77,1\n",
        r"row 1: points 1 and 2 are at the same position \(duplicate point\)",
    ),
    (
        "order.csv",
        "lat,lon,row\n59.66,10.77,1\n59.66002,10.77,1\n59.66001,10.77,1\n59.66003,10.77,1\n",
        r"row 1: points out of order: the row turns 180 deg at point 1; sort the points",
    ),
    (
        "swap.csv",
        "lat,lon\n110.77,59.66\n110.77001,59.66\n",
        r"row 0, point 0: latitude 110\.77 is out of range \[-90, 90\]: are latitude "
        r"and longitude swapped\?",
    ),
    ("cols.csv", "x,y\n1,2\n", r"line 1: no latitude column in the header"),
    ("nan.csv", "lat,lon\n59.66,ten\n", r"line 2: not a number in"),
    (
        "id.csv",
        "lat,lon,row\n59.66,10.77,A\n",
        r"line 2: row id 'A' is not a whole number",
    ),
    (
        "empty.geojson",
        '{"type": "FeatureCollection", "features": []}',
        r"empty file: no LineString",
    ),
    (
        "crs.geojson",
        '{"type": "FeatureCollection", "features": [], '
        '"crs": {"type": "name", "properties": {"name": "EPSG:99999"}}}',
        r"unknown CRS 'EPSG:99999'; use WGS84",
    ),
    ("bad.geojson", "{not json", r"not valid JSON"),
]


@pytest.mark.parametrize(("name", "text", "message"), BAD, ids=[b[0] for b in BAD])
def test_bad_survey_files(tmp_path, name, text, message):
    (tmp_path / name).write_text(text)
    with pytest.raises(FieldMapError, match="^" + re.escape(str(tmp_path / name)) + ": " + message):
        read_centrelines(tmp_path / name)


def test_missing_survey_file(tmp_path):
    with pytest.raises(FieldMapError, match=r"nope\.csv: survey file not found"):
        read_centrelines(tmp_path / "nope.csv")


def test_field_geojson_round_trip(tmp_path):
    rows = two_rows()
    fmap = FieldMap.build(rows, FRAME, lane_spacing=SPACING, crop_width=0.5, rows_each_side=2)
    path = tmp_path / "field.geojson"
    write_geojson(fmap, path)
    assert is_field_geojson(path)
    data = json.loads(path.read_text())
    assert data["autolabel"]["lane_spacing_m"] == SPACING
    assert data["autolabel"]["local_frame"] == FRAME.to_dict()
    kinds = [f["properties"]["kind"] for f in data["features"]]
    assert kinds.count("crop") == len(fmap.rows)
    assert kinds.count("lane") == sum(g.label == 2 for g in fmap.regions)
    # Polygons in the file, back in the local frame, are the map's within 1 mm.
    polys = [f for f in data["features"] if f["geometry"]["type"] in ("Polygon", "MultiPolygon")]
    for feat, region in zip(polys, fmap.regions, strict=True):
        assert feat["properties"]["label"] == region.label
        assert tuple(feat["properties"]["rows"]) == region.rows
        geom = shapely.geometry.shape(feat["geometry"])
        back = shapely.transform(
            geom, lambda lonlat: FRAME.to_local(lonlat[:, 1], lonlat[:, 0], 0.0)[:, :2]
        )
        assert shapely.hausdorff_distance(back, region.polygon) < 1e-3
        assert shapely.is_ccw(shapely.get_exterior_ring(shapely.get_parts(geom)[0]))
    again = read_geojson(path)
    same_rows(again.centrelines, rows, tol_m=1e-6)
    assert again.geometry() == fmap.geometry()
    assert again.frame == FRAME
    for a, b in zip(again.regions, fmap.regions, strict=True):
        assert a.rows == b.rows
        assert shapely.hausdorff_distance(a.polygon, b.polygon) < 1e-3
    # Reading the field file as a survey gives back the surveyed centrelines only.
    same_rows(read_centrelines(path), rows, tol_m=1e-6)


def test_load_field_takes_either_file(tmp_path):
    rows = two_rows()
    csv = write_csv(tmp_path / "rows.csv", rows)
    other = LocalFrame.enu(59.6601, 10.7702, 90.0)
    from_csv = load_field(csv, other, lane_spacing=SPACING, crop_fraction=0.4)
    assert from_csv.frame == other
    assert from_csv.crop_width == pytest.approx(0.5)
    write_geojson(from_csv, tmp_path / "f.geojson")
    from_field = load_field(tmp_path / "f.geojson")
    assert from_field.frame == other
    assert from_field.crop_width == pytest.approx(0.5)
    moved = load_field(tmp_path / "f.geojson", FRAME, rows_each_side=0)
    assert moved.frame == FRAME
    assert len(moved.rows) == 2
    assert moved.lane_spacing == SPACING
    with pytest.raises(FieldMapError, match=r"rows\.csv: not an autolabel field map GeoJSON"):
        read_geojson(csv)


def test_check_track(tmp_path):
    rows = [centreline(1, straight_xy(0, SPACING, 20.0, 0.0))]
    fmap = FieldMap.build(rows, FRAME)
    check_track(fmap, np.array([5.0, np.nan]), np.array([-1.0, 0.0]))
    with pytest.raises(
        FieldMapError, match=r"^rows\.csv: the rows are 20\.0 km from the track: is this"
    ):
        check_track(fmap, np.array([5.0]), np.array([20_000.0]))
    swapped = [centreline(1, straight_xy(0, SPACING, 20.0, 0.0))]
    c = swapped[0]
    swapped = [type(c).from_points(1, c.lon, c.lat, c.alt, source="swap.csv")]
    far = FieldMap.build(swapped, FRAME)
    with pytest.raises(
        FieldMapError, match=r"^swap\.csv: the rows are .* km from the track, but would fit"
    ):
        check_track(far, np.array([5.0]), np.array([-1.0]))


def test_add_row_pose_columns(tmp_path):
    fmap = FieldMap.build(
        [centreline(5, straight_xy(0, SPACING, 20.0, 0.0))], FRAME, crop_width=0.5
    )
    x = np.array([6.0, 8.0, np.nan, 10.0, 40.0])
    y = np.array([-2.1, -1.7, 0.0, -2.0, -2.0])
    yaw = np.array([10.0, 180.0, 0.0, np.nan, 0.0])
    root = make_dataset(tmp_path / "ds", x, y, yaw)
    counts = add_row_pose(root, fmap)
    assert counts == {"frames": 5, "posed": 4, "on_row": 3}
    table = Dataset(root).read(FRAMES)
    assert table.column("frame_id").to_pylist() == [0, 1, 2, 3, 4]
    assert table.column("row").to_pylist() == [5, 5, None, 5, 5]
    lat = table.column("lateral_offset_m").to_pylist()
    assert lat[0] == pytest.approx(-0.1, abs=1e-6)
    assert lat[1] == pytest.approx(-0.3, abs=1e-6)  # driving west, 0.3 m north is its right
    assert lat[2] is None
    head = table.column("heading_error_deg").to_pylist()
    assert head[0] == pytest.approx(10.0, abs=1e-4)
    assert head[1] == pytest.approx(0.0, abs=1e-4)
    assert head[2] is None
    assert head[3] is None
    assert table.column("on_row").to_pylist() == [True, True, None, True, False]
    assert table.column("along_row_m").to_pylist()[4] == pytest.approx(37.0, abs=1e-6)
    # Running again replaces the columns instead of adding more.
    add_row_pose(root, fmap)
    assert Dataset(root).read(FRAMES).column_names.count("row") == 1


def serpentine(spacing=2.5, length=30.0, rows=3, noise=0.01, seed=0):
    """Drive rows 0, 1, 2 (spacing apart) up and down, with semicircular headland turns."""
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(rows):
        t = np.arange(0.0, length, 0.05)
        y = np.full_like(t, k * spacing)
        x = t if k % 2 == 0 else length - t
        parts.append(np.column_stack([x, y]))
        if k < rows - 1:
            phi = np.linspace(0, np.pi, 80)[1:-1]
            r = spacing / 2
            cx = length if k % 2 == 0 else 0.0
            sign = 1 if k % 2 == 0 else -1
            parts.append(
                np.column_stack([cx + sign * r * np.sin(phi), k * spacing + r - r * np.cos(phi)])
            )
    xy = np.concatenate(parts)
    return xy + rng.normal(0, noise, xy.shape)


def test_from_track(tmp_path):
    xy = serpentine()
    yaw = np.degrees(np.arctan2(*np.gradient(xy, axis=0).T[::-1]))
    root = make_dataset(tmp_path / "ds", xy[:, 0], xy[:, 1], yaw)
    fmap = FieldMap.from_track(
        *read_track(root), lane_spacing=2.5, crop_width=1.0, where=f"{root} (track)"
    )
    surveyed = [r for r in fmap.rows if r.surveyed]
    assert [r.id for r in surveyed] == [1, 2, 3]
    for k, r in enumerate(surveyed):
        assert np.abs(r.line[:, 1] - k * 2.5).max() < 0.02
        assert shapely.LineString(r.line).length == pytest.approx(30.0, abs=3.0)
    # Row 2 was driven west.
    assert surveyed[1].line[0, 0] > surveyed[1].line[-1, 0]
    assert fmap.centrelines[0].source.endswith("(track)")
    pose = fmap.row_pose(xy[:, 0], xy[:, 1], np.radians(yaw))
    on = pose.on_row
    assert 0.75 < on.mean() < 0.95
    assert np.abs(pose.lateral_offset[on]).max() < 0.06


def test_from_track_needs_straight_driving(tmp_path):
    phi = np.linspace(0, 2 * np.pi, 400)
    root = make_dataset(tmp_path / "ds", 3 * np.cos(phi), 3 * np.sin(phi), np.degrees(phi) + 90)
    with pytest.raises(
        FieldMapError, match=r"ds \(track\): no straight stretch of 5 m or more; give a survey"
    ):
        FieldMap.from_track(*read_track(root), where=f"{root} (track)")


def test_plot(tmp_path):
    fmap = FieldMap.build(two_rows(), FRAME)
    track = [np.column_stack([np.linspace(0, 12, 50), np.linspace(-2, 3, 50)])]
    image = render_field(fmap, track, size=400)
    assert image.shape[2] == 3
    assert max(image.shape[:2]) <= 400
    colours = {tuple(c) for c in image.reshape(-1, 3)[::7]}
    assert (60, 160, 60) in colours  # crop
    assert (120, 170, 210) in colours  # lane


def test_standing_still_is_not_out_of_order(tmp_path):
    # A surveyor pausing mid-row logs a cluster of jittering points: accepted.
    rng = np.random.default_rng(3)
    xy = straight_xy(0, SPACING, 10.0, 0.2)
    pause = xy[20] + rng.normal(0, 0.01, (15, 2))
    c = centreline(1, np.concatenate([xy[:20], pause, xy[21:]]))
    (got,) = read_centrelines(write_csv(tmp_path / "pause.csv", [c]))
    assert len(got) == len(c)


def test_two_rows_without_row_ids_are_out_of_order(tmp_path):
    # A serpentine survey saved without its row column: one "row" that turns 90 deg twice.
    up = straight_xy(0, SPACING, 10.0, 0.0)
    down = straight_xy(1, SPACING, 10.0, 0.0)[::-1]
    c = centreline(0, np.concatenate([up, down]))
    with pytest.raises(
        FieldMapError, match=r"row 0: points out of order: the row turns 90 deg at point 40"
    ):
        read_centrelines(write_csv(tmp_path / "serp.csv", [c]))
