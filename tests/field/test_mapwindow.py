"""Map windows drawn once and shared by frames label exactly as shapely on each frame's clip."""

import pickle

import numpy as np
import pytest
import shapely
from test_maplabel import ARC, CENTRE, RADIUS, edge_points, shapely_labels

from autolabel.field import mapwindow
from autolabel.field.fieldmap import FieldMap
from autolabel.field.maplabel import FINE, LookAhead, PolygonLabeller, RasterLabeller
from autolabel.field.mapwindow import Windows, windows_for
from autolabel.field.windowed import WindowedRaster


def offsets_labels(labeller, base, world, origin=(0.37, -0.21)):
    """Return (got, want): `label_offsets` of world points, and shapely on the same float64."""
    ground = world - base
    dx = (ground[:, 0] - origin[0]).astype(np.float32)
    dy = (ground[:, 1] - origin[1]).astype(np.float32)
    points = np.column_stack([dx.astype(np.float64) + origin[0], dy.astype(np.float64) + origin[1]])
    return labeller.label_offsets(origin, dx, dy), points + base


def arc_pose(along, turn=0.0):
    phi = -np.pi / 2 + along
    base = np.round((CENTRE + RADIUS * np.array([np.cos(phi), np.sin(phi)])) * 64) / 64
    return base, phi + np.pi / 2 + turn


def test_frames_along_a_drive_share_windows_and_are_shapely():
    rng = np.random.default_rng(7)
    frames = [arc_pose(0.6 + 0.02 * k, rng.uniform(-0.08, 0.08)) for k in range(6)]
    before = sum(w.built for w in _windows(ARC))
    for base, yaw in frames:
        raster = ARC.ground(*base, yaw, geometry="map", extent=5.0).labeller
        exact = ARC.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
        assert isinstance(raster, WindowedRaster)
        world = edge_points([g for _, g in exact.parts], rng, 4000)
        got, points = offsets_labels(raster, base, world)
        np.testing.assert_array_equal(got, shapely_labels(exact.parts, points))
    # 0.3 m of travel and small turns: one window (or two) serves all six frames.
    assert 1 <= sum(w.built for w in _windows(ARC)) - before <= 2


def _windows(fmap):
    from autolabel.field.mapwindow import _CACHE

    return list(_CACHE.get(fmap, {}).values())


def test_points_on_cell_borders_and_on_the_box_sides():
    base, yaw = arc_pose(0.9, 0.05)
    raster = ARC.ground(*base, yaw, geometry="map", extent=5.0).labeller
    exact = ARC.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
    assert isinstance(raster, WindowedRaster)
    w = raster.window.raster
    # Lines of points exactly on the window grid's coarse and fine cell borders, across the
    # rows: a lookup off by one cell would show where they cross an edge.
    c, s = np.cos(w.yaw), np.sin(w.yaw)
    step = w.resolution / FINE
    k = np.arange(-2000, 2000)
    lines = []
    for j in range(0, 400, 37):
        u = w.x0 + j * w.resolution + np.zeros(len(k))  # a coarse (and fine) border
        v = w.y0 + k * step + 0.5 * step
        lines.append(np.column_stack([u, v]))
        lines.append(np.column_stack([v - w.y0 + w.x0, u - w.x0 + w.y0]))
    uv = np.concatenate(lines)
    world = np.column_stack(
        [w.origin[0] + c * uv[:, 0] - s * uv[:, 1], w.origin[1] + s * uv[:, 0] + c * uv[:, 1]]
    )
    # The look-ahead box's sides and corners, exactly, and 1e-9 m either side.
    cy, sy = np.cos(yaw), np.sin(yaw)
    t = np.linspace(0.0, 1.0, 501)
    sides = []
    for px, py in (
        (np.zeros_like(t), 4 * t - 2),
        (np.full_like(t, 5.0), 4 * t - 2),
        (5 * t, np.full_like(t, 20.0)),
    ):
        for d in (0.0, 1e-9, -1e-9):
            bx, by = px + d, py
            sides.append(
                np.column_stack([base[0] + cy * bx - sy * by, base[1] + sy * bx + cy * by])
            )
    world = np.concatenate([world, *sides])
    got, points = offsets_labels(raster, base, world)
    want = shapely_labels(exact.parts, points)
    np.testing.assert_array_equal(got, want)
    assert {0, 1, 2} <= set(np.unique(want).tolist())


