import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autolabel.camera import CameraModel, OcamCamera, load_camera, pixel_grid
from autolabel.camera.ocam import fit_invpol, incidence_of_rho
from autolabel.errors import CameraError

KODAK = "ocam/kodak_pixpro_sp360_calib_results.txt"


def cam2world_published(cam, uv):
    """Scaramuzza's cam2world as published (ocam_functions.c), then OcamCalib -> optical frame."""
    out = []
    pol_desc = np.array(cam.pol[::-1])
    a = np.array([[cam.c, cam.d], [cam.e, 1.0]])
    for u, v in uv:  # one point at a time, like the C code: an independent implementation
        xp, yp = np.linalg.solve(a, [v - cam.xc, u - cam.yc])
        zp = np.polyval(pol_desc, math.hypot(xp, yp))
        m = np.array([xp, yp, zp]) / math.sqrt(xp * xp + yp * yp + zp * zp)
        out.append([m[1], m[0], -m[2]])
    return np.array(out)


def world2cam_invpol(cam, rays):
    """The C world2cam with the file's invpol (the fit the toolbox ships)."""
    out = []
    for x, y, z in rays:
        ox, oy, oz = y, x, -z  # optical -> OcamCalib frame
        norm = math.hypot(ox, oy)
        rho = np.polyval(np.array(cam.invpol[::-1]), math.atan(oz / norm))
        px, py = ox / norm * rho, oy / norm * rho
        out.append([px * cam.e + py + cam.yc, px * cam.c + py * cam.d + cam.xc])
    return np.array(out)


def angle_between(a, b):
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))


def skewed():
    """A fitted 190 deg lens with a real-looking affine and off-centre distortion centre."""
    cam = OcamCamera.fit_equidistant(320, 240, 190.0)
    return dataclasses.replace(cam, c=1.0012, d=-0.0008, e=0.0003, xc=121.3, yc=158.9)


def test_protocol_and_shapes():
    cam = OcamCamera.fit_equidistant(64, 48)
    assert isinstance(cam, CameraModel)
    assert cam.pixel_to_ray(np.zeros((0, 2))).shape == (0, 3)
    assert cam.ray_to_pixel(np.zeros((0, 3))).shape == (0, 2)
    with pytest.raises(CameraError, match=r"uv must have shape \(N, 2\)"):
        cam.pixel_to_ray(np.zeros(2))
    with pytest.raises(CameraError, match=r"rays must have shape \(N, 3\)"):
        cam.ray_to_pixel(np.zeros((4, 2)))


def test_centre_and_axis():
    cam = skewed()
    np.testing.assert_allclose(cam.ray_to_pixel(np.array([[0.0, 0.0, 2.5]])), [[158.9, 121.3]])
    np.testing.assert_allclose(cam.pixel_to_ray(np.array([[158.9, 121.3]])), [[0, 0, 1]], atol=0)


def test_rays_match_published_cam2world():
    cam = skewed()
    uv = np.random.default_rng(0).uniform([0, 0], [319, 239], size=(500, 2))
    ours = cam.pixel_to_ray(uv)
    ok = np.isfinite(ours[:, 0])
    assert ok.sum() > 250  # the image circle covers ~59% of the image
    assert angle_between(ours[ok], cam2world_published(cam, uv[ok])).max() <= 1e-12


def test_round_trip_every_pixel_beyond_180_deg():
    cam = skewed()
    uv = pixel_grid(cam.width, cam.height)
    rays = cam.pixel_to_ray(uv)
    ok = np.isfinite(rays[:, 0])
    inc = np.degrees(np.arccos(np.clip(rays[ok, 2], -1, 1)))
    assert inc.max() > 94.0  # the lens sees behind its own plane
    back = cam.ray_to_pixel(rays[ok])
    assert np.isfinite(back).all()
    assert np.abs(back - uv[ok]).max() <= 1e-6


def test_equidistant_fit_is_equidistant():
    cam = OcamCamera.fit_equidistant(640, 480, 190.0)
    assert cam.max_incidence == pytest.approx(math.radians(95))
    assert (cam.xc, cam.yc) == (239.5, 319.5)
    assert cam.pol[1] == 0.0  # no linear term, like the toolbox
    f = 240 / math.radians(95)
    rho = np.linspace(0, 240, 1000)
    assert np.abs(incidence_of_rho(np.array(cam.pol), rho) * f - rho).max() <= 0.01
    # A ray at 95 deg along +x lands on the image circle at the right edge.
    a = math.radians(95)
    uv = cam.ray_to_pixel(np.array([[math.sin(a), 0.0, math.cos(a)]]))
    np.testing.assert_allclose(uv, [[319.5 + 240, 239.5]], atol=0.01)


