import numpy as np
import pytest
import shapely
from field_synth import FRAME, STEP, arc_xy, centreline, straight_xy
from hypothesis import given, settings
from hypothesis import strategies as st

from autolabel.errors import FieldMapError
from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import CROP, LANE, StraightRows
from autolabel.field.maplabel import RasterLabeller
from autolabel.transform import wrap_angle

SPACING, WIDTH, LENGTH = 1.25, 0.6, 30.0
YAW0 = 0.6
STRAIGHT = FieldMap.build(
    [centreline(3, straight_xy(0, SPACING, LENGTH, YAW0))],
    FRAME,
    lane_spacing=SPACING,
    crop_width=WIDTH,
)
RADIUS, ANGLE, CENTRE = 15.0, 1.6, np.array([5.0, 40.0])
ARC = FieldMap.build(
    [centreline(1, arc_xy(RADIUS, ANGLE, tuple(CENTRE)))],
    FRAME,
    lane_spacing=SPACING,
    crop_width=WIDTH,
)

n_poses = st.integers(min_value=1, max_value=40)
seeds = st.integers(min_value=0, max_value=2**32 - 1)


def random_poses(seed, n, lo, hi):
    rng = np.random.default_rng(seed)
    along = rng.uniform(lo, hi, n)
    lateral = rng.uniform(-0.6, 0.6, n)
    err = rng.uniform(-1.4, 1.4, n)
    backwards = rng.random(n) < 0.5
    return along, lateral, err, backwards


@settings(max_examples=60, deadline=None)
@given(seeds, n_poses)
def test_straight_row_pose_is_analytic(seed, n):
    along, lateral, err, back = random_poses(seed, n, 1.5, LENGTH - 1.5)
    u = np.array([np.cos(YAW0), np.sin(YAW0)])
    nrm = np.array([-u[1], u[0]])
    # Driving backwards along the survey, the robot's left is the survey's right.
    side = np.where(back, -1.0, 1.0)
    xy = np.array([3.0, -2.0]) + along[:, None] * u + (side * lateral)[:, None] * nrm
    yaw = YAW0 + np.where(back, np.pi, 0.0) + err
    pose = STRAIGHT.row_pose(xy[:, 0], xy[:, 1], yaw)
    np.testing.assert_array_equal(pose.row, 3)
    np.testing.assert_allclose(pose.lateral_offset, lateral, atol=1e-6)
    np.testing.assert_allclose(pose.heading_error, err, atol=1e-6)
    np.testing.assert_allclose(pose.along_row, along, atol=1e-6)
    np.testing.assert_allclose(
        wrap_angle(pose.direction - YAW0 - np.where(back, np.pi, 0)), 0, atol=1e-6
    )
    np.testing.assert_array_equal(pose.on_row, np.abs(lateral) <= SPACING / 2)


@settings(max_examples=60, deadline=None)
@given(seeds, n_poses)
def test_arc_row_pose_is_analytic(seed, n):
    along, lateral, err, back = random_poses(seed, n, 1.5, RADIUS * ANGLE - 1.5)
    phi = -np.pi / 2 + along / RADIUS
    # Counter-clockwise travel has the centre on its left; clockwise travel on its right.
    r = RADIUS - np.where(back, -1.0, 1.0) * lateral
    xy = CENTRE + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    tangent = phi + np.pi / 2 + np.where(back, np.pi, 0.0)
    pose = ARC.row_pose(xy[:, 0], xy[:, 1], tangent + err)
    # The survey is a chord polygon of the arc: 0.5 mm sagitta at 0.25 m spacing.
    np.testing.assert_allclose(pose.lateral_offset, lateral, atol=1e-3)
    np.testing.assert_allclose(pose.heading_error, err, atol=1e-3)
    # The nearest point on a chord is not radially in: up to |lateral| x half a chord's turn.
    np.testing.assert_allclose(pose.along_row, along, atol=0.6 * STEP / RADIUS / 2 + 1e-3)
    np.testing.assert_array_equal(pose.row, 1)


