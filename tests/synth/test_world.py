"""The realistic synthetic world: outlines, canopy and terrain, checked against independent code."""

import dataclasses
import math

import numpy as np
import pytest

from autolabel.camera import OcamCamera
from autolabel.field.ground import BACKGROUND, CROP, LANE
from autolabel.synth.outline import STEP, Outlines
from autolabel.synth.raycast import CANOPY, GROUND, NONE, Hits, cast, outlines_of, terrain_of
from autolabel.synth.render import Renderer, _labels
from autolabel.synth.scene import FieldScene, Slalom, rest_on
from autolabel.synth.world import SCENES, World
from autolabel.transform import camera_mount

MOUNT = camera_mount([0.3, 0.0, 1.0], [0.02, math.radians(22.5), -0.03])
STILL = Slalom(roll_amplitude=0.0, pitch_amplitude=0.0)


@pytest.fixture(scope="module")
def camera():
    return OcamCamera.fit_equidistant(64, 48, 190.0)


def _scene(world, **kw):
    return FieldScene(radius=60.0, rows=4, row_length=20.0, world=world, seed=5, **kw)


def _march(scene, origin, d, reach=9.0, step=0.002):
    """Walk every ray in fixed steps to the first point below the ground or in a plant."""
    terrain, outlines = terrain_of(scene), outlines_of(scene)
    shape = scene.world.canopy_shape
    lam = np.arange(step, reach, step)
    kind = np.zeros(len(d), np.uint8)
    dist = np.full(len(d), np.nan)
    for a in range(0, len(d), 64):
        p = origin + lam[None, :, None] * d[a : a + 64, None, :]
        s, lat = scene.to_row(p[..., 0], p[..., 1])
        h = p[..., 2] - terrain.height(s, lat)
        k = np.rint(lat / scene.lane_spacing).astype(int)
        # The plant's height over this point: its own arithmetic, from the outline tables.
        right, left, top = outlines.at(k.ravel(), s.ravel())
        right, left, top = (v.reshape(s.shape) for v in (right, left, top))
        with np.errstate(invalid="ignore", divide="ignore"):
            u = (2 * lat - left - right) / (left - right)
            prof = np.sqrt(np.clip(1 - u * u, 0, 1)) if shape == "mound" else 1.0
            plant = (np.abs(u) <= 1) & (h <= top * prof) & (top * prof > 0)
        ground = h <= 0
        first = np.argmax(plant | ground, axis=1)
        any_ = (plant | ground).any(axis=1)
        rows = np.arange(len(first))
        hit_plant = plant[rows, first] & any_
        kind[a : a + 64] = np.where(any_, np.where(hit_plant, CANOPY, GROUND), NONE)
        dist[a : a + 64] = np.where(any_, lam[first], np.nan)
    return kind, dist


@pytest.mark.parametrize("name", ["realistic", "hilly"])
def test_cast_agrees_with_a_brute_force_march(camera, name):
    scene = _scene(SCENES[name])
    r = Renderer(scene, camera)
    pose = STILL.poses(scene, np.array([4.0]))
    T = pose.rigid(0) @ MOUNT
    d = T.rotate(r.rays[r.valid])
    origin = T.translation
    hits = cast(scene, origin, d)
    kind, dist = _march(scene, origin, d)
    near = np.isfinite(dist)  # met within the march's reach
    assert near.sum() > 500
    assert (hits.kind[near] == CANOPY).sum() > 100
    same = hits.kind[near] == kind[near]
    assert same.mean() > 0.99
    # Where both meet the same surface, at the same place: within the march's 2 mm step.
    err = np.abs(hits.distance[near][same] - dist[near][same])
    assert np.quantile(err, 0.99) < 0.0025
    # A ray the march did not stop met nothing, or met it beyond the march's reach.
    far = ~near
    assert np.all((hits.kind[far] == NONE) | (hits.distance[far] > 9.0 - 0.01))
    # The truth labels of those hits agree with those of the march's.
    keep = np.ones(len(d), bool)
    march = Hits(kind, origin + np.nan_to_num(dist)[:, None] * d, *_row(scene, origin, d, dist))
    a = _labels(scene, hits, 1, keep)
    b = _labels(scene, march, 1, keep)
    assert (a[near] == b[near]).mean() > 0.99