def test_equidistant_fit_degree_four_and_invpol():
    cam = OcamCamera.fit_equidistant(800, 600, 170.0, degree=4)
    assert len(cam.pol) == 5
    rng = np.random.default_rng(1)
    rays = rng.normal(size=(300, 3))
    uv = cam.ray_to_pixel(rays)
    ok = np.isfinite(uv[:, 0])
    assert np.abs(world2cam_invpol(cam, rays[ok]) - uv[ok]).max() <= 0.01


def test_works_without_invpol_and_ignores_a_bad_one():
    cam = skewed()
    rays = np.random.default_rng(2).normal(size=(1000, 3))
    ref = cam.ray_to_pixel(rays)
    for invpol in (None, (1.0, 2.0)):
        other = dataclasses.replace(cam, invpol=invpol)
        np.testing.assert_array_equal(other.ray_to_pixel(rays), ref)


def test_not_imaged_is_nan():
    cam = OcamCamera.fit_equidistant(320, 240, 190.0)
    a = math.radians(96)
    rays = np.array(
        [
            [0.0, 0.0, -1.0],  # straight back
            [0.0, 0.0, 0.0],  # no direction
            [math.sin(a), 0.0, math.cos(a)],  # beyond the 95 deg circle
            [np.nan, 0.0, 1.0],
        ]
    )
    assert np.isnan(cam.ray_to_pixel(rays)).all()
    pixels = np.array([[0.0, 0.0], [-0.6, 120.0], [159.5, 240.0], [np.nan, 3.0]])
    assert np.isnan(cam.pixel_to_ray(pixels)).all()
    # pixel centres at the image edge inside the circle are imaged, at -0.5 too
    assert np.isfinite(cam.pixel_to_ray(np.array([[159.5, -0.5], [159.5, 239.5]]))).all()


def test_rays_landing_outside_the_image_are_nan():
    cam = OcamCamera.fit_equidistant(640, 480, 190.0, radius=380.0)  # circle cropped top/bottom
    assert cam.max_incidence == pytest.approx(math.radians(95))
    a = math.radians(70)  # 280 px from the centre: off the image downwards, not sideways
    uv = cam.ray_to_pixel(
        np.array([[0.0, math.sin(a), math.cos(a)], [math.sin(a), 0.0, math.cos(a)]])
    )
    assert np.isnan(uv[0]).all()
    assert np.isfinite(uv[1]).all()


def test_max_incidence_is_clamped_and_honoured():
    cam = OcamCamera.fit_equidistant(320, 240, 190.0)
    narrow = dataclasses.replace(cam, max_incidence=math.radians(60))
    assert narrow.max_incidence == pytest.approx(math.radians(60))
    a = math.radians(61)
    assert np.isnan(narrow.ray_to_pixel(np.array([[math.sin(a), 0, math.cos(a)]]))).all()
    rays = narrow.pixel_to_ray(pixel_grid(320, 240))
    assert np.nanmax(np.arccos(rays[:, 2])) <= math.radians(60) + 1e-9
    wide = dataclasses.replace(cam, max_incidence=10.0)
    assert wide.max_incidence == wide.incidence_limit < math.pi


