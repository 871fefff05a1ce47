import numpy as np
import pytest
import shapely
from field_synth import FRAME, arc_xy, centreline, straight_xy

from autolabel.errors import FieldMapError
from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import CROP, LANE

SPACING, WIDTH = 1.25, 0.6


def regions(fmap, label):
    return {g.rows: g.polygon for g in fmap.regions if g.label == label}


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_straight_row_polygons(yaw):
    fmap = FieldMap.build(
        [centreline(7, straight_xy(0, SPACING, 30.0, yaw))],
        FRAME,
        lane_spacing=SPACING,
        crop_width=WIDTH,
        rows_each_side=2,
    )
    assert [r.offset for r in fmap.rows] == [0, 1, -1, 2, -2]
    assert [r.surveyed for r in fmap.rows] == [True] + [False] * 4
    crops, lanes = regions(fmap, CROP), regions(fmap, LANE)
    assert len(crops) == 5
    assert len(lanes) == 4
    for poly in crops.values():
        assert poly.is_valid
        assert poly.area == pytest.approx(WIDTH * 30.0, rel=5e-3)
    for poly in lanes.values():
        assert poly.is_valid
        assert poly.area == pytest.approx((SPACING - WIDTH) * 30.0, rel=5e-3)
    # Crops and lanes tile the 5-row strip without overlaps.
    union = shapely.union_all(list(crops.values()) + list(lanes.values()))
    total = sum(p.area for p in crops.values()) + sum(p.area for p in lanes.values())
    assert union.area == pytest.approx(total, rel=1e-6)
    assert union.area == pytest.approx((4 * SPACING + WIDTH) * 30.0, rel=1e-6)
    # Generated rows sit whole lane spacings to the left (+) or right (-) of the surveyed one.
    surveyed = shapely.LineString(fmap.row(7).line)
    for r in fmap.rows[1:]:
        mid = shapely.LineString(r.line).interpolate(0.5, normalized=True)
        assert surveyed.distance(mid) == pytest.approx(abs(r.offset) * SPACING, abs=1e-6)
    assert fmap.neighbours[7] == {r.id for r in fmap.rows if abs(r.offset) == 1}


@pytest.mark.parametrize("radius", [12.0, 40.0])
def test_arc_row_polygons(radius):
    angle = 25.0 / radius
    fmap = FieldMap.build(
        [centreline(1, arc_xy(radius, angle))], FRAME, lane_spacing=SPACING, crop_width=WIDTH
    )
    crops, lanes = regions(fmap, CROP), regions(fmap, LANE)
    by_offset = {r.offset: r.id for r in fmap.rows}
    for offset, row in by_offset.items():
        # Offset +1 is to the left of a counter-clockwise arc: towards the centre.
        r = radius - offset * SPACING
        poly = crops[(row,)]
        assert poly.is_valid
        assert poly.geom_type == "Polygon"
        assert shapely.get_num_interior_rings(poly) == 0
        assert poly.area == pytest.approx(WIDTH * r * angle, rel=5e-3)
        # A chain of rectangles: everything within half the crop width of the arc.
        ring = shapely.get_coordinates(poly.exterior) - np.array([5.0, 40.0])
        dist = np.hypot(ring[:, 0], ring[:, 1])
        assert np.all(np.abs(dist - r) <= WIDTH / 2 + 1e-3)
    for pair, poly in lanes.items():
        offsets = sorted(fmap.row(i).offset for i in pair)
        r_mid = radius - (offsets[0] + 0.5) * SPACING
        assert offsets[1] - offsets[0] == 1
        assert poly.area == pytest.approx((SPACING - WIDTH) * r_mid * angle, rel=5e-3)
    union = shapely.union_all(list(crops.values()) + list(lanes.values()))
    assert union.area == pytest.approx(sum(g.polygon.area for g in fmap.regions), rel=1e-6)


