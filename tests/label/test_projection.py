import numpy as np
import pytest

from autolabel.camera.base import pixel_grid
from autolabel.camera.ocam import OcamCamera
from autolabel.errors import ProjectError
from autolabel.field.ground import BACKGROUND, CROP, LANE, StraightRows, planar_pose
from autolabel.label.project import Projector, RayGrid, label_fractions, label_image
from autolabel.transform import Rigid, camera_mount

ROWS = StraightRows(lane_spacing=1.25, crop_width=0.6125, rows_each_side=1, extent=5.0)
MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.5, 0.0]))


@pytest.fixture(scope="module")
def fisheye():
    return OcamCamera.fit_equidistant(320, 240, 190.0)


def truth(camera, T_ground_camera, labeller):
    """Render labels independently: float64 rays, a plain ray/plane formula, the labeller."""
    rays = camera.pixel_to_ray(pixel_grid(camera.width, camera.height))
    R, c = T_ground_camera.matrix()[:3, :3], T_ground_camera.matrix()[:3, 3]
    d = np.einsum("ij,nj->ni", R, rays)
    xy = np.full((len(d), 2), np.nan)
    down = d[:, 2] < 0
    lam = -c[2] / d[down, 2]
    xy[down] = c[:2] + lam[:, None] * d[down, :2]
    return labeller.label(xy).reshape(camera.height, camera.width)


def iou(a, b, k):
    inter = np.count_nonzero((a == k) & (b == k))
    union = np.count_nonzero((a == k) | (b == k))
    return inter / union


class Checkerboard:
    """A labeller the projector knows nothing about: 0.5 m squares of crop and lane."""

    def __init__(self, x0=0.0, y0=0.0, reach=6.0):
        self.x0, self.y0, self.reach = x0, y0, reach

    def label(self, xy):
        x, y = xy[:, 0] - self.x0, xy[:, 1] - self.y0
        with np.errstate(invalid="ignore"):
            near = np.hypot(x, y) <= self.reach
            odd = (np.floor(x / 0.5) + np.floor(y / 0.5)) % 2 == 1
        out = np.where(odd, CROP, LANE).astype(np.uint8)
        out[~near] = BACKGROUND
        return out


@pytest.mark.parametrize(
    "T_ground_base",
    [
        planar_pose(0.0, 0.0, 0.0),
        planar_pose(0.3, -0.2, np.radians(12.0)),
        Rigid.from_xyz_rpy([0.1, 0.15, 0.0], np.radians([4.0, -3.0, -8.0])),
        Rigid.from_xyz_rpy([0.0, 0.0, 0.0], np.radians([0.0, 30.0, 0.0])),
    ],
    ids=["level", "level-turned", "tilted", "nose-down"],
)
def test_fisheye_matches_rendered_truth(fisheye, T_ground_base):
    T = T_ground_base @ MOUNT
    mask = Projector(fisheye, MOUNT).label(T, ROWS)
    want = truth(fisheye, T, ROWS)
    assert mask.shape == (240, 320)
    assert mask.dtype == np.uint8
    for k in (BACKGROUND, CROP, LANE):
        assert iou(mask, want, k) >= 0.999
    assert np.count_nonzero(want == CROP) > 1000
    assert np.count_nonzero(want == LANE) > 1000


def test_generic_labeller_and_far_origin(fisheye):
    # A projected CRS: metres from an origin thousands of kilometres away.
    x0, y0 = 512_345.678, 6_543_210.987
    T = planar_pose(x0, y0, np.radians(30.0)) @ MOUNT
    board = Checkerboard(x0 + 0.1, y0 - 0.2)
    mask = Projector(fisheye, MOUNT).label(T, board)
    want = truth(fisheye, T, board)
    for k in (BACKGROUND, CROP, LANE):
        assert iou(mask, want, k) >= 0.999
    tilted = Rigid.from_xyz_rpy([x0, y0, 0.0], np.radians([2.0, 3.0, 30.0])) @ MOUNT
    for k in (BACKGROUND, CROP, LANE):
        assert iou(label_image(fisheye, tilted, board), truth(fisheye, tilted, board), k) >= 0.999


