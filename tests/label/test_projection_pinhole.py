import math

import cv2
import numpy as np

from autolabel.camera import PinholeCamera, load_camera
from autolabel.field.ground import BACKGROUND, CROP, LANE, StraightRows, planar_pose
from autolabel.label.project import Projector, label_image
from autolabel.transform import Rigid, camera_mount

ROWS = StraightRows(lane_spacing=1.25, crop_width=0.6125, rows_each_side=1, extent=5.0)


def test_straight_down_on_stripes_is_exact():
    # Looking straight down from h: image right is the robot's right (-y), image down is -x,
    # so pixel (u, v) sees ground x = x0 - h (v - cy) / f, y = y0 - h (u - cx) / f.
    cam = PinholeCamera.from_fov(641, 401, math.radians(90.0))
    f, h, x0, y0 = cam.fx, 1.5, 2.5, 0.13
    T = planar_pose(x0, y0, 0.0) @ camera_mount([0.0, 0.0, h], [0.0, math.pi / 2, 0.0])
    u, v = np.meshgrid(np.arange(641.0), np.arange(401.0))
    x = x0 - h * (v - cam.cy) / f
    y = y0 - h * (u - cam.cx) / f
    edges = np.array([-1.25, 0.0, 1.25])[:, None] + np.array([-1, 1])[None, :] * 0.30625
    edges = np.concatenate([edges.ravel(), [-1.25, 1.25]])
    # No pixel centre within 0.1 mm of an edge, so exact means exact.
    assert np.abs(y.reshape(-1, 1) - edges).min() > 1e-4
    want = ROWS.label(np.stack([x.ravel(), y.ravel()], axis=1)).reshape(401, 641)
    got = Projector(cam).label(T, ROWS)
    np.testing.assert_array_equal(got, want)
    # Stripes: every column holds one label, and all three appear.
    assert (got == got[:1]).all()
    assert set(np.unique(got)) == {BACKGROUND, CROP, LANE}


def test_pinhole_plane_path_equals_ray_path():
    cam = PinholeCamera.from_fov(320, 240, math.radians(70.0))
    distorted = PinholeCamera(
        cam.fx, cam.fy, cam.cx, cam.cy, 320, 240, "plumb_bob", (1e-12, 0, 0, 0)
    )
    for T_gb in (planar_pose(0.1, 0.2, 0.3), Rigid.from_xyz_rpy([0, 0.1, 0], [0.05, -0.04, 0.2])):
        T = T_gb @ camera_mount([0.2, 0.0, 1.0], [0.0, 0.35, 0.0])
        a = Projector(cam).label(T, ROWS)
        b = Projector(distorted).label(T, ROWS)  # not ideal: takes the ray grid path
        assert np.count_nonzero(a != b) <= 3
        assert np.count_nonzero(a == CROP) > 1000


def test_pinhole_looking_up_sees_nothing():
    cam = PinholeCamera.from_fov(64, 48, math.radians(60.0))
    T = camera_mount([0.0, 0.0, 1.0], [0.0, -0.6, 0.0])
    assert not label_image(cam, T, ROWS).any()


def test_sintef_overlay_puts_rows_on_the_plants(shared_data):
    """The original demo's image and parameters: crop labels must land on the green rows."""
    folder = shared_data / "sintef"
    cam = load_camera(folder / "realsense_model.xml")
    image = cv2.imread(str(folder / "straight.png")).astype(np.float64)
    b, g, r = image[..., 0], image[..., 1], image[..., 2]
    green = (2 * g - r - b) > 20  # excess green: plants, not straw

    def fractions(lateral):
        T = planar_pose(0.0, lateral, 0.0) @ camera_mount(
            [0, 0.033, 0.9], np.radians([0, 22.15, 0])
        )
        mask = label_image(cam, T, StraightRows(1.25, 0.49 * 1.25, 1, 5.0))
        return green[mask == CROP].mean(), green[mask == LANE].mean()

    crop, lane = fractions(0.0)
    assert crop > 0.35
    assert lane < 0.015
    assert crop > 25 * lane
    # The fit is sharp: 10 cm sideways already mixes plants into the lanes.
    for shifted in (fractions(0.1), fractions(-0.1)):
        assert shifted[0] < crop
        assert shifted[1] > 2 * lane
