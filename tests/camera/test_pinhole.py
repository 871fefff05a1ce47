import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autolabel.camera import CameraModel, PinholeCamera, pixel_grid
from autolabel.errors import CameraError

W, H = 640, 480
FX, FY, CX, CY = 500.0, 510.0, 320.3, 240.7
K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])
MODELS = [
    ("none", ()),
    ("plumb_bob", (-0.28, 0.07, 0.001, -0.0005)),
    ("plumb_bob", (-0.1, 0.01, 0.002, 0.001, -0.001)),
    ("rational_polynomial", (0.5, -0.1, 0.001, 0.002, 0.01, 0.8, -0.05, 0.02)),
    ("equidistant", (-0.01, 0.02, -0.01, 0.002)),
]


def opencv_project(model, coeffs, rays):
    if model == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(
            rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, np.array(coeffs)
        )
    else:
        d = np.array(coeffs) if coeffs else np.zeros(5)
        uv, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, d)
    return uv.reshape(-1, 2)


def angle_between(a, b):
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))


@pytest.mark.parametrize(("model", "coeffs"), MODELS)
def test_projection_matches_opencv(model, coeffs):
    cam = PinholeCamera(FX, FY, CX, CY, W, H, model, coeffs)
    rng = np.random.default_rng(0)
    rays = np.column_stack([rng.uniform(-0.9, 0.9, (3000, 2)), np.ones(3000)]) * rng.uniform(
        0.1, 10, (3000, 1)
    )
    ours = cam.ray_to_pixel(rays)
    ok = np.isfinite(ours[:, 0])
    assert ok.sum() > 1000
    assert np.abs(ours[ok] - opencv_project(model, coeffs, rays[ok])).max() <= 1e-6


@pytest.mark.parametrize(("model", "coeffs"), MODELS)
def test_round_trip_every_pixel(model, coeffs):
    cam = PinholeCamera(FX, FY, CX, CY, W, H, model, coeffs)
    assert isinstance(cam, CameraModel)
    uv = pixel_grid(W, H)
    rays = cam.pixel_to_ray(uv)
    assert np.isfinite(rays).all()  # these lenses invert over the whole image
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-15)
    assert np.abs(cam.ray_to_pixel(rays) - uv).max() <= 1e-6


def test_undistortion_matches_opencv_iterative():
    coeffs = (-0.1, 0.01, 0.002, 0.001, -0.001)
    cam = PinholeCamera(FX, FY, CX, CY, W, H, "plumb_bob", coeffs)
    uv = np.random.default_rng(1).uniform(0, [W - 1, H - 1], (500, 2))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, np.array(coeffs), criteria=crit)
    ref = np.column_stack([xy.reshape(-1, 2), np.ones(500)])
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert angle_between(cam.pixel_to_ray(uv), ref).max() <= 1e-10


def test_behind_and_outside_are_nan():
    cam = PinholeCamera(FX, FY, CX, CY, W, H, "plumb_bob", (-0.1, 0.01, 0, 0, 0))
    rays = np.array([[0, 0, -1.0], [0.1, 0, 0.0], [0, 0, 0.0], [5.0, 0, 1.0], [np.nan, 0, 1]])
    assert np.isnan(cam.ray_to_pixel(rays)).all()
    pixels = np.array([[-0.6, 10.0], [10.0, H - 0.4], [np.nan, 1.0]])
    assert np.isnan(cam.pixel_to_ray(pixels)).all()
    edges = np.array([[-0.5, -0.5], [W - 0.5, H - 0.5]])
    assert np.isfinite(cam.pixel_to_ray(edges)).all()


def test_equidistant_images_beyond_90_deg():
    cam = PinholeCamera(150.0, 150.0, 319.5, 239.5, W, H, "equidistant", (0.0, 0.0, 0.0, 0.0))
    a = math.radians(100)
    uv = cam.ray_to_pixel(np.array([[math.sin(a), 0.0, math.cos(a)]]))
    np.testing.assert_allclose(uv, [[319.5 + 150 * a, 239.5]], atol=1e-9)  # r = f * theta
    back = cam.pixel_to_ray(uv)
    assert angle_between(back, np.array([[math.sin(a), 0.0, math.cos(a)]]))[0] <= 1e-12


def test_fold_over_is_outside_the_valid_region():
    # r_d = r (1 - 0.5 r^2) peaks at r = 0.816 (39 deg): beyond, rays fold back into the image.
    cam = PinholeCamera(200.0, 200.0, 319.5, 239.5, W, H, "plumb_bob", (-0.5, 0, 0, 0, 0))
    assert math.degrees(cam.incidence_limit) < math.degrees(math.atan(math.sqrt(1 / 1.5)))
    far = np.array([[1.2, 0.0, 1.0]])  # cv2 puts this inside the image, folded back
    assert np.isfinite(opencv_project("plumb_bob", (-0.5, 0, 0, 0, 0), far)).all()
    assert np.isnan(cam.ray_to_pixel(far)).all()
    rays = cam.pixel_to_ray(pixel_grid(W, H))
    ok = np.isfinite(rays[:, 0])
    assert 0 < ok.sum() < W * H  # corners lie beyond the fold
    assert np.abs(cam.ray_to_pixel(rays[ok]) - pixel_grid(W, H)[ok]).max() <= 1e-6


