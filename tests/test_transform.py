import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autolabel.transform import Rigid, camera_mount, matrix_to_rpy, rpy_to_matrix

angle = st.floats(-np.pi, np.pi, allow_nan=False)
coord = st.floats(-100, 100, allow_nan=False)
xyz = st.tuples(coord, coord, coord)
rpy = st.tuples(angle, st.floats(-1.5, 1.5), angle)


@settings(max_examples=100, deadline=None)
@given(xyz, rpy)
def test_inverse_composes_to_identity(t, r):
    a = Rigid.from_xyz_rpy(t, r)
    np.testing.assert_allclose((a @ a.inverse()).matrix(), np.eye(4), atol=1e-9)
    np.testing.assert_allclose((a.inverse() @ a).matrix(), np.eye(4), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(xyz, rpy, xyz, rpy)
def test_composition_matches_matrix_product(t1, r1, t2, r2):
    a, b = Rigid.from_xyz_rpy(t1, r1), Rigid.from_xyz_rpy(t2, r2)
    np.testing.assert_allclose((a @ b).matrix(), a.matrix() @ b.matrix(), atol=1e-9)
    p = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 9.0]])
    np.testing.assert_allclose((a @ b).apply(p), a.apply(b.apply(p)), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(rpy)
def test_rpy_round_trip(r):
    np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(*r)), r, atol=1e-9)


def test_rep103_signs():
    # Yaw +90 deg turns x (forward) into y (left).
    np.testing.assert_allclose(
        Rigid.from_xyz_rpy([0, 0, 0], [0, 0, np.pi / 2]).apply([1, 0, 0]), [0, 1, 0], atol=1e-12
    )
    # Positive pitch tilts the nose down.
    fwd = Rigid.from_xyz_rpy([0, 0, 0], [0, 0.3, 0]).apply([1, 0, 0])
    assert fwd[2] < 0
    # Positive roll lowers the right side (-y).
    right = Rigid.from_xyz_rpy([0, 0, 0], [0.3, 0, 0]).apply([0, -1, 0])
    assert right[2] < 0


def test_camera_mount_axes():
    t = camera_mount([0.3, 0.0, 1.0], [0.0, 0.0, 0.0])
    # Optical z (forward) is base x, optical x (right) is base -y, optical y (down) is base -z.
    np.testing.assert_allclose(t.rotate([0, 0, 1]), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(t.rotate([1, 0, 0]), [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(t.rotate([0, 1, 0]), [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(t.apply([0, 0, 0]), [0.3, 0, 1.0])
    tilted = camera_mount([0, 0, 1], [0, np.radians(30), 0]).rotate([0, 0, 1])
    np.testing.assert_allclose(
        tilted, [np.cos(np.radians(30)), 0, -np.sin(np.radians(30))], atol=1e-12
    )


def test_bad_shapes():
    with pytest.raises(ValueError, match="3x3"):
        Rigid(np.eye(2), np.zeros(3))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        Rigid().apply(np.zeros((4, 2)))


def test_immutable():
    t = Rigid.from_xyz_rpy([1, 2, 3], [0, 0, 0])
    with pytest.raises(ValueError, match="read-only"):
        t.translation[0] = 5


def test_rpy_to_quaternion_matches_the_rotation_matrix():
    from autolabel.transform import rpy_to_matrix, rpy_to_quaternion

    roll, pitch, yaw = 0.12, -0.21, 0.58  # every axis non-zero: a sign or order error shows
    x, y, z, w = rpy_to_quaternion(roll, pitch, yaw)
    want = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    np.testing.assert_allclose(rpy_to_matrix(roll, pitch, yaw), want, atol=1e-12)
    assert abs(x * x + y * y + z * z + w * w - 1) < 1e-12