def test_thin_lanes_holes_and_many_polygons():
    # A 3 mm lane (thinner than a cell), a ring with a hole, and more than 8 polygons (no
    # per-polygon bit grids), far from the origin, drawn over each other.
    origin = (431.0, -215.0)
    squares = [shapely.box(i * 0.5, 0.0, i * 0.5 + 0.3, 1.0 + 0.1 * i) for i in range(10)]
    ring = shapely.box(-1.0, -2.0, 6.0, -0.5).difference(shapely.box(0.0, -1.5, 2.0, -1.0))
    thin = shapely.box(0.5, -1.3, 5.5, -1.297)
    parts = [(2, ring), (1, thin), *[(1 + i % 2, sq) for i, sq in enumerate(squares)]]
    moved = [(label, shapely.transform(g, lambda xy: xy + origin)) for label, g in parts]
    for polys in (moved, moved[:3]):
        ahead = LookAhead(origin, 0.2, 6.0)
        windows = Windows.of(polys, 0.02)
        cover = windows.cover(ahead)
        assert cover is not None
        raster = WindowedRaster(polys, ahead, 0.02, cover)
        exact = PolygonLabeller.clipped(polys, ahead)
        world = edge_points([g for _, g in exact.parts], np.random.default_rng(5), 4000)
        got, points = offsets_labels(raster, np.asarray(origin), world)
        np.testing.assert_array_equal(got, shapely_labels(exact.parts, points))
        assert (got == 1).any()


def test_the_frame_raster_is_drawn_only_when_asked_and_pickles():
    base, yaw = arc_pose(1.0)
    raster = ARC.ground(*base, yaw, geometry="map", extent=5.0).labeller
    assert isinstance(raster, WindowedRaster)
    assert "frame_raster" not in vars(raster)  # projection never draws it
    own = RasterLabeller.clipped(ARC._nearby(1, 0.0), LookAhead(tuple(base), yaw, 5.0), 0.01)
    np.testing.assert_array_equal(raster.grid, own.grid)  # what refinement scores against
    assert (raster.x0, raster.y0, raster.yaw, raster.labels) == (own.x0, own.y0, yaw, own.labels)
    back = pickle.loads(pickle.dumps(raster))
    assert isinstance(back, WindowedRaster)
    # (Pickled shapely geometries lose their precision grid, the lanes' too: compare with
    # shapely on the polygons as unpickled.)
    exact = PolygonLabeller.clipped(back._polygons, back._ahead)
    world = edge_points([g for _, g in exact.parts], np.random.default_rng(2), 2000)
    got, points = offsets_labels(back, base, world)
    np.testing.assert_array_equal(got, shapely_labels(exact.parts, points))


def test_one_labeller_asked_again_draws_its_box_once_and_labels_as_a_fresh_one():
    # A frame's mask and its views ask one labeller in turn: the box grid it draws on the
    # first lookup is kept, and every later lookup labels as a labeller never asked before.
    base, yaw = arc_pose(0.75, 0.04)
    ground = ARC.ground(*base, yaw, geometry="map", extent=5.0)
    raster = ground.labeller
    assert isinstance(raster, WindowedRaster)
    exact = ARC.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
    rng = np.random.default_rng(11)
    for k in range(3):
        world = edge_points([g for _, g in exact.parts], rng, 3000)
        fresh = WindowedRaster(raster._polygons, raster._ahead, raster._resolution, raster.window)
        assert "_box_grid" not in vars(fresh)
        got, points = offsets_labels(raster, base, world)
        np.testing.assert_array_equal(got, offsets_labels(fresh, base, world)[0])
        np.testing.assert_array_equal(got, shapely_labels(exact.parts, points))
        assert "_box_grid" in vars(raster)
        if k == 0:
            drawn = raster._box_grid
        assert raster._box_grid is drawn  # drawn once
        np.testing.assert_array_equal(drawn, raster._boxed(raster.window.raster))
    assert not drawn.flags.writeable


