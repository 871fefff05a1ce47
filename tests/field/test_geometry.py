"""Field-map geometry: crop polygons, generated neighbour rows, lanes, and the geometry options.

Widths are measured with shapely on the polygons themselves (area over length, and the
length of a cut across the row), against the spacing and width that were asked for.
"""

import math

import numpy as np
import pytest
import shapely
from field_synth import arc_xy, centreline, straight_xy
from hypothesis import given, settings
from hypothesis import strategies as st

from autolabel.errors import FieldMapError
from autolabel.field.geometry import (
    DEFAULT_CROP_FRACTION,
    Geometry,
    Row,
    check_crossing,
    crop_polygon,
    crop_width_of,
    generate_rows,
    lane_polygons,
)
from autolabel.field.ground import LANE
from autolabel.rig import FieldDefaults, parse_field

SPACING, WIDTH = 1.25, 0.6


def row(rid, xy, surveyed=True):
    return Row(rid, np.asarray(xy, dtype=np.float64), surveyed, rid, 0)


def cut_width(poly, at, direction):
    """Length of `poly` along the line through `at` perpendicular to `direction`."""
    u = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    n = np.array([-u[1], u[0]])
    across = shapely.LineString([np.asarray(at) - 50 * n, np.asarray(at) + 50 * n])
    return shapely.intersection(poly, across).length


def side_of(line_xy, point):
    """+1 when `point` is left of the first segment of `line_xy` (counter-clockwise), -1 right."""
    a, b = np.asarray(line_xy[0]), np.asarray(line_xy[1])
    d, p = b - a, np.asarray(point) - a
    return int(np.sign(d[0] * p[1] - d[1] * p[0]))


# -- crop width ------------------------------------------------------------------------------


def test_default_crop_fraction_is_the_papers():
    assert DEFAULT_CROP_FRACTION == 0.49
    assert crop_width_of("f", 1.25, None, None) == pytest.approx(0.49 * 1.25)
    assert crop_width_of("f", 2.0, None, None) == pytest.approx(0.98)


def test_crop_width_from_a_width_or_a_fraction():
    assert crop_width_of("f", 1.25, 0.5, None) == 0.5
    assert crop_width_of("f", 1.25, None, 0.3) == pytest.approx(0.375)
    assert isinstance(crop_width_of("f", 2, 1, None), float)


@pytest.mark.parametrize(
    ("spacing", "width", "fraction", "message"),
    [
        (0.0, None, None, r"lane spacing must be > 0 m, got 0\.0$"),
        (-1.25, 0.5, None, r"lane spacing must be > 0 m, got -1\.25$"),
        (math.nan, None, None, r"lane spacing must be > 0 m, got nan$"),
        (1.25, 0.5, 0.4, r"give a crop width or a crop fraction, not both$"),
        (1.25, None, 0.0, r"crop fraction must be in \(0, 1\), got 0\.0$"),
        (1.25, None, 1.0, r"crop fraction must be in \(0, 1\), got 1\.0$"),
        (1.25, None, -0.2, r"crop fraction must be in \(0, 1\), got -0\.2$"),
        (
            1.25,
            1.25,
            None,
            r"crop width 1\.25 m must be > 0 and smaller than the lane spacing 1\.25 m$",
        ),
        (1.25, 2.0, None, r"crop width 2 m must be > 0 and smaller than the lane spacing 1\.25 m$"),
        (1.25, 0.0, None, r"crop width 0 m must be > 0"),
        (1.25, math.nan, None, r"crop width nan m must be > 0"),
    ],
)
def test_bad_crop_geometry_names_the_source(spacing, width, fraction, message):
    with pytest.raises(FieldMapError, match=r"^rows\.csv: " + message):
        crop_width_of("rows.csv", spacing, width, fraction)


# -- crop polygons ---------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    yaw=st.floats(-math.pi, math.pi),
    length=st.floats(1.0, 50.0),
    width=st.floats(0.05, 1.5),
)
def test_straight_crop_is_a_rectangle_of_the_crop_width(yaw, length, width):
    u = np.array([math.cos(yaw), math.sin(yaw)])
    start = np.array([3.0, -2.0])
    poly = crop_polygon(np.array([start, start + length * u]), width)
    assert poly.is_valid
    assert poly.area == pytest.approx(width * length, rel=1e-9)
    assert cut_width(poly, start + 0.5 * length * u, u) == pytest.approx(width, rel=1e-9)
    # Flat ends: nothing of the crop lies beyond the ends of its centreline.
    along = (shapely.get_coordinates(poly) - start) @ u
    assert along.min() == pytest.approx(0.0, abs=1e-9)
    assert along.max() == pytest.approx(length, abs=1e-9)