def test_background_sky_outside_circle_and_beyond_extent(fisheye):
    T = MOUNT
    mask = Projector(fisheye, MOUNT).label(T, ROWS)
    rays = fisheye.pixel_to_ray(pixel_grid(320, 240))
    invalid = ~np.isfinite(rays[:, 0])
    up = np.isfinite(rays[:, 0]) & (MOUNT.rotate(rays)[:, 2] >= 0)
    assert invalid.any()
    assert up.any()
    assert not mask.reshape(-1)[invalid | up].any()
    near = StraightRows(1.25, 0.6125, 1, extent=1.0)
    assert np.count_nonzero(label_image(fisheye, T, near)) < np.count_nonzero(mask)


def test_level_and_tilted_paths_agree(fisheye):
    level = planar_pose(0.2, 0.1, 0.3) @ MOUNT
    almost = Rigid.from_xyz_rpy([0.2, 0.1, 0.0], [1e-7, 0.0, 0.3]) @ MOUNT
    p = Projector(fisheye, MOUNT)
    a, b = p.label(level, ROWS), p.label(almost, ROWS)
    assert np.count_nonzero(a != b) <= 2


def test_label_image_reuses_rays_and_fills_out(fisheye):
    T = planar_pose(0.0, 0.3, 0.1) @ MOUNT
    first = label_image(fisheye, T, ROWS)
    again = label_image(
        fisheye, planar_pose(5.0, 0.3, 0.1) @ MOUNT, StraightRows(1.25, 0.6125, 1, 10)
    )
    assert np.array_equal(first, label_image(fisheye, T, ROWS))
    assert np.count_nonzero(again) > 0
    out = np.full((240, 320), 7, np.uint8)
    Projector(fisheye, MOUNT).label(T, ROWS, out=out)
    assert np.array_equal(out, first)


def test_resolution_does_not_move_edges():
    # Pixel centre u of the small image is pixel centre 3u + 1 of the large one.
    small = OcamCamera.fit_equidistant(160, 120, 190.0, degree=8)
    large = OcamCamera.fit_equidistant(480, 360, 190.0, degree=8)
    T = planar_pose(0.0, 0.2, np.radians(5.0)) @ MOUNT
    a = label_image(small, T, ROWS)
    b = label_image(large, T, ROWS)[1::3, 1::3]
    assert np.count_nonzero(a) > 2000
    assert np.count_nonzero(a != b) <= 2


def test_ray_grid_is_float32_with_nan_outside(fisheye):
    grid = RayGrid.of(fisheye)
    assert grid.rays.dtype == np.float32
    assert grid.rays.shape == (240 * 320, 3)
    want = fisheye.pixel_to_ray(pixel_grid(320, 240))
    np.testing.assert_array_equal(np.isnan(grid.rays), np.isnan(want))
    ok = np.isfinite(want[:, 0])
    np.testing.assert_allclose(grid.rays[ok], want[ok], atol=1e-7)
    assert 0.5 < grid.valid_fraction < 0.7


def test_label_fractions():
    mask = np.array([[0, 1, 1, 2]], np.uint8)
    assert label_fractions(mask) == (0.25, 0.5, 0.25)


def test_camera_below_ground(fisheye):
    T = Rigid.from_xyz_rpy([0, 0, -0.2], [0, 0, 0]) @ camera_mount([0, 0, 0.1], [0, 0.3, 0])
    with pytest.raises(ProjectError, match=r"camera is 0\.100 m below the ground"):
        label_image(fisheye, T, ROWS)


def test_labeller_returning_bad_shape(fisheye):
    class Bad:
        def label(self, xy):
            return np.zeros(3, np.uint8)

    with pytest.raises(ProjectError, match="labeller Bad returned shape"):
        label_image(fisheye, MOUNT, Bad())


