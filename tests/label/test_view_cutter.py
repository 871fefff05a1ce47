import math

import numpy as np
import pytest

from autolabel.camera import OcamCamera, PinholeCamera
from autolabel.errors import ViewError
from autolabel.field.ground import BACKGROUND, CROP, LANE, StraightRows, planar_pose
from autolabel.label.views import StereoTable, View, ViewCutter, angle_class, row_angle, view_camera
from autolabel.transform import camera_mount

MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.5, 0.0]))
ROWS = StraightRows(1.25, 0.6125, 1, 5.0)
VIEWS = [
    View(0.0, 0.0, 0.0),
    View(math.radians(27), math.radians(10), 0.0),
    View(math.radians(-40), math.radians(-5), math.radians(8)),
    View(math.radians(75), math.radians(20), 0.0),  # partly outside the image circle
    View(math.radians(5), math.radians(3), math.radians(-4), "camera"),
]


@pytest.fixture(scope="module")
def fisheye():
    return OcamCamera.fit_equidistant(400, 300, 190.0)


@pytest.fixture(scope="module")
def table(fisheye):
    return StereoTable(fisheye)


def view_rays(camera):
    """Unit rays of every pixel of an ideal pinhole, straight from K (float64)."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
    r = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1)
    return (r / np.linalg.norm(r, axis=-1, keepdims=True)).reshape(-1, 3)


def predicted(cutter, view):
    """Fisheye pixel of every view pixel: the camera model on independently rotated rays."""
    R = MOUNT.rotation.T @ cutter.T_base_view(view).rotation
    return cutter.fisheye.ray_to_pixel(view_rays(cutter.camera) @ R.T)


@pytest.mark.parametrize("exact", [False, True], ids=["table", "exact"])
@pytest.mark.parametrize("view", VIEWS, ids=lambda v: f"{v.yaw:.2f},{v.pitch:.2f},{v.roll:.2f}")
def test_coordinate_image_gives_predicted_fisheye_pixels(fisheye, table, view, exact):
    cutter = ViewCutter(fisheye, MOUNT, 96, 72, math.radians(70), exact=exact, table=table)
    u, v = np.meshgrid(np.arange(400, dtype=np.float32), np.arange(300, dtype=np.float32))
    coords = np.stack([u, v], axis=-1)  # a frame whose pixels hold their own coordinates
    maps, valid = cutter.map(view)
    seen = cutter.image(coords, maps).reshape(-1, 2)
    want = predicted(cutter, view)
    np.testing.assert_array_equal(valid.reshape(-1), np.isfinite(want[:, 0]))
    inside = (
        np.isfinite(want[:, 0]) & (want >= 0).all(1) & (want[:, 0] <= 399) & (want[:, 1] <= 299)
    )
    assert inside.sum() > 1000
    assert np.abs(seen[inside] - want[inside]).max() <= 0.1
    assert not seen[~valid.reshape(-1)].any()  # black outside the image circle


def test_straight_view_of_a_pinhole_is_a_crop():
    source = PinholeCamera(500.0, 500.0, 319.5, 239.5, 640, 480)
    mount = camera_mount([0.2, 0.0, 1.0], [0.0, 0.0, 0.0])
    frame = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    for exact in (False, True):
        cutter = ViewCutter(source, mount, 320, 240, 2 * math.atan(160 / 500.0), exact=exact)
        maps, valid = cutter.map(View())
        assert valid.all()
        np.testing.assert_array_equal(cutter.image(frame, maps), frame[120:360, 160:480])


def test_orientation_signs(fisheye, table):
    cutter = ViewCutter(fisheye, MOUNT, 64, 48, math.radians(60), table=table)
    axis = lambda v: cutter.T_base_view(v).rotation[:, 2]  # noqa: E731
    right = lambda v: cutter.T_base_view(v).rotation[:, 0]  # noqa: E731
    np.testing.assert_allclose(axis(View()), [1, 0, 0], atol=1e-12)
    assert axis(View(yaw=0.3))[1] > 0.29  # positive yaw looks left
    assert axis(View(pitch=0.2))[2] < -0.19  # positive pitch looks down
    assert right(View(roll=0.2))[2] < -0.19  # positive roll lowers the right side
    np.testing.assert_allclose(
        cutter.T_base_view(View(relative_to="camera")).rotation, MOUNT.rotation
    )
    np.testing.assert_allclose(cutter.T_base_view(View()).translation, MOUNT.translation)


def render_truth(cutter, view, T_ground_base, labeller):
    """Labels of a view rendered independently in float64, 0 where the fisheye is blind."""
    T = (T_ground_base @ cutter.T_base_view(view)).matrix()
    d = view_rays(cutter.camera) @ T[:3, :3].T
    xy = np.full((len(d), 2), np.nan)
    down = d[:, 2] < 0
    xy[down] = T[:2, 3] + (-T[2, 3] / d[down, 2])[:, None] * d[down, :2]
    labels = labeller.label(xy)
    labels[~np.isfinite(predicted(cutter, view)[:, 0])] = BACKGROUND
    return labels.reshape(cutter.camera.height, cutter.camera.width)


@pytest.mark.parametrize("view", VIEWS, ids=lambda v: f"{v.yaw:.2f},{v.pitch:.2f},{v.roll:.2f}")
def test_view_masks_equal_rendered_truth(fisheye, table, view):
    cutter = ViewCutter(fisheye, MOUNT, 160, 120, math.radians(80), table=table)
    T_gb = planar_pose(0.0, 0.15, math.radians(-7))
    _, valid = cutter.map(view)
    mask = cutter.mask(view, T_gb, ROWS, valid)
    truth = render_truth(cutter, view, T_gb, ROWS)
    for k in (BACKGROUND, CROP, LANE):
        union = np.count_nonzero((mask == k) | (truth == k))
        if union:
            assert np.count_nonzero((mask == k) & (truth == k)) / union >= 0.999


def test_view_image_and_mask_line_up(fisheye, table):
    """The remapped image of a labelled fisheye frame shows the rows where the mask has them."""
    from autolabel.label.project import label_image

    T_gb = planar_pose(0.0, -0.1, math.radians(4))
    frame = label_image(fisheye, T_gb @ MOUNT, ROWS).astype(np.float32) * 100
    cutter = ViewCutter(fisheye, MOUNT, 160, 120, math.radians(70), table=table)
    view = View(math.radians(15), math.radians(12), 0.0)
    maps, valid = cutter.map(view)
    seen = np.rint(cutter.image(frame, maps) / 100).astype(np.uint8)
    mask = cutter.mask(view, T_gb, ROWS, valid)
    assert np.count_nonzero(mask == CROP) > 2000
    assert np.mean(seen == mask) > 0.98


def crop_centre(mask, rows):
    cols = np.arange(mask.shape[1])
    return np.mean([cols[mask[r] == CROP].mean() for r in rows])


@pytest.mark.parametrize(
    ("heading_deg", "yaw_deg", "want"),
    [(10.0, 0.0, -10.0), (-8.0, 0.0, 8.0), (10.0, -20.0, 10.0), (0.0, 15.0, -15.0)],
)
def test_row_angle_sign_matches_the_image(fisheye, table, heading_deg, yaw_deg, want):
    cutter = ViewCutter(fisheye, MOUNT, 160, 120, math.radians(60), table=table)
    he = math.radians(heading_deg)
    # The camera right above the row: in the image the row runs from below the centre to its
    # vanishing point, which lies on the side the row angle says.
    lateral = -(0.4 * math.sin(he) + 0.033 * math.cos(he))
    T_gb = planar_pose(0.0, lateral, he)
    view = View(math.radians(yaw_deg), math.radians(25), 0.0)
    angle = math.degrees(row_angle(T_gb @ cutter.T_base_view(view)))
    assert angle == pytest.approx(want, abs=1e-9)
    _, valid = cutter.map(view)
    mask = cutter.mask(view, T_gb, StraightRows(1.25, 0.6125, 0, 6.0), valid)
    far, near = crop_centre(mask, range(50, 60)), crop_centre(mask, range(105, 115))
    # Positive: the row runs to the left as it recedes (up the image).
    assert np.sign(near - far) == np.sign(want)


def test_row_angle_looking_straight_down_is_nan(fisheye, table):
    cutter = ViewCutter(fisheye, MOUNT, 16, 12, math.radians(60), table=table)
    assert math.isnan(row_angle(cutter.T_base_view(View(pitch=math.pi / 2))))


def test_angle_class():
    assert [angle_class(a, (-5, 5)) for a in (-6, -5, 0, 5, 6)] == [
        "right",
        "straight",
        "straight",
        "straight",
        "left",
    ]
    assert angle_class(math.nan, (-5, 5)) is None


def test_table_nodes_are_the_inverse_stereographic_rays_whatever_the_blocks(
    fisheye, table, monkeypatch
):
    import autolabel.label.views as views

    # Node (i, j) holds the pixel of the ray at (p, q) = (t[j], t[i]), computed in one go.
    t = np.linspace(-table.extent, table.extent, table.size)
    p, q = np.meshgrid(t, t)
    s2 = p * p + q * q
    rays = np.stack([2 * p, 2 * q, 1 - s2], axis=-1).reshape(-1, 3) / (1 + s2).reshape(-1, 1)
    uv = fisheye.ray_to_pixel(rays)
    uv[~np.isfinite(uv).all(axis=1)] = -1.0e6
    want = uv.reshape(table.size, table.size, 2).astype(np.float32)
    assert (want[..., 0] == -1.0e6).any()
    assert (want[..., 0] > 0).any()
    np.testing.assert_array_equal(table.table, want)
    monkeypatch.setattr(views, "_TABLE_BLOCK", 3 * table.size + 5)  # 3 rows a block, a rest
    small = StereoTable(fisheye)
    assert (small.extent, small.size) == (table.extent, table.size)
    np.testing.assert_array_equal(small.table, want)


def test_table_validity_matches_exact(fisheye, table):
    a = ViewCutter(fisheye, MOUNT, 120, 90, math.radians(120), table=table)
    b = ViewCutter(fisheye, MOUNT, 120, 90, math.radians(120), exact=True)
    view = View(math.radians(80), math.radians(-10), 0.0)
    (ma, va), (mb, vb) = a.map(view), b.map(view)
    assert 0.2 < va.mean() < 0.95
    np.testing.assert_array_equal(va, vb)
    assert np.abs(ma[va] - mb[vb]).max() < 0.05


@pytest.mark.parametrize(
    ("size", "fov", "message"),
    [
        ((64, 48), math.pi, r"view field of view 180 deg: a pinhole view needs 0 < fov < 180"),
        ((64, 48), 0.0, "needs 0 < fov < 180"),
        ((0, 48), 1.0, "view size 0x48: width and height must be > 0"),
    ],
)
def test_bad_view_camera(size, fov, message):
    with pytest.raises(ViewError, match=message):
        view_camera(*size, fov)


def test_bad_relative_to():
    with pytest.raises(ViewError, match="relative_to must be 'base' or 'camera', got 'world'"):
        View(relative_to="world")


def test_frame_size_must_match(fisheye, table):
    cutter = ViewCutter(fisheye, MOUNT, 16, 12, 1.0, table=table)
    maps, _ = cutter.map(View())
    with pytest.raises(ViewError, match="frame is 10x10 px but the camera model is 400x300"):
        cutter.image(np.zeros((10, 10, 3), np.uint8), maps)