def test_derived_limit_stops_before_a_fold():
    # incidence = atan(rho / (100 + 0.01 rho^2)) peaks at rho = 100 px and then falls back.
    cam = OcamCamera((-100.0, 0.0, -0.01), 99.5, 199.5, 1.0, 0.0, 0.0, 400, 200)
    assert cam.rho_max < 100
    a = np.array(cam.pol)
    da = np.polynomial.polynomial.polyder(a)

    def slope(r):
        z, dz = np.polynomial.polynomial.polyval(r, a), np.polynomial.polynomial.polyval(r, da)
        return (r * dz - z) / (r * r + z * z)

    assert slope(cam.rho_max) == pytest.approx(0.01 * slope(0.0), rel=1e-6)
    rays = cam.pixel_to_ray(pixel_grid(400, 200))
    ok = np.isfinite(rays[:, 0])
    assert 0 < ok.sum() < 400 * 200
    assert np.abs(cam.ray_to_pixel(rays[ok]) - pixel_grid(400, 200)[ok]).max() <= 1e-6


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"pol": (0.0, 0.0, 1e-3)}, "zero focal length"),
        ({"pol": (5.0, 0.0)}, "must be negative"),
        ({"c": 0.5, "d": 1.0, "e": 0.5}, r"not invertible \(c - d\*e = 0\)"),
        ({"width": 0}, "image size must be positive"),
        ({"xc": math.nan}, "finite"),
    ],
)
def test_bad_models_are_refused(kwargs, message):
    base = {"pol": (-100.0, 0.0, 1e-3), "xc": 10.0, "yc": 10.0, "c": 1.0, "d": 0.0, "e": 0.0}
    base |= {"width": 20, "height": 20} | kwargs
    with pytest.raises(CameraError, match=message):
        OcamCamera(**base)


def test_kodak_real_calibration(shared_data):
    cam = load_camera(shared_data / KODAK)
    assert isinstance(cam, OcamCamera)
    assert cam.width == cam.height == 1440
    assert math.degrees(cam.incidence_limit) > 120  # a lens that sees far behind itself
    uv = pixel_grid(1440, 1440)
    rays = cam.pixel_to_ray(uv)
    ok = np.isfinite(rays[:, 0])
    assert ok.all()  # monotonic up to the corners: the whole image is valid
    assert np.abs(cam.ray_to_pixel(rays) - uv).max() <= 1e-6
    sample = np.random.default_rng(3).choice(len(uv), 400, replace=False)
    assert angle_between(rays[sample], cam2world_published(cam, uv[sample])).max() <= 1e-12
    # The shipped invpol is a fit: within 0.03 px of the exact inverse of pol, not exact.
    gap = np.abs(world2cam_invpol(cam, rays[sample]) - uv[sample]).max()
    assert 1e-4 < gap < 0.03


@st.composite
def ocam_models(draw):
    w = draw(st.integers(48, 400))
    h = draw(st.integers(48, 400))
    cam = OcamCamera.fit_equidistant(
        w, h, draw(st.floats(100.0, 240.0)), degree=draw(st.sampled_from([4, 6, None]))
    )
    pol = np.array(cam.pol)
    pol[2:] *= draw(st.floats(0.9, 1.1))
    return dataclasses.replace(
        cam,
        pol=tuple(pol),
        c=draw(st.floats(0.97, 1.03)),
        d=draw(st.floats(-0.02, 0.02)),
        e=draw(st.floats(-0.02, 0.02)),
        xc=cam.xc + draw(st.floats(-5, 5)),
        yc=cam.yc + draw(st.floats(-5, 5)),
        invpol=None,
    )


@settings(max_examples=40, deadline=None)
@given(cam=ocam_models(), seed=st.integers(0, 2**32 - 1))
def test_property_round_trips(cam, seed):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-0.5, [cam.width - 0.5, cam.height - 0.5], size=(2000, 2))
    rays = cam.pixel_to_ray(uv)
    ok = np.isfinite(rays[:, 0])
    assert ok.any()
    np.testing.assert_allclose(np.linalg.norm(rays[ok], axis=1), 1.0, atol=1e-15)
    assert np.abs(cam.ray_to_pixel(rays[ok]) - uv[ok]).max() <= 1e-6
    r = rng.normal(size=(2000, 3)) * rng.uniform(1e-3, 1e3)
    px = cam.ray_to_pixel(r)
    imaged = np.isfinite(px[:, 0])
    r_unit = r / np.linalg.norm(r, axis=1, keepdims=True)
    assert angle_between(cam.pixel_to_ray(px[imaged]), r_unit[imaged]).max() <= 1e-9
    inc = np.arccos(np.clip(r_unit[:, 2], -1, 1))
    assert not imaged[inc > cam.max_incidence + 1e-9].any()


def test_fit_invpol_matches_the_toolbox_tolerance():
    cam = skewed()
    invpol = fit_invpol(cam, tol_px=0.001)
    rho = np.linspace(0, cam.rho_max, 500)
    theta = np.arctan2(np.polynomial.polynomial.polyval(rho, cam.pol), rho)
    assert np.abs(np.polynomial.polynomial.polyval(theta, invpol) - rho).max() <= 0.001