def test_a_level_frame_hands_raster_labellers_its_footprint_with_the_same_offsets(fisheye):
    # The level path gives a raster labeller the stored footprint and the rotation
    # (LevelOffsets) instead of the offsets: the offsets it forms for its exact test are
    # `_level`'s bit for bit, and the masks are shapely's (the generic path's float64 points).
    from field_synth import FRAME, arc_xy, centreline

    from autolabel.field.fieldmap import FieldMap
    from autolabel.field.maplabel import RasterLabeller

    fmap = FieldMap.build(
        [centreline(1, arc_xy(15.0, 1.6, (5.0, 40.0)))], FRAME, lane_spacing=1.25, crop_width=0.6
    )
    projector = Projector(RayGrid.of(fisheye), MOUNT)
    phi = -np.pi / 2 + 0.8
    base = np.array([5.0, 40.0]) + 15.0 * np.array([np.cos(phi), np.sin(phi)])
    for turn in (0.0, 0.1, -0.13):
        yaw = phi + np.pi / 2 + turn
        T = planar_pose(0.0, 0.0, yaw) @ MOUNT
        R = T.rotation @ projector.R_ref_camera.T
        h = float(T.translation[2])
        n, level = projector._level_offsets(R, h)
        index = np.arange(0, n, 7)
        dx, dy = level.take(index)
        want_dx, want_dy = projector._level(R, h)[1]
        np.testing.assert_array_equal(dx, want_dx[index])
        np.testing.assert_array_equal(dy, want_dy[index])
        raster = fmap.ground(*base, yaw, geometry="map", extent=5.0).labeller
        exact = fmap.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
        assert isinstance(raster, RasterLabeller)
        mask = projector.label(T, raster)
        np.testing.assert_array_equal(mask, projector.label(T, exact))
        assert {BACKGROUND, CROP, LANE} <= set(np.unique(mask).tolist())


def test_a_frame_labels_alike_whatever_its_lookup_blocks(fisheye, monkeypatch):
    # A raster's long lookups go block by block: any block size gives the one-pass masks,
    # bit for bit, and they are shapely's (a tilted frame and a level one).
    from field_synth import FRAME, arc_xy, centreline

    import autolabel.field.maplabel as maplabel
    from autolabel.field.fieldmap import FieldMap
    from autolabel.field.maplabel import RasterLabeller

    fmap = FieldMap.build(
        [centreline(1, arc_xy(15.0, 1.6, (5.0, 40.0)))], FRAME, lane_spacing=1.25, crop_width=0.6
    )
    projector = Projector(RayGrid.of(fisheye), MOUNT)
    phi = -np.pi / 2 + 0.8
    base = np.array([5.0, 40.0]) + 15.0 * np.array([np.cos(phi), np.sin(phi)])
    yaw = phi + np.pi / 2 + 0.07
    raster = fmap.ground(*base, yaw, geometry="map", extent=5.0).labeller
    exact = fmap.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
    assert isinstance(raster, RasterLabeller)
    for rpy in ([0.04, -0.03, yaw], [0.0, 0.0, yaw]):  # tilted (Offsets), level (LevelOffsets)
        T = Rigid.from_xyz_rpy([0.0, 0.0, 0.0], rpy) @ MOUNT
        masks = []
        for points in (1 << 30, 5003, maplabel._LOOKUP_BLOCK):  # one pass, blocks and a rest
            monkeypatch.setattr(maplabel, "_LOOKUP_BLOCK", points)
            masks.append(projector.label(T, raster))
        assert {BACKGROUND, CROP, LANE} <= set(np.unique(masks[0]).tolist())
        for mask in masks[1:]:
            np.testing.assert_array_equal(mask, masks[0])
        np.testing.assert_array_equal(masks[0], projector.label(T, exact))