@settings(max_examples=30, deadline=None)
@given(turn=st.floats(-100.0, 100.0), width=st.floats(0.1, 1.0))
def test_bent_crop_keeps_its_width_and_has_width_times_length(turn, width):
    """Mitred joins: no notch inside or bevel outside, so area = width x centreline length."""
    t = math.radians(turn)
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0 + 8.0 * math.cos(t), 8.0 * math.sin(t)]])
    poly = crop_polygon(line, width)
    assert poly.is_valid
    assert poly.geom_type == "Polygon"
    assert poly.area == pytest.approx(width * 18.0, rel=1e-7)  # GEOS rounding at tiny turns
    assert cut_width(poly, [5.0, 0.0], [1.0, 0.0]) == pytest.approx(width, rel=1e-9)
    mid2 = (line[1] + line[2]) / 2
    assert cut_width(poly, mid2, line[2] - line[1]) == pytest.approx(
        width, rel=1e-7
    )  # GEOS rounding at tiny turns


def test_curved_crop_follows_the_arc():
    xy = arc_xy(12.0, 2.0)
    poly = crop_polygon(xy, WIDTH)
    length = shapely.LineString(xy).length
    assert poly.area == pytest.approx(WIDTH * length, rel=1e-9)
    # Every point of the crop is within half a width (mitre corners a hair more) of the line.
    d = shapely.distance(shapely.points(shapely.get_coordinates(poly)), shapely.LineString(xy))
    assert d.max() == pytest.approx(WIDTH / 2, rel=1e-3)


# -- crossing and overlapping rows -----------------------------------------------------------


def rows_and_centrelines(*xys, ids=None):
    ids = ids or list(range(1, len(xys) + 1))
    return (
        [centreline(i, xy, source="rows.csv") for i, xy in zip(ids, xys, strict=True)],
        [row(i, xy) for i, xy in zip(ids, xys, strict=True)],
    )


def test_parallel_rows_pass():
    cls, rows = rows_and_centrelines(*(straight_xy(k, SPACING, 20.0, 0.3) for k in range(3)))
    check_crossing(cls, rows, WIDTH)


def test_a_row_crossing_itself():
    loop = [[0, 0], [10, 0], [10, 5], [5, -5]]
    cls, rows = rows_and_centrelines(straight_xy(0, SPACING, 5.0, 0.0, start=(0, 20)), loop)
    with pytest.raises(
        FieldMapError, match=r"^rows\.csv: row 2: the row crosses itself; check the point order$"
    ):
        check_crossing(cls, rows, WIDTH)


def test_rows_crossing_each_other_name_the_point():
    a = [[0.0, 0.0], [10.0, 10.0]]
    b = [[0.0, 6.0], [10.0, 2.0]]  # crosses y = x at x = 30/7
    cls, rows = rows_and_centrelines(a, b, ids=[4, 9])
    x = 30 / 7
    with pytest.raises(
        FieldMapError,
        match=rf"^rows\.csv: row 4: crosses row 9 at local \({x:.2f}, {x:.2f}\) m; "
        "check the row ids$",
    ):
        check_crossing(cls, rows, WIDTH)


def test_rows_closer_than_the_crop_width():
    cls, rows = rows_and_centrelines(
        straight_xy(0, 0.35, 10.0, 1.0), straight_xy(1, 0.35, 10.0, 1.0), ids=[1, 2]
    )
    with pytest.raises(
        FieldMapError,
        match=r"^rows\.csv: row 1: only 0\.35 m from row 2, closer than the crop width 0\.6 m; "
        "check the row ids, the lane spacing and the crop width$",
    ):
        check_crossing(cls, rows, WIDTH)
    cls, rows = rows_and_centrelines(
        straight_xy(0, 0.65, 10.0, 1.0), straight_xy(1, 0.65, 10.0, 1.0), ids=[1, 2]
    )
    check_crossing(cls, rows, WIDTH)  # 0.65 m apart: the crops do not touch


# -- generated rows --------------------------------------------------------------------------


@pytest.mark.parametrize("yaw", [0.0, 0.5, -2.0])
def test_generated_rows_sit_whole_spacings_to_each_side(yaw):
    surveyed = [row(7, straight_xy(0, SPACING, 20.0, yaw))]
    gen = generate_rows(surveyed, SPACING, 2)
    assert [(r.id, r.parent, r.offset, r.surveyed) for r in gen] == [
        (8, 7, 1, False), (9, 7, -1, False), (10, 7, 2, False), (11, 7, -2, False),
    ]  # fmt: skip
    base = shapely.LineString(surveyed[0].line)
    for r in gen:
        g = shapely.LineString(r.line)
        assert g.hausdorff_distance(base) == pytest.approx(abs(r.offset) * SPACING, abs=1e-9)
        assert g.length == pytest.approx(20.0, abs=1e-9)
        assert side_of(surveyed[0].line, r.line[0]) == np.sign(r.offset)  # + is to the left
        d = r.line[-1] - r.line[0]
        assert d @ (surveyed[0].line[-1] - surveyed[0].line[0]) > 0  # same direction of travel