def _row(scene, origin, d, dist):
    p = origin + np.nan_to_num(dist)[:, None] * d
    s, lat = scene.to_row(p[:, 0], p[:, 1])
    return s, lat, dist, np.rint(lat / scene.lane_spacing).astype(np.int64)


def test_ground_hits_are_on_the_terrain_to_a_millimetre(camera):
    scene = _scene(dataclasses.replace(SCENES["hilly"], canopy_height_m=0.0))
    r = Renderer(scene, camera)
    T = STILL.poses(scene, np.array([6.0])).rigid(0) @ MOUNT
    hits = cast(scene, T.translation, T.rotate(r.rays[r.valid]))
    g = hits.kind == GROUND
    assert g.sum() > 1000
    z = terrain_of(scene).height(hits.s[g], hits.lat[g])
    assert np.abs(hits.xyz[g, 2] - z).max() < 1e-3
    assert np.ptp(hits.xyz[g, 2]) > 0.1  # the ground is not flat here


def test_generic_cast_on_the_ideal_world_gives_the_strip_truth(camera):
    scene = _scene(World())
    r = Renderer(scene, camera)
    pose = Slalom().poses(scene, np.array([3.0]))
    T = pose.rigid(0) @ MOUNT
    want = r.truth(T, pose.rigid(0), 1, 5.0)  # the ideal path: plane and strips
    hits = cast(scene, T.translation, T.rotate(r.rays[r.valid]))
    yaw = pose.yaw[0]
    ahead = (hits.xyz[:, 0] - pose.x[0]) * np.cos(yaw) + (hits.xyz[:, 1] - pose.y[0]) * np.sin(yaw)
    got = np.zeros(r.valid.size, np.uint8)
    with np.errstate(invalid="ignore"):
        got[r.valid] = _labels(scene, hits, 1, (ahead >= 0) & (ahead <= 5.0))
    assert (want == CROP).sum() > 100
    assert (got.reshape(want.shape) != want).mean() < 1e-3


def test_outlines_depart_from_the_strips_within_their_reach():
    w = SCENES["realistic"]
    o = Outlines.build(w, rows=2, lane_spacing=1.25, crop_width=0.6, row_length=30.0, seed=1)
    s = np.arange(0.0, 30.0, STEP)
    k = np.ones(s.size, dtype=np.int64)
    right, left, height = o.at(k, s)
    width = left - right
    # Widths swing about the model's (gaps excluded) and both edges are ragged.
    full = width > 0.2
    assert 0.45 < np.median(width[full]) < 0.75
    assert np.quantile(width[full], 0.95) - np.quantile(width[full], 0.05) > 0.1
    assert np.std(np.diff(left)) > 1e-4
    assert np.std(np.diff(right)) > 1e-4
    assert (width == 0).sum() > 0  # a gap
    assert np.all(left - 1.25 <= 0.48 * 1.25 + 1e-9)
    assert np.all(1.25 - right <= 0.48 * 1.25 + 1e-9)
    # The canopy stands only inside the outline, highest in the middle.
    mid = 0.5 * (left + right)
    assert np.allclose(o.canopy(k, s, mid, "mound")[full], height[full])
    assert np.all(o.canopy(k, s, left + 0.01, "mound") == 0)
    assert np.all(o.canopy(k, s, right - 0.01, "box") == 0)
    # The same seed gives the same rows; another seed others.
    again = Outlines.build(w, rows=2, lane_spacing=1.25, crop_width=0.6, row_length=30.0, seed=1)
    np.testing.assert_array_equal(again.left, o.left)
    other = Outlines.build(w, rows=2, lane_spacing=1.25, crop_width=0.6, row_length=30.0, seed=2)
    assert np.abs(other.left - o.left).mean() > 0.01