def test_windows_are_kept_per_map_and_polygon_set():
    polys = ARC._nearby(1, 0.0)
    assert windows_for(ARC, polys, 0.01) is windows_for(ARC, polys, 0.01)
    assert windows_for(ARC, polys, 0.01) is not windows_for(ARC, polys[:2], 0.01)
    assert windows_for(ARC, polys, 0.01) is not windows_for(ARC, polys, 0.02)


@pytest.mark.parametrize("extent", [1e-3, 5.0])
def test_tiny_look_aheads_and_windows_too_large_to_draw(extent, monkeypatch):
    base, yaw = arc_pose(0.8)
    if extent == 5.0:  # a window over the cap: the frame draws its own raster, as before
        monkeypatch.setattr(mapwindow, "MAX_FINE_CELLS", 1000)
    fmap = FieldMap.build(ARC.centrelines, ARC.frame, lane_spacing=1.25, crop_width=0.6)
    raster = fmap.ground(*base, yaw, geometry="map", extent=extent).labeller
    assert type(raster) is (WindowedRaster if extent < 1 else RasterLabeller)
    exact = fmap.ground(*base, yaw, geometry="map", extent=extent, resolution=None).labeller
    world = edge_points([g for _, g in exact.parts], np.random.default_rng(4), 2000)
    got, points = offsets_labels(raster, base, world)
    np.testing.assert_array_equal(got, shapely_labels(exact.parts, points))


def test_a_pickled_map_keeps_the_lanes_precision_grid_and_labels_alike():
    """Workers get the map pickled; shapely's own pickling drops a polygon's precision grid,
    which the exact clip of a lane relies on (the snap of its cut edges)."""
    back = pickle.loads(pickle.dumps(ARC))
    lanes = [(a, b) for a, b in zip(ARC.regions, back.regions, strict=True) if a.label == 2]
    assert lanes
    assert all(shapely.get_precision(a.polygon) > 0 for a, _ in lanes)
    for a, b in zip(ARC.regions, back.regions, strict=True):
        assert shapely.get_precision(b.polygon) == shapely.get_precision(a.polygon)
        np.testing.assert_array_equal(
            shapely.get_coordinates(b.polygon), shapely.get_coordinates(a.polygon)
        )
    base, yaw = arc_pose(0.8)
    here = ARC.ground(*base, yaw, geometry="map", extent=5.0).labeller
    there = back.ground(*base, yaw, geometry="map", extent=5.0).labeller
    exact = ARC.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
    world = edge_points([g for _, g in exact.parts], np.random.default_rng(5), 2000)
    np.testing.assert_array_equal(
        offsets_labels(there, base, world)[0], offsets_labels(here, base, world)[0]
    )