def test_a_surveyed_neighbour_takes_the_place_of_a_generated_row():
    a = row(1, straight_xy(0, SPACING, 20.0, 0.0))
    b = row(2, straight_xy(1, SPACING, 20.0, 0.0))  # one spacing to the left of a
    gen = generate_rows([a, b], SPACING, 1)
    assert [(r.parent, r.offset) for r in gen] == [(1, -1), (2, 1)]
    assert [r.id for r in gen] == [3, 4]


def test_a_short_neighbour_leaves_the_rest_to_a_generated_row():
    a = row(1, straight_xy(0, SPACING, 20.0, 0.0, start=(0.0, 0.0)))
    b = row(5, straight_xy(1, SPACING, 8.0, 0.0, start=(0.0, 0.0)))  # beside a's first 8 m
    gen = generate_rows([a, b], SPACING, 1)
    left_of_a = [r for r in gen if r.parent == 1 and r.offset == 1]
    assert len(left_of_a) == 1
    piece = shapely.LineString(left_of_a[0].line)
    assert piece.length == pytest.approx(12.0, abs=1e-6)  # flat zones: it starts where b ends
    assert left_of_a[0].line[:, 0].min() == pytest.approx(8.0, abs=1e-6)
    np.testing.assert_allclose(left_of_a[0].line[:, 1], SPACING, atol=1e-9)


def test_generated_pieces_shorter_than_half_a_metre_are_dropped():
    a = row(1, straight_xy(0, SPACING, 20.0, 0.0, start=(0.0, 0.0)))
    b = row(2, straight_xy(1, SPACING, 19.7, 0.0, start=(0.0, 0.0)))  # 0.3 m short of a's end
    gen = generate_rows([a, b], SPACING, 1)
    assert [(r.parent, r.offset) for r in gen] == [(1, -1), (2, 1)]


def test_generated_rows_of_an_arc_are_concentric():
    radius, angle = 20.0, 0.8
    a = row(1, arc_xy(radius, angle, centre=(0.0, 0.0)))  # counter-clockwise: left is inwards
    gen = generate_rows([a], SPACING, 1)
    for r in gen:
        d = np.hypot(r.line[:, 0], r.line[:, 1])
        np.testing.assert_allclose(d, radius - r.offset * SPACING, atol=2e-3)


# -- lanes -----------------------------------------------------------------------------------


def lanes_of(rows, spacing=SPACING, width=WIDTH):
    crops = {r.id: crop_polygon(r.line, width) for r in rows}
    return crops, *lane_polygons(rows, crops, spacing)


@pytest.mark.parametrize("yaw", [0.0, 1.1])
def test_lane_between_parallel_rows_is_spacing_minus_crop_wide(yaw):
    rows = [row(i + 1, straight_xy(i, SPACING, 15.0, yaw)) for i in range(3)]
    crops, lanes, neighbours = lanes_of(rows)
    assert [(g.label, g.rows) for g in lanes] == [(LANE, (1, 2)), (LANE, (2, 3))]
    assert neighbours == {1: {2}, 2: {1, 3}, 3: {2}}
    u = np.array([math.cos(yaw), math.sin(yaw)])
    for g in lanes:
        assert g.polygon.is_valid
        assert g.row == g.rows[0]
        assert g.polygon.area == pytest.approx((SPACING - WIDTH) * 15.0, rel=1e-6)
        mid = shapely.LineString(rows[g.rows[0] - 1].line).interpolate(7.5)
        centre = np.array(mid.coords[0]) + 0.5 * SPACING * np.array([-u[1], u[0]])
        assert cut_width(g.polygon, centre, u) == pytest.approx(SPACING - WIDTH, abs=1e-5)
        for c in crops.values():
            assert g.polygon.intersection(c).area < 1e-9  # lanes never cover a crop


def test_lane_widths_for_any_spacing_and_width():
    for spacing, width in ((0.75, 0.3), (2.0, 0.2), (1.0, 0.9)):
        rows = [row(i + 1, straight_xy(i, spacing, 10.0, 0.2)) for i in range(2)]
        _, (lane,), _ = lanes_of(rows, spacing, width)
        assert lane.polygon.area == pytest.approx((spacing - width) * 10.0, rel=1e-6)