def test_the_ideal_world_has_strip_outlines():
    o = Outlines.build(World(), rows=2, lane_spacing=1.25, crop_width=0.6, row_length=10.0, seed=1)
    np.testing.assert_allclose(o.left - np.arange(-2, 3)[:, None] * 1.25, 0.3, atol=1e-12)
    np.testing.assert_allclose(o.right - np.arange(-2, 3)[:, None] * 1.25, -0.3, atol=1e-12)
    s = np.array([2.0, 2.0, 2.0, 7.3])
    lat = np.array([0.1, 0.35, 1.0, -1.5])
    want = np.abs(np.abs(lat - 1.25 * np.rint(lat / 1.25)) - 0.3)
    np.testing.assert_allclose(o.edge_distance(s, lat), want, atol=1e-12)


@pytest.mark.parametrize("name", ["realistic", "hilly"])
def test_truth_departs_from_the_strips_where_the_world_does(name):
    camera = OcamCamera.fit_equidistant(160, 120, 190.0)
    world = SCENES[name]
    pose = STILL.poses(_scene(world), np.array([4.0]))
    T_base = pose.rigid(0)
    T = T_base @ MOUNT
    strips = Renderer(_scene(World()), camera).truth(T, T_base, 1, 5.0)

    def truth(**kw):
        return Renderer(_scene(dataclasses.replace(World(), **kw)), camera).truth(T, T_base, 1, 5.0)

    # Outlines alone (flat plants, flat ground): crop and lane swap only near the edges.
    shaped = dataclasses.replace(world, canopy_height_m=0.0, grade_pct=0.0, cross_slope_pct=0.0)
    shaped = dataclasses.replace(shaped, bumps_m=0.0, rut_depth_m=0.0)
    r = Renderer(_scene(shaped), camera)
    outline = r.frame(T, T_base, 1, 5.0)
    differ = (outline.truth != strips) & (strips > 0) & (outline.truth > 0)
    assert differ.sum() > 20
    assert np.all(outline.edge_distance[differ] < 0.25)
    # A canopy on strips over flat ground: crop reaches over the lanes (the plants' sides and
    # tops stand in front of the lane behind them), never the other way round.
    tall = truth(canopy_height_m=0.3)
    assert ((tall == CROP) & (strips == LANE)).sum() > 20
    assert ((tall == LANE) & (strips == CROP)).sum() <= 0.02 * (strips == CROP).sum()
    # Terrain alone (strips, flat plants): the labels move; they stay strips on the ground.
    hills = truth(grade_pct=world.grade_pct, cross_slope_pct=world.cross_slope_pct)
    assert (hills != strips).sum() > 20
    assert set(np.unique(hills)) == {BACKGROUND, CROP, LANE}


def test_robot_rests_on_the_terrain():
    w = dataclasses.replace(SCENES["hilly"], bumps_m=0.0, rut_depth_m=0.0)
    scene = FieldScene(radius=math.inf, rows=4, row_length=30.0, world=w, seed=2)
    terrain = terrain_of(scene)
    s = np.array([3.0, 9.5, 14.0])
    x, y = scene.to_field(s, np.zeros(3))
    yaw = scene.direction(s) + np.array([0.0, 0.1, -0.05])
    z, roll, pitch = rest_on(scene, x, y, yaw)
    # On smooth ground the body lies in the ground's tangent plane under its centre.
    np.testing.assert_allclose(z, terrain.height(s, np.zeros(3)), atol=0.01)
    e, zero = 1e-3, np.zeros(3)
    gs = (terrain.height(s + e, zero) - terrain.height(s - e, zero)) / (2 * e)
    gl = (terrain.height(s, zero + e) - terrain.height(s, zero - e)) / (2 * e)
    assert np.abs(gs).max() > 0.01
    assert np.abs(gl).min() > 0.005
    psi = yaw - scene.direction(s)
    along = gs * np.cos(psi) + gl * np.sin(psi)
    across = -gs * np.sin(psi) + gl * np.cos(psi)
    np.testing.assert_allclose(pitch, -np.arctan(along), atol=3e-3)
    np.testing.assert_allclose(roll, np.arctan(across), atol=3e-3)