def test_max_incidence_limits_both_ways():
    cam = PinholeCamera(FX, FY, CX, CY, W, H, max_incidence=math.radians(20))
    rays = cam.pixel_to_ray(pixel_grid(W, H))
    assert np.nanmax(np.arccos(rays[:, 2])) <= math.radians(20) + 1e-9
    a = math.radians(21)
    assert np.isnan(cam.ray_to_pixel(np.array([[math.sin(a), 0, math.cos(a)]]))).all()


def test_from_fov():
    cam = PinholeCamera.from_fov(400, 300, math.radians(90))
    assert (cam.cx, cam.cy) == (199.5, 149.5)
    assert cam.fx == cam.fy == pytest.approx(200.0)
    left, right = cam.pixel_to_ray(np.array([[-0.5, 149.5], [399.5, 149.5]]))
    assert math.degrees(math.acos(left @ right)) == pytest.approx(90.0, abs=1e-9)
    with pytest.raises(CameraError, match=r"must be in \(0, 180\) deg"):
        PinholeCamera.from_fov(400, 300, math.pi)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((0.0, 1.0, 1.0, 1.0, 10, 10), r"focal length must be > 0, got fx=0.0"),
        ((1.0, 1.0, 1.0, 1.0, 0, 10), "image size must be positive"),
        ((1.0, 1.0, 1.0, 1.0, 10, 10, "plumb_bob", (0.1, 0.2, 0.3)), "plumb_bob takes 4 or 5"),
        ((1.0, 1.0, 1.0, 1.0, 10, 10, "equidistant", (0.1,) * 5), "equidistant takes 4"),
        ((1.0, 1.0, 1.0, 1.0, 10, 10, "kannala"), "unknown distortion model 'kannala'"),
        ((1.0, 1.0, math.inf, 1.0, 10, 10), "finite"),
    ],
)
def test_bad_models_are_refused(args, message):
    with pytest.raises(CameraError, match=message):
        PinholeCamera(*args)


def radial_distorted(cam, theta):
    """The distorted radius at incidence theta, radial terms only (OpenCV's formulas)."""
    c = cam.coeffs
    if cam.model == "equidistant":
        return theta * (1 + c[0] * theta**2 + c[1] * theta**4 + c[2] * theta**6 + c[3] * theta**8)
    r2 = math.tan(min(theta, math.radians(89.9))) ** 2
    num = 1 + c[0] * r2 + c[1] * r2**2 + c[4] * r2**3
    den = 1 + (c[5] * r2 + c[6] * r2**2 + c[7] * r2**3 if len(c) == 8 else 0)
    return math.sqrt(r2) * num / den


@st.composite
def distorted(draw):
    k1 = draw(st.floats(-0.3, 0.3))
    k2 = draw(st.floats(-0.05, 0.05))
    p1, p2 = draw(st.floats(-2e-3, 2e-3)), draw(st.floats(-2e-3, 2e-3))
    k3 = draw(st.floats(-0.01, 0.01))
    f = draw(st.floats(250.0, 900.0))
    w, h = draw(st.integers(32, 800)), draw(st.integers(32, 600))
    cx, cy = (w - 1) / 2 + draw(st.floats(-10, 10)), (h - 1) / 2 + draw(st.floats(-10, 10))
    model = draw(st.sampled_from(["plumb_bob", "rational_polynomial", "equidistant"]))
    if model == "plumb_bob":
        coeffs = (k1, k2, p1, p2, k3)
    elif model == "rational_polynomial":
        coeffs = (k1, k2, p1, p2, k3, draw(st.floats(-0.1, 0.3)), 0.0, 0.0)
    else:
        coeffs = (k1 / 10, k2, k3, 0.0)
    return PinholeCamera(f, f * draw(st.floats(0.95, 1.05)), cx, cy, w, h, model, coeffs)


@settings(max_examples=40, deadline=None)
@given(cam=distorted(), seed=st.integers(0, 2**32 - 1))
def test_property_round_trip_and_opencv(cam, seed):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-0.5, [cam.width - 0.5, cam.height - 0.5], (1000, 2))
    rays = cam.pixel_to_ray(uv)
    ok = np.isfinite(rays[:, 0])
    assert np.abs(cam.ray_to_pixel(rays[ok]) - uv[ok]).max(initial=0) <= 1e-6
    # Only pixels beyond the fold-over (radially, with slack for tangential terms) are NaN.
    rd = np.hypot((uv[:, 0] - cam.cx) / cam.fx, (uv[:, 1] - cam.cy) / cam.fy)
    assert (rd[~ok] >= 0.98 * radial_distorted(cam, cam.incidence_limit)).all()
    k = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    front = rays[ok][rays[ok][:, 2] > 1e-3]
    if cam.model == "equidistant":
        ref, _ = cv2.fisheye.projectPoints(
            front.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, np.array(cam.coeffs)
        )
    else:
        ref, _ = cv2.projectPoints(front, np.zeros(3), np.zeros(3), k, np.array(cam.coeffs))
    assert np.abs(cam.ray_to_pixel(front) - ref.reshape(-1, 2)).max(initial=0) <= 1e-6