def test_row_ends_and_missing_poses():
    u = np.array([np.cos(YAW0), np.sin(YAW0)])
    left = np.array([-u[1], u[0]])
    start = np.array([3.0, -2.0])
    xy = np.stack(
        [start - 2 * u, [np.nan, 0.0], start + 5 * u + 4 * SPACING * left, start + (LENGTH + 1) * u]
    )
    x, y = xy[:, 0], xy[:, 1]
    pose = STRAIGHT.row_pose(x, y, np.array([YAW0, 0.0, YAW0, np.nan]))
    # Before the start the end segment is extended: along < 0, off the row.
    assert pose.along_row[0] == pytest.approx(-2.0)
    assert pose.lateral_offset[0] == pytest.approx(0.0, abs=1e-6)
    assert pose.row[1] == -1
    assert np.isnan(pose.lateral_offset[1])
    assert not pose.on_row[1]
    # Four lane spacings to the side: the nearest row is a generated one; off a surveyed row.
    assert pose.row[2] == STRAIGHT.rows[1].id
    assert STRAIGHT.rows[1].offset == 1
    assert pose.lateral_offset[2] == pytest.approx(3 * SPACING, abs=1e-6)
    assert not pose.on_row[2]
    # Past the end, with no yaw: direction follows the survey, heading unknown.
    assert pose.along_row[3] == pytest.approx(LENGTH + 1)
    assert np.isnan(pose.heading_error[3])
    assert pose.direction[3] == pytest.approx(YAW0)
    assert not pose.on_row[0]
    assert not pose.on_row[3]


def test_local_ground_is_the_row_frame():
    x, y = np.array([3.0, -2.0]) + 10 * np.array([np.cos(YAW0), np.sin(YAW0)])
    dx, dy = -0.2 * np.sin(YAW0), 0.2 * np.cos(YAW0)  # 0.2 m left of the row
    ground = STRAIGHT.ground(x + dx, y + dy, YAW0 + 0.1, geometry="local", extent=4.0)
    np.testing.assert_allclose(ground.T_ground_base.translation, [0.0, 0.2, 0.0], atol=1e-9)
    assert ground.T_ground_base.rpy()[2] == pytest.approx(0.1)
    assert ground.labeller == StraightRows(SPACING, WIDTH, 1, 4.0)


def test_map_ground_agrees_with_the_local_model_on_a_straight_row():
    # With no heading error both models label the same rectangles: base-frame points map to
    # row-frame and to ground-frame points, and get the same labels but near edges.
    x, y = np.array([3.0, -2.0]) + 10 * np.array([np.cos(YAW0), np.sin(YAW0)])
    local = STRAIGHT.ground(x, y, YAW0, geometry="local", extent=5.0)
    mapped = STRAIGHT.ground(x, y, YAW0, geometry="map", extent=5.0, resolution=0.01)
    rng = np.random.default_rng(1)
    base = np.column_stack(
        [rng.uniform(-1, 6, 50_000), rng.uniform(-3, 3, 50_000), np.zeros(50_000)]
    )
    a = local.labeller.label(local.T_ground_base.apply(base)[:, :2])
    b = mapped.labeller.label(mapped.T_ground_base.apply(base)[:, :2])
    edges = np.array([0.0, 5.0])
    y_edges = np.concatenate([k * SPACING + np.array([-WIDTH / 2, WIDTH / 2]) for k in (-1, 0, 1)])
    y_edges = np.concatenate([y_edges, [-1.5 * SPACING, 1.5 * SPACING]])
    far = (np.abs(base[:, :1] - edges).min(1) > 0.015) & (
        np.abs(base[:, 1:2] - y_edges).min(1) > 0.015
    )
    np.testing.assert_array_equal(a, b)
    assert far.mean() < 0.99  # points near the edges are part of the comparison
    assert {0, CROP, LANE} <= set(np.unique(a[far]))


