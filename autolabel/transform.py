"""Rigid transforms: rotation plus translation, composed with `@`.

`T_a_b` maps points from frame b into frame a, so `T_field_camera = T_field_base @
T_base_camera` reads correctly. Euler angles follow ROS REP 103: R = Rz(yaw) Ry(pitch) Rx(roll).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def rot_x(a: float) -> F64:
    """Return the rotation by `a` radians about x."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> F64:
    """Return the rotation by `a` radians about y."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> F64:
    """Return the rotation by `a` radians about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> F64:
    """Return R = Rz(yaw) Ry(pitch) Rx(roll) (radians, REP 103)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def matrix_to_rpy(rotation: ArrayLike) -> tuple[float, float, float]:
    """Return (roll, pitch, yaw) in radians of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r = np.asarray(rotation, dtype=np.float64)
    pitch = float(np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(r[2, 1], r[2, 2]))
    yaw = float(np.arctan2(r[1, 0], r[0, 0]))
    return roll, pitch, yaw


# Rotation from the REP 103 body frame (x forward, y left, z up) to the camera optical frame
# (x right, y down, z forward) of a camera looking along body x: optical = R @ body.
BODY_TO_OPTICAL: F64 = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True, slots=True)
class Rigid:
    """A proper rigid transform `p_a = rotation @ p_b + translation`."""

    rotation: F64 = field(default_factory=lambda: np.eye(3))
    translation: F64 = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        r = np.array(self.rotation, dtype=np.float64)
        t = np.array(self.translation, dtype=np.float64).reshape(3)
        if r.shape != (3, 3):
            raise ValueError(f"rotation must be 3x3, got shape {r.shape}")
        r.flags.writeable = False
        t.flags.writeable = False
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    @classmethod
    def identity(cls) -> Rigid:
        """Return the identity transform."""
        return cls()

    @classmethod
    def from_xyz_rpy(cls, xyz: ArrayLike, rpy: ArrayLike) -> Rigid:
        """Build from a translation (m) and REP 103 roll, pitch, yaw (radians)."""
        roll, pitch, yaw = (float(a) for a in np.asarray(rpy, dtype=np.float64).reshape(3))
        return cls(rpy_to_matrix(roll, pitch, yaw), np.asarray(xyz, dtype=np.float64))

    @classmethod
    def from_matrix(cls, matrix: ArrayLike) -> Rigid:
        """Build from a 4x4 homogeneous matrix."""
        m = np.asarray(matrix, dtype=np.float64)
        return cls(m[:3, :3], m[:3, 3])

    def matrix(self) -> F64:
        """Return the 4x4 homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def rpy(self) -> tuple[float, float, float]:
        """Return REP 103 (roll, pitch, yaw) of the rotation, radians."""
        return matrix_to_rpy(self.rotation)

    def inverse(self) -> Rigid:
        """Return the transform that undoes this one."""
        rt = self.rotation.T
        return Rigid(rt, -rt @ self.translation)

    def apply(self, points: ArrayLike) -> F64:
        """Map (..., 3) points from the source frame into the target frame."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1] != 3:
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        return p @ self.rotation.T + self.translation

    def rotate(self, vectors: ArrayLike) -> F64:
        """Rotate (..., 3) direction vectors (no translation)."""
        v = np.asarray(vectors, dtype=np.float64)
        if v.shape[-1] != 3:
            raise ValueError(f"vectors must have shape (..., 3), got {v.shape}")
        return v @ self.rotation.T

    def __matmul__(self, other: Any) -> Rigid:
        if not isinstance(other, Rigid):
            return NotImplemented
        r, t = self.rotation, self.translation
        return Rigid(r @ other.rotation, r @ other.translation + t)

    def __repr__(self) -> str:
        roll, pitch, yaw = np.degrees(self.rpy())
        x, y, z = self.translation
        return (
            f"Rigid(xyz=({x:.4g}, {y:.4g}, {z:.4g}) m, "
            f"rpy=({roll:.4g}, {pitch:.4g}, {yaw:.4g}) deg)"
        )


def camera_mount(xyz: ArrayLike, rpy: ArrayLike) -> Rigid:
    """Return `T_base_camera` (optical frame) for a camera placed at `xyz` in the base frame.

    `rpy` (radians, REP 103) orients the camera's body frame (x along the optical axis, y left,
    z up) in the base frame, so rpy = 0 looks straight ahead and positive pitch tilts it down.
    """
    body = Rigid.from_xyz_rpy(xyz, rpy)
    return body @ Rigid(BODY_TO_OPTICAL.T, np.zeros(3))


def wrap_angle(a: ArrayLike) -> F64:
    """Wrap angles (rad) to (-pi, pi]."""
    arr = np.asarray(a, dtype=np.float64)
    wrapped = np.mod(arr + np.pi, 2 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)
