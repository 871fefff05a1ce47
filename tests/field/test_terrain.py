"""The terrain surface and its ray intersection, against an independent brute-force ray march."""

import math

import numpy as np
import pytest

from autolabel.camera.base import pixel_grid
from autolabel.camera.ocam import OcamCamera
from autolabel.camera.pinhole import PinholeCamera
from autolabel.field.ground import BACKGROUND, CROP, LANE, StraightRows, planar_pose
from autolabel.field.terrain import Terrain, ground_t
from autolabel.label.project import Projector
from autolabel.transform import Rigid, camera_mount

ROWS = StraightRows(lane_spacing=1.25, crop_width=0.6125, rows_each_side=1, extent=5.0)
MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.0, 0.0]))

# A crest then a dip along a row turned 25 deg in the ground frame, with a cross-slope that
# grows ahead: every coefficient non-zero.
HILLY = Terrain(
    origin=(0.2, -0.3),
    heading=math.radians(25.0),
    height=(0.0, 0.06, -0.012, -0.0015),
    cross=(0.03, -0.008),
    span=(-1.0, 6.0),
)


def height(terrain, x, y):
    """The terrain's height written out again: two polynomials, rotated axes."""
    c, s_ = math.cos(terrain.heading), math.sin(terrain.heading)
    dx, dy = x - terrain.origin[0], y - terrain.origin[1]
    s, lat = c * dx + s_ * dy, -s_ * dx + c * dy
    h = sum(k * s**i for i, k in enumerate(terrain.height))
    cross = sum(k * s**i for i, k in enumerate(terrain.cross))
    return h + cross * lat


def in_span(terrain, origin, rays, t):
    """True where the hit at t lies within the terrain's span of s."""
    p = origin + t[:, None] * rays
    c, s_ = math.cos(terrain.heading), math.sin(terrain.heading)
    s = c * (p[:, 0] - terrain.origin[0]) + s_ * (p[:, 1] - terrain.origin[1])
    return (s >= terrain.span[0]) & (s <= terrain.span[1])


def march(terrain, origin, rays, t_max=40.0, step=0.01):
    """First t where each ray passes below the ground: 1 cm steps, then bisection (float64)."""
    t = np.full(len(rays), np.nan)
    prev = np.zeros(len(rays))
    open_ = np.ones(len(rays), bool)
    for k in range(1, int(t_max / step) + 1):
        tk = k * step
        p = origin + tk * rays[open_]
        below = p[:, 2] <= height(terrain, p[:, 0], p[:, 1])
        idx = np.flatnonzero(open_)[below]
        t[idx] = tk
        open_[idx] = False
        prev[open_] = tk
        if not open_.any():
            break
    hit = np.isfinite(t)
    lo, hi = t[hit] - step, t[hit]
    o, r = origin, rays[hit]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        p = o + mid[:, None] * r
        below = p[:, 2] <= height(terrain, p[:, 0], p[:, 1])
        hi = np.where(below, mid, hi)
        lo = np.where(below, lo, mid)
    t[hit] = 0.5 * (lo + hi)
    return t