def test_surveyed_neighbours_replace_generated_rows():
    # Rows 1 and 2 surveyed one lane apart (opposite directions, as a walked survey runs),
    # row 3 two lanes further: generated rows fill only the gaps and the outsides.
    xy = [straight_xy(k, SPACING, 20.0, 0.3) for k in (0, 1, 3)]
    xy[1] = xy[1][::-1]
    fmap = FieldMap.build(
        [centreline(i, a) for i, a in zip((1, 2, 3), xy, strict=True)],
        FRAME,
        lane_spacing=SPACING,
        crop_width=WIDTH,
    )
    generated = [r for r in fmap.rows if not r.surveyed]
    lateral = sorted(
        round(shapely.LineString(xy[0]).distance(shapely.Point(r.line[len(r.line) // 2])), 3)
        for r in generated
    )
    assert lateral == [1.25, 2.5, 5.0]  # right of row 1, between 2 and 3, left of 3
    lanes = regions(fmap, LANE)
    assert len(lanes) == 5
    for poly in lanes.values():
        assert poly.area == pytest.approx((SPACING - WIDTH) * 20.0, rel=5e-3)
    assert (1, 2) in lanes


def test_short_neighbour_leaves_the_rest_to_a_generated_row():
    long_row = straight_xy(0, SPACING, 30.0, 0.0)
    short_row = straight_xy(1, SPACING, 30.0, 0.0)[:61]  # the first 15 m
    fmap = FieldMap.build(
        [centreline(1, long_row), centreline(2, short_row)],
        FRAME,
        lane_spacing=SPACING,
        crop_width=WIDTH,
    )
    # Left of row 1 beyond row 2's end: a generated piece of about 15 m.
    pieces = [r for r in fmap.rows if not r.surveyed and r.parent == 1 and r.offset == 1]
    assert len(pieces) == 1
    assert shapely.LineString(pieces[0].line).length == pytest.approx(15.0, abs=0.7)
    crops = regions(fmap, CROP)
    # Row 2 and the piece cover the length of row 1's left neighbour, without overlapping.
    both = [crops[(2,)], crops[(pieces[0].id,)]]
    assert shapely.intersection(*both).area < 1e-3
    assert shapely.union_all(both).area == pytest.approx(WIDTH * 30.0, rel=0.03)
    lanes = regions(fmap, LANE)
    right = [r.id for r in fmap.rows if r.parent == 1 and r.offset == -1]
    assert {k for k in lanes if 1 in k} == {(1, 2), (1, pieces[0].id), (1, right[0])}
    left_lanes = lanes[(1, 2)].area + lanes[(1, pieces[0].id)].area
    assert left_lanes == pytest.approx((SPACING - WIDTH) * 30.0, rel=0.03)


def test_crossing_rows():
    a = straight_xy(0, SPACING, 20.0, 0.0)
    b = straight_xy(0, SPACING, 20.0, 0.5, start=(8.0, -4.0))
    with pytest.raises(FieldMapError, match=r"^rows\.csv: row 1: crosses row 2 at local \("):
        FieldMap.build([centreline(1, a), centreline(2, b)], FRAME)


def test_rows_closer_than_the_crop_width():
    a = straight_xy(0, SPACING, 20.0, 0.0)
    with pytest.raises(
        FieldMapError, match=r"row 1: only 0\.30 m from row 2, closer than the crop"
    ):
        FieldMap.build(
            [centreline(1, a), centreline(2, a + np.array([0.0, 0.3]))], FRAME, crop_width=0.5
        )


def test_duplicate_row_ids():
    a = straight_xy(0, SPACING, 20.0, 0.0)
    with pytest.raises(FieldMapError, match=r"row 4: the id is used by more than one row"):
        FieldMap.build([centreline(4, a), centreline(4, a + np.array([0.0, 2.5]))], FRAME)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"crop_width": 1.25}, r"crop width 1\.25 m must be > 0 and smaller than the lane spacing"),
        (
            {"crop_width": 2.0},
            r"crop width 2 m must be > 0 and smaller than the lane spacing 1\.25",
        ),
        ({"crop_fraction": 1.0}, r"crop fraction must be in \(0, 1\), got 1"),
        ({"crop_width": 0.5, "crop_fraction": 0.4}, r"give a crop width or a crop fraction"),
        ({"lane_spacing": 0.0}, r"lane spacing must be > 0 m"),
        ({"rows_each_side": -1}, r"rows each side must be >= 0"),
    ],
)
def test_bad_geometry(kwargs, message):
    a = straight_xy(0, SPACING, 20.0, 0.0)
    with pytest.raises(FieldMapError, match=r"^rows\.csv: " + message):
        FieldMap.build([centreline(1, a)], FRAME, **kwargs)


def test_default_frame_is_enu_at_the_first_point():
    c = centreline(1, straight_xy(0, SPACING, 10.0, 1.0))
    fmap = FieldMap.build([c])
    assert fmap.frame.datum == pytest.approx((c.lat[0], c.lon[0], c.alt[0]))
    np.testing.assert_allclose(fmap.rows[0].line[0], [0.0, 0.0], atol=1e-9)
    assert fmap.crop_width == pytest.approx(0.49 * 1.25)