def test_wheel_tracks_roll_the_robot_against_the_ground():
    w = World(rut_depth_m=0.04)
    scene = FieldScene(radius=math.inf, rows=4, row_length=30.0, world=w, seed=2)
    s = np.linspace(1.0, 20.0, 200)
    x, y = scene.to_field(s, np.zeros_like(s))
    z, roll, _ = rest_on(scene, x, y, scene.direction(s))
    # The left wheels sink by the left track's depth under each axle, the right ones by the right's.
    depths = terrain_of(scene).rut_depths
    (lf, rf), (lr, rr) = depths(s + 0.5 * w.wheelbase_m), depths(s - 0.5 * w.wheelbase_m)
    sink = 0.5 * (lf + lr) - 0.5 * (rf + rr)
    np.testing.assert_allclose(roll, np.arctan2(-sink, w.track_m), atol=1e-9)
    np.testing.assert_allclose(z, -0.25 * (lf + lr + rf + rr), atol=1e-9)
    assert np.degrees(np.abs(roll)).max() > 0.5
    assert np.all(z <= 0)
    assert np.all(z >= -0.04)


def test_world_presets_and_grade_override():
    assert SCENES["ideal"].ideal
    assert not SCENES["realistic"].ideal
    assert SCENES["hilly"].grade_pct >= 5
    assert SCENES["hilly"].canopy_height_m > 0.15
    flat = SCENES["hilly"].with_terrain_grade(0.0)
    assert flat.flat
    assert flat.canopy_height_m == SCENES["hilly"].canopy_height_m
    steep = SCENES["realistic"].with_terrain_grade(3.0)
    assert steep.cross_slope_pct == pytest.approx(2 * SCENES["realistic"].cross_slope_pct)
    with pytest.raises(ValueError, match="canopy shape"):
        World(canopy_shape="cone")
    with pytest.raises(ValueError, match="ragged_m must be >= 0"):
        World(ragged_m=-0.1)


@pytest.fixture(scope="module")
def realistic_demo(tmp_path_factory):
    from autolabel.synth.demo import run_demo
    from autolabel.synth.record import SynthConfig

    config = SynthConfig(
        frames=4, width=96, height=72, scene=FieldScene(rows=4, world=SCENES["realistic"])
    )
    out = tmp_path_factory.mktemp("world") / "demo"
    return out, run_demo(out, config, video=None)


def test_realistic_demo_scores_in_the_range_of_real_frames(realistic_demo):
    _, result = realistic_demo
    s = result.score
    assert s.frames == 4
    assert 0.6 < s.iou_crop < 0.95
    assert 0.6 < s.iou_lane < 0.95
    assert s.error_pixels > 0
    assert 0.3 < s.near_edge_share < 1.0


def test_evaluate_reads_the_truth_masks_and_agrees_with_the_demo(realistic_demo, tmp_path):
    from autolabel.evaluate.run import evaluate_dataset

    out, result = realistic_demo
    masks = out / "truth" / "masks"
    ds = out / "dataset"
    # Named like the frames: masks/<recording>/<frame_id>.png.
    frames = sorted(p.relative_to(ds / "masks") for p in (ds / "masks").rglob("*.png"))
    assert frames == sorted(p.relative_to(masks) for p in masks.rglob("*.png"))
    report = evaluate_dataset(ds, tmp_path / "report", labels=masks)
    assert report["labels"]["matched"] == 4
    s = result.score
    assert report["classes"]["crop"]["iou"] == pytest.approx(s.iou_crop, abs=1e-12)
    assert report["classes"]["lane"]["iou"] == pytest.approx(s.iou_lane, abs=1e-12)
    assert report["fwiou"] == pytest.approx(s.fwiou, abs=1e-12)


@pytest.mark.slow  # starts two worker processes
def test_frames_are_the_same_on_any_number_of_processes():
    from autolabel.synth.frames import render_frames
    from autolabel.synth.record import SynthConfig

    c = SynthConfig(frames=4, width=48, height=36, scene=FieldScene(rows=4, world=SCENES["hilly"]))
    poses = c.drive.poses(c.field_scene(), np.arange(4) / c.fps)
    one = list(render_frames(c, poses, jobs=1))
    two = list(render_frames(c, poses, jobs=2))
    for a, b in zip(one, two, strict=True):
        assert a.jpeg == b.jpeg
        np.testing.assert_array_equal(a.truth, b.truth)
        np.testing.assert_array_equal(a.edges, b.edges)