def ahead_rays(seed, n):
    """Unit rays within 1.2 rad of the row ahead, 0.5 to 40 deg below the horizon."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-1.2, 1.2, n) + HILLY.heading
    dep = np.radians(rng.uniform(0.5, 40.0, n))
    return np.column_stack([np.cos(dep) * np.cos(az), np.cos(dep) * np.sin(az), -np.sin(dep)])


def test_height_matches_the_independent_formula():
    x, y = np.meshgrid(np.linspace(-3, 12, 31), np.linspace(-4, 4, 17))
    np.testing.assert_allclose(
        HILLY.height_at(x.ravel(), y.ravel()), height(HILLY, x.ravel(), y.ravel()), atol=1e-12
    )
    assert HILLY.height_at(np.array([0.2]), np.array([-0.3]))[0] == 0.0


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_rays_meet_the_terrain_where_a_ray_march_does(dtype):
    # Rays from a camera 0.9 m up looking ahead and down, 0.5 to 40 deg below the horizon.
    rays = ahead_rays(7, 3000)
    origin = np.array([0.5, -0.1, 0.9])
    want = march(HILLY, origin, rays)
    got = HILLY.intersect(origin, *(rays[:, i].astype(dtype) for i in range(3)))
    assert got.dtype == dtype
    # Hits are looked for within the span (the look-ahead); beyond it they are misses.
    near = np.isfinite(want) & in_span(HILLY, origin, rays, np.nan_to_num(want))
    assert near.sum() > 1500
    # A ray tangent to a crest (dipping < 1 mm under it) may be missed: at most 1 in 1000.
    assert np.isfinite(got[near]).mean() >= 0.999
    near &= np.isfinite(got)
    err = np.abs(got[near].astype(np.float64) - want[near])
    # 1 mm at 10 m: float32 rays carry ~1e-7 relative error, far below it.
    assert err.max() < 1e-4
    assert np.isnan(got[~near]).all()


def test_a_lifted_surface_is_met_where_a_lowered_camera_meets_the_ground():
    # The surface raised by c seen from o is the ground seen from o - c e_z: one ray
    # polynomial, two constant terms, against two independent marches.
    rays = ahead_rays(11, 2000)
    origin = np.array([0.5, -0.1, 0.9])
    parts = [rays[:, i].astype(np.float32) for i in range(3)]
    ground, top = HILLY.intersect_lifted(origin, *parts, (0.0, 0.3))
    np.testing.assert_array_equal(ground, HILLY.intersect(origin, *parts))
    lowered = origin - np.array([0.0, 0.0, 0.3])
    for got, o in ((ground, origin), (top, lowered)):
        want = march(HILLY, o, rays)
        near = np.isfinite(want) & in_span(HILLY, o, rays, np.nan_to_num(want))
        assert near.sum() > 1000
        assert np.isfinite(got[near]).mean() >= 0.999
        near &= np.isfinite(got)
        assert np.abs(got[near].astype(np.float64) - want[near]).max() < 1e-4
    both = np.isfinite(ground) & np.isfinite(top)
    assert (top[both] < ground[both]).all()  # the top is met first


def test_rays_up_a_valley_meet_ground_the_tangent_plane_misses():
    # The ground rises ahead (concave up): rays above the tangent plane still meet it.
    valley = Terrain((0.0, 0.0), 0.0, (0.0, 0.0, 0.02), (0.0,), (-1.0, 30.0))
    dep = np.radians(np.linspace(-3.0, 2.0, 40))  # some rays look above the horizon
    rays = np.column_stack([np.cos(dep), np.zeros_like(dep), -np.sin(dep)])
    origin = np.array([0.0, 0.0, 0.9])
    want = march(valley, origin, rays, t_max=60.0)
    got = valley.intersect(origin, rays[:, 0], rays[:, 1], rays[:, 2])
    assert np.isfinite(want[dep < 0]).all()  # upward rays meet the rising ground
    np.testing.assert_allclose(got, want, atol=1e-5, equal_nan=True)


def test_hits_of_rays_in_another_frame_are_the_rotated_rays_hits():
    # The projector hands the kernel its reference-frame rays and the rotation into the
    # ground frame (folded into the coefficients): the same hits as rotating them first.
    R = Rigid.from_xyz_rpy([0, 0, 0], [0.07, -0.05, 0.4]).rotation
    ground = ahead_rays(5, 2000)
    ref = ground @ R  # each row r_ref = R^T r_ground
    origin = np.array([0.5, -0.1, 0.9])
    want = march(HILLY, origin, ground)
    near = np.isfinite(want) & in_span(HILLY, origin, ground, np.nan_to_num(want))
    for dtype, tol in ((np.float64, 1e-9), (np.float32, 1e-5)):
        parts = tuple(ref[:, i].astype(dtype) for i in range(3))
        out = (np.empty(len(ref), dtype), np.empty(len(ref), dtype))
        HILLY.hit_offsets(origin, R, parts, out)
        t = HILLY.intersect(origin, *(ground[:, i] for i in range(3)))
        np.testing.assert_allclose(out[0], t * ground[:, 0], atol=tol, equal_nan=True)
        np.testing.assert_allclose(out[1], t * ground[:, 1], atol=tol, equal_nan=True)
        assert np.isfinite(out[0][near]).mean() >= 0.999
        ok = near & np.isfinite(out[0])
        assert np.abs(out[0][ok] - want[ok] * ground[ok, 0]).max() < 1e-4


def test_a_surface_of_high_degree_is_met_where_a_ray_march_does():
    # A quintic profile and a quadratic cross-slope: F of degree 5, above the vectorised
    # pass's, so every ray takes the per-ray Newton and bracketed path.
    wavy = Terrain(
        (0.2, -0.3), math.radians(-15.0), (0.0, 0.05, -0.01, 0.002, -2e-4, 6e-6), (0.02, 0.0, 5e-4),
        (-1.0, 6.0),
    )  # fmt: skip
    rays = ahead_rays(13, 2000)
    origin = np.array([0.5, -0.1, 0.9])
    want = march(wavy, origin, rays)
    got = wavy.intersect(origin, *(rays[:, i].astype(np.float32) for i in range(3)))
    hits = np.isfinite(want) & in_span(wavy, origin, rays, np.nan_to_num(want))
    assert hits.sum() > 1000
    assert np.isfinite(got[hits]).mean() >= 0.999
    near = hits & np.isfinite(got)
    assert np.abs(got[near] - want[near]).max() < 1e-4
    assert np.isnan(got[~hits]).all()


def test_a_sloped_plane_is_met_where_the_plane_formula_says():
    plane = Terrain.plane(slope=0.05, cross=-0.03)
    rng = np.random.default_rng(3)
    rays = rng.normal(size=(500, 3))
    rays[:, 2] = -np.abs(rays[:, 2]) - 0.2
    o = np.array([0.1, 0.2, 0.9])
    normal = np.array([-0.05, 0.03, 1.0])
    want = -(o @ normal) / (rays @ normal)
    got = plane.intersect(o, rays[:, 0], rays[:, 1], rays[:, 2])
    np.testing.assert_allclose(got, want, rtol=1e-9)


def pixel_truth(camera, T, terrain, labeller):
    """Labels by the ray march: each pixel's float64 ray, marched to the terrain, labelled."""
    rays = camera.pixel_to_ray(pixel_grid(camera.width, camera.height))
    M = T.matrix()
    d = rays @ M[:3, :3].T
    ok = np.isfinite(d[:, 0]) & (d[:, 2] < 0.3)
    t = np.full(len(d), np.nan)
    t[ok] = march(terrain, M[:3, 3], d[ok], t_max=30.0, step=0.02)
    xy = M[:3, 3][:2] + t[:, None] * d[:, :2]
    return labeller.label(xy).reshape(camera.height, camera.width)


