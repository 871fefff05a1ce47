"""The canopy frame's compiled passes give numpy's bits: the rays turned, the labels put."""

import numpy as np

from autolabel.camera.ocam import OcamCamera
from autolabel.label.passes import put, rotate
from autolabel.label.project import Projector
from autolabel.transform import Rigid, camera_mount

MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.5, 0.0]))


def test_the_rays_turned_in_one_pass_are_the_whole_array_sums_to_the_bit():
    projector = Projector(OcamCamera.fit_equidistant(320, 240, 190.0), MOUNT)
    T = Rigid.from_xyz_rpy([0.0, 0.1, 0.0], [0.04, -0.03, 0.2]) @ MOUNT
    R = T.rotation @ projector.R_ref_camera.T
    tilt = float(np.sqrt(2.0 - 2.0 * R[2, 2]))
    n, numpy_rays = projector._tilted_rays(R, tilt, None)
    numpy_rays = [r.copy() for r in numpy_rays]
    m, rays = projector._tilted_rays(R, tilt, None, compiled=True)
    assert m == n > 20000
    for got, want in zip(rays, numpy_rays, strict=True):
        np.testing.assert_array_equal(got, want)
    # And against float64 products: float32 sums, within a few of its ulps.
    x, y, z = (r[:n].astype(np.float64) for r in projector._rays)
    R32 = R.astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(rays[0], R32[0, 0] * x + R32[0, 1] * y + R32[0, 2] * z, atol=3e-7)


def test_rotate_keeps_float64_rays_float64():
    rng = np.random.default_rng(0)
    rays = tuple(rng.normal(size=1000) for _ in range(3))
    out = tuple(np.empty(1000) for _ in range(3))
    R = Rigid.from_xyz_rpy([0, 0, 0], [0.3, -0.2, 1.0]).rotation
    rotate(rays, R, out)
    np.testing.assert_allclose(np.stack(out), R @ np.stack(rays), rtol=1e-12, atol=1e-12)


def test_put_writes_each_label_to_its_pixel_as_fancy_assignment_does():
    rng = np.random.default_rng(1)
    mask, want = np.full((60, 80), 7, np.uint8), np.full((60, 80), 7, np.uint8)
    index = rng.permutation(mask.size)[:3000].astype(np.int32)
    labels = rng.integers(0, 3, 3000).astype(np.uint8)
    put(mask, index, labels)
    want.reshape(-1)[index] = labels
    np.testing.assert_array_equal(mask, want)