@pytest.mark.parametrize("yaw_offset", [0.0, 0.4, -2.8])
def test_raster_labeller_agrees_with_shapely(yaw_offset):
    # The base on the arc, possibly turned away from the row: labels within the look-ahead
    # equal shapely's point-in-polygon everywhere, edges included (edge cells ask shapely).
    phi = -np.pi / 2 + 0.8
    base = CENTRE + RADIUS * np.array([np.cos(phi), np.sin(phi)])
    yaw = phi + np.pi / 2 + yaw_offset
    res = 0.02
    ground = ARC.ground(*base, yaw, geometry="map", extent=5.0, resolution=res)
    assert isinstance(ground.labeller, RasterLabeller)
    rng = np.random.default_rng(2)
    pts = rng.uniform(-6, 6, (40_000, 2))
    got = ground.labeller.label(pts)
    world = pts + base
    c, s = np.cos(yaw), np.sin(yaw)
    xb = c * pts[:, 0] + s * pts[:, 1]
    want = np.zeros(len(pts), np.uint8)
    ahead = (xb >= 0) & (xb <= 5.0)
    for label in (LANE, CROP):
        for g in ARC.regions:
            if g.label == label:
                want[ahead & shapely.contains_xy(g.polygon, world[:, 0], world[:, 1])] = label
    np.testing.assert_array_equal(got, want)
    boundary = shapely.union_all([g.polygon.boundary for g in ARC.regions])
    d_edge = shapely.distance(boundary, shapely.points(world))
    assert (ahead & (d_edge < 1.5 * res)).sum() > 500  # the test does probe the edges
    exact = ARC.ground(*base, yaw, geometry="map", extent=5.0, resolution=None)
    inside = np.abs(xb - 2.5) < 2.5 - 1e-9
    np.testing.assert_array_equal(exact.labeller.label(pts)[inside], want[inside])


def test_raster_labeller_nan_and_empty():
    ground = ARC.ground(500.0, 500.0, 0.0, geometry="map", extent=5.0)
    assert ground.labeller.label(np.array([[1.0, 0.0], [np.nan, 0.0]])).tolist() == [0, 0]
    near = ARC.ground(*(CENTRE - np.array([0, RADIUS])), 0.0, geometry="map")
    assert near.labeller.label(np.array([[np.nan, 1.0], [1.0, np.nan]])).tolist() == [0, 0]


def test_map_ground_keeps_rows_within_rows_each_side():
    # Five surveyed rows; on the middle one with rows_each_side 1 the map labels three rows
    # and the two lanes between them, like the local model.
    rows = [centreline(k + 3, straight_xy(k, SPACING, 20.0, 0.0)) for k in range(-2, 3)]
    fmap = FieldMap.build(rows, FRAME, lane_spacing=SPACING, crop_width=WIDTH, rows_each_side=1)
    assert len(fmap.rows) == 7
    ground = fmap.ground(3.0 + 5.0, -2.0, 0.0, geometry="map", extent=5.0)
    y = np.arange(-4.5, 4.5, 0.01)
    labels = ground.labeller.label(np.column_stack([np.full_like(y, 2.0), y]))
    crop_y, lane_y = y[labels == CROP], y[labels == LANE]
    assert crop_y.min() == pytest.approx(-SPACING - WIDTH / 2, abs=0.02)
    assert crop_y.max() == pytest.approx(SPACING + WIDTH / 2, abs=0.02)
    assert np.abs(lane_y).max() < SPACING
    local = fmap.ground(3.0 + 5.0, -2.0, 0.0, geometry="local", extent=5.0)
    same = local.labeller.label(np.column_stack([np.full_like(y, 2.0), y]))
    assert np.mean(same == labels) > 0.99


def test_ground_rejects_bad_arguments():
    with pytest.raises(
        FieldMapError, match=r"unknown ground geometry 'curved': give 'local' or 'map'"
    ):
        STRAIGHT.ground(0.0, 0.0, 0.0, geometry="curved")
    with pytest.raises(FieldMapError, match=r"extent must be > 0 m, got 0"):
        STRAIGHT.ground(0.0, 0.0, 0.0, extent=0.0)
    with pytest.raises(FieldMapError, match=r"fit window must be > 0 m"):
        STRAIGHT.row_pose([0.0], [0.0], [0.0], window=0.0)