@pytest.mark.parametrize(
    "T_ground_base",
    [planar_pose(0.0, 0.1, math.radians(8.0)), Rigid.from_xyz_rpy([0, 0, 0], [0.05, -0.04, 0.1])],
    ids=["level", "tilted"],
)
@pytest.mark.parametrize(
    "camera",
    [
        OcamCamera.fit_equidistant(160, 120, 190.0),
        PinholeCamera.from_fov(160, 120, math.radians(100.0)),
    ],
    ids=["fisheye", "pinhole"],
)
def test_masks_on_terrain_match_the_ray_march(camera, T_ground_base):
    terrain = Terrain((0.0, 0.1), 0.0, (0.0, 0.08, -0.02, 0.0012), (0.04, 0.01), (-1.0, 6.0))
    T = T_ground_base @ MOUNT
    mask = Projector(camera, MOUNT).label(T, ROWS, terrain=terrain)
    want = pixel_truth(camera, T, terrain, ROWS)
    flat = Projector(camera, MOUNT).label(T, ROWS)
    assert np.mean(mask == want) >= 0.999
    assert np.count_nonzero(want == CROP) > 300
    assert np.count_nonzero(want == LANE) > 300
    # The terrain moves labels: the plane's mask is not the truth.
    assert np.mean(flat != want) > 0.01
    assert np.count_nonzero((mask == BACKGROUND) != (want == BACKGROUND)) <= 0.001 * mask.size


def test_a_flat_terrain_labels_as_the_plane():
    camera = OcamCamera.fit_equidistant(160, 120, 190.0)
    T = Rigid.from_xyz_rpy([0, 0.05, 0], [0.03, -0.02, 0.05]) @ MOUNT
    projector = Projector(camera, MOUNT)
    plane = projector.label(T, ROWS)
    level = Terrain((0.0, 0.0), 0.3, (0.0, 1e-12), (0.0,), (-3.0, 8.0))
    assert np.mean(projector.label(T, ROWS, terrain=level) == plane) >= 0.9999
    np.testing.assert_array_equal(projector.label(T, ROWS, terrain=Terrain.plane()), plane)


def test_ground_t_is_the_plane_or_the_terrain():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(500, 3))
    d[:5, 2] = (0.0, 1e-12, -1e-12, 0.3, -0.3)  # level, barely up, barely down, up, down
    origin = np.array([0.2, -0.1, 0.9])
    t = ground_t(None, origin, d[:, 0], d[:, 1], d[:, 2])
    down = d[:, 2] < -1e-9
    np.testing.assert_allclose(origin[2] + t[down] * d[down, 2], 0.0, atol=1e-12)
    assert np.isnan(t[~down]).all()
    assert down.sum() > 200
    want = np.asarray(HILLY.intersect(origin, d[:, 0], d[:, 1], d[:, 2]), np.float64)
    np.testing.assert_array_equal(ground_t(HILLY, origin, d[:, 0], d[:, 1], d[:, 2]), want)
    assert np.isfinite(want).any()
    assert not np.allclose(want[down], t[down], equal_nan=True)