def test_near_a_box_side_only_lane_points_within_its_snap_ask_shapely(monkeypatch):
    """The crops' clip cuts in float64 (rounding 1e-11 m), the lanes' snap to their 1e-6 m
    grid: points within 2e-6 m of a box side are settled without shapely unless a lane holds
    them that close or they lie just outside the box (background stays background), and all
    agree with shapely."""
    base, yaw = arc_pose(0.9, 0.05)
    raster = ARC.ground(*base, yaw, geometry="map", extent=5.0).labeller
    exact = ARC.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
    assert isinstance(raster, WindowedRaster)
    asked = []
    real = WindowedRaster._shapely

    def spy(self, xy, *args):
        asked.append(xy.copy())
        return real(self, xy, *args)

    monkeypatch.setattr(WindowedRaster, "_shapely", spy)
    cy, sy = np.cos(yaw), np.sin(yaw)
    across = np.linspace(-2.0, 2.0, 4001)
    world = []
    for depth in (1e-9, -1e-9, 5e-7, -5e-7, 1.9e-6, 3e-6):
        for bx in (depth, 5.0 - depth):
            world.append(
                np.column_stack([base[0] + cy * bx - sy * across, base[1] + sy * bx + cy * across])
            )
    got, points = offsets_labels(raster, base, np.concatenate(world))
    want = shapely_labels(exact.parts, points)
    np.testing.assert_array_equal(got, want)
    assert {0, 1, 2} <= set(np.unique(want).tolist())
    ground = np.concatenate(asked)
    world = ground + base
    lanes = [g for label, g in raster._polygons if label == 2]
    in_lane = np.any([shapely.contains_xy(g, world[:, 0], world[:, 1]) for g in lanes], 0)
    bx = cy * ground[:, 0] + sy * ground[:, 1]
    outside = (bx < 1e-10) | (bx > 5.0 - 1e-10)
    assert in_lane.any()
    assert (in_lane | outside).all()
    crops = [g for label, g in raster._polygons if label == 1]
    px = cy * (points[:, 0] - base[0]) + sy * (points[:, 1] - base[1])
    in_crop = np.any([shapely.contains_xy(g, points[:, 0], points[:, 1]) for g in crops], 0)
    assert (in_crop & (px > 0) & (px < 5.0)).sum() > 1000  # crop points inside, not asked


def test_the_box_band_is_settled_in_float32_only_clear_of_the_sides(monkeypatch):
    """Points of the box's band farther than `_SIDE_MARGIN` from every side skip the float64
    box test (float32 decides their side), those nearer keep it; either way the labels are
    shapely's, on all four sides and at depths either side of the margin."""
    from autolabel.field import windowed

    base, yaw = arc_pose(0.8, -0.04)
    raster = ARC.ground(*base, yaw, geometry="map", extent=5.0).labeller
    exact = ARC.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
    assert isinstance(raster, WindowedRaster)
    boxed_points = []
    real = WindowedRaster._settle

    def spy(self, dx, dy, origin, fine, boxed):
        gx = dx.astype(np.float64) + origin[0]
        gy = dy.astype(np.float64) + origin[1]
        boxed_points.append(np.column_stack([gx, gy])[boxed])
        return real(self, dx, dy, origin, fine, boxed)

    monkeypatch.setattr(WindowedRaster, "_settle", spy)
    margin = float(windowed._SIDE_MARGIN)
    h, e = raster._ahead.half_width, raster._ahead.extent
    cy, sy = np.cos(yaw), np.sin(yaw)
    along, across = np.linspace(0.0, e, 2001), np.linspace(-h, h, 2001)
    world = []
    for depth in (0.0, 5e-5, margin * 0.9, margin * 1.1, 2e-4, 1e-3, 5e-3):
        for d in (depth, -depth):
            sides = [
                (np.full_like(across, d), across),
                (np.full_like(across, e - d), across),
                (along, np.full_like(along, h - d)),
                (along, np.full_like(along, d - h)),
            ]
            for bx, by in sides:
                world.append(
                    np.column_stack([base[0] + cy * bx - sy * by, base[1] + sy * bx + cy * by])
                )
    got, points = offsets_labels(raster, base, np.concatenate(world))
    np.testing.assert_array_equal(got, shapely_labels(exact.parts, points))
    boxed = np.concatenate(boxed_points)
    px = cy * boxed[:, 0] + sy * boxed[:, 1]
    py = cy * boxed[:, 1] - sy * boxed[:, 0]
    depth = np.minimum(np.minimum(px, e - px), h - np.abs(py))
    assert len(boxed) > 100  # points on and near the sides are still tested in float64
    assert np.abs(depth).max() < 1.5 * margin  # and none clear of them