def test_lane_ends_where_either_row_ends():
    a = row(1, straight_xy(0, SPACING, 20.0, 0.0, start=(0.0, 0.0)))
    b = row(2, straight_xy(1, SPACING, 20.0, 0.0, start=(8.0, 0.0)))  # overlaps a over 12 m
    _, (lane,), _ = lanes_of([a, b])
    assert lane.polygon.area == pytest.approx((SPACING - WIDTH) * 12.0, rel=1e-6)
    x = shapely.get_coordinates(lane.polygon)[:, 0]
    assert (x.min(), x.max()) == pytest.approx((8.0, 20.0), abs=1e-6)


def test_rows_too_far_apart_or_barely_beside_have_no_lane():
    far = [row(1, straight_xy(0, SPACING, 10.0, 0.0)), row(2, straight_xy(2, SPACING, 10.0, 0.0))]
    _, lanes, neighbours = lanes_of(far)  # two spacings: beyond the 1.5-spacing band
    assert lanes == []
    assert neighbours == {1: frozenset(), 2: frozenset()}
    a = row(1, straight_xy(0, SPACING, 10.0, 0.0, start=(0.0, 0.0)))
    b = row(2, straight_xy(1, SPACING, 10.0, 0.0, start=(9.7, 0.0)))  # beside a for 0.3 m
    _, lanes, _ = lanes_of([a, b])
    assert lanes == []


def test_lane_between_concentric_arcs():
    radius, angle = 15.0, 1.0
    a = row(1, arc_xy(radius, angle, centre=(0.0, 0.0)))
    b = row(2, arc_xy(radius + SPACING, angle, centre=(0.0, 0.0)))
    _, (lane,), _ = lanes_of([a, b])
    # An annulus sector between radius + w/2 and radius + spacing - w/2.
    r0, r1 = radius + WIDTH / 2, radius + SPACING - WIDTH / 2
    assert lane.polygon.area == pytest.approx(0.5 * angle * (r1**2 - r0**2), rel=2e-3)


# -- geometry options ------------------------------------------------------------------------


def test_geometry_given_lists_only_what_was_given():
    assert Geometry().given() == {}
    g = Geometry(lane_spacing=0.75, rows_each_side=0)
    assert g.given() == {"lane_spacing": 0.75, "rows_each_side": 0}


def test_geometry_defaults_without_a_rig():
    assert Geometry().resolved(None) == {
        "lane_spacing": 1.25,
        "rows_each_side": 1,
        "crop_fraction": DEFAULT_CROP_FRACTION,
    }


def test_geometry_takes_the_rig_for_what_is_not_given():
    rig = FieldDefaults(lane_spacing=2.0, crop_width=0.8, rows_each_side=3)
    assert Geometry().resolved(rig) == {"lane_spacing": 2.0, "rows_each_side": 3, "crop_width": 0.8}
    assert Geometry(lane_spacing=1.5, rows_each_side=0).resolved(rig) == {
        "lane_spacing": 1.5,
        "rows_each_side": 0,  # 0 is a value, not "not given"
        "crop_width": 0.8,
    }
    assert Geometry(crop_fraction=0.3).resolved(rig) == {
        "lane_spacing": 2.0,
        "rows_each_side": 3,
        "crop_fraction": 0.3,
    }
    assert Geometry(crop_width=0.5).resolved(None) == {
        "lane_spacing": 1.25,
        "rows_each_side": 1,
        "crop_width": 0.5,
    }


def _width(resolved):
    return crop_width_of(
        "x", resolved["lane_spacing"], resolved.get("crop_width"), resolved.get("crop_fraction")
    )


def test_resolved_geometry_gives_a_crop_width():
    assert _width(Geometry(lane_spacing=2.0).resolved(None)) == pytest.approx(0.98)
    rig = parse_field({"field": {"lane_spacing_m": 0.75, "crop_width_m": 0.3}})
    assert _width(Geometry().resolved(rig)) == pytest.approx(0.3)


def test_a_rig_without_a_crop_width_keeps_the_default_fraction_of_a_given_spacing():
    rig = parse_field({"field": {}})  # a rig whose [field] table says nothing of the crops
    assert _width(Geometry(lane_spacing=0.5).resolved(rig)) == pytest.approx(0.49 * 0.5)
    assert _width(Geometry().resolved(rig)) == pytest.approx(0.49 * 1.25)
    given = parse_field({"field": {"crop_width_m": 0.3}})  # a width the rig gives is kept
    assert _width(Geometry(lane_spacing=0.5).resolved(given)) == pytest.approx(0.3)
