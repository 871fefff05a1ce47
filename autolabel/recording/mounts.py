"""Attitude sensors in their own frames: the mount that turns a sensor's attitude into the base's.

An IMU (REP 145), a GNSS/INS or an odometry source reports the orientation of its own frame
(`header.frame_id`, or the odometry's child frame) in the world: `R_world_sensor`. With the
sensor frame's rotation in the base frame, `R_base_sensor` (the rig's `[attitude].rpy_deg`, or
`/tf_static` with `from_tf = true`), the base's attitude is
`R_world_base = R_world_sensor @ R_base_sensor.T`, the same for every message type.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.errors import BagError
from autolabel.rig import AttitudeMount
from autolabel.transform import matrix_to_rpy, rpy_to_matrix

__all__ = [
    "TF_STATIC",
    "apply_mount",
    "mount_from_tf",
    "mount_matrix",
    "quaternion_matrix",
    "resolve_mount",
    "rpy_deg",
]

F64 = NDArray[np.float64]

TF_STATIC = "/tf_static"


def _rpy_matrices(roll: F64, pitch: F64, yaw: F64) -> F64:
    """Return (N, 3, 3) R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


def apply_mount(yaw: F64, pitch: F64, roll: F64, r_base_sensor: F64) -> tuple[F64, F64, F64]:
    """Return the base's (yaw, pitch, roll) from a sensor's, given `R_base_sensor` (3, 3).

    Angles are radians, REP 103 (R = Rz(yaw) Ry(pitch) Rx(roll)). Where the sensor does not
    measure pitch or roll (NaN) they count as 0 and the base's pitch and roll stay NaN.
    """
    yaw, pitch, roll = (np.asarray(a, dtype=np.float64) for a in (yaw, pitch, roll))
    tilt_known = np.isfinite(pitch) & np.isfinite(roll)
    r = _rpy_matrices(np.where(tilt_known, roll, 0.0), np.where(tilt_known, pitch, 0.0), yaw)
    b = r @ np.asarray(r_base_sensor, dtype=np.float64).T
    out_yaw = np.arctan2(b[..., 1, 0], b[..., 0, 0])
    out_pitch = np.arcsin(np.clip(-b[..., 2, 0], -1.0, 1.0))
    out_roll = np.arctan2(b[..., 2, 1], b[..., 2, 2])
    nan = np.full_like(out_yaw, np.nan)
    return out_yaw, np.where(tilt_known, out_pitch, nan), np.where(tilt_known, out_roll, nan)


def quaternion_matrix(q: Any) -> F64:
    """Return the rotation matrix of a ROS quaternion (x, y, z, w fields), normalised."""
    x, y, z, w = (float(q.x), float(q.y), float(q.z), float(q.w))
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError("zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _strip(frame: str) -> str:
    return frame.lstrip("/")


def mount_from_tf(reader: Any, base_frame: str, sensor_frame: str, topic: str) -> F64:
    """Return `R_base_sensor` from the recording's /tf_static chain base_frame -> sensor_frame.

    Raises:
        BagError: when the recording has no /tf_static, or no chain joins the two frames.
    """
    where = reader.recording
    fix = f"give [attitude].rpy_deg for {topic} instead of from_tf"
    if TF_STATIC not in reader.topics:
        raise BagError(f"{where}: no {TF_STATIC} topic to read the mount of {topic}; {fix}")
    if not sensor_frame:
        raise BagError(f"{where}: {topic} has an empty header.frame_id; {fix}")
    edges: dict[str, list[tuple[str, F64]]] = {}
    for m in reader.messages([TF_STATIC]):
        for tf in [] if m.msg is None else m.msg.transforms:
            parent, child = _strip(tf.header.frame_id), _strip(tf.child_frame_id)
            r = quaternion_matrix(tf.transform.rotation)  # R_parent_child
            edges.setdefault(parent, []).append((child, r))
            edges.setdefault(child, []).append((parent, r.T))
    start, goal = _strip(base_frame), _strip(sensor_frame)
    found: dict[str, F64] = {start: np.eye(3)}
    queue = deque([start])
    while queue:
        frame = queue.popleft()
        for nxt, r in edges.get(frame, []):
            if nxt not in found:
                found[nxt] = found[frame] @ r
                queue.append(nxt)
    if goal not in found:
        known = ", ".join(sorted(edges)) or "none"
        raise BagError(
            f"{where}: {TF_STATIC} has no chain from {start!r} to {goal!r} (the frame_id of "
            f"{topic}; frames: {known}); set [attitude].base_frame or {fix}"
        )
    return found[goal]


def resolve_mount(
    reader: Any, mount: AttitudeMount | None, frame_id: str, topic: str
) -> F64 | None:
    """Return `R_base_sensor` of a source with `mount` (None: no mount given, the identity)."""
    if mount is None:
        return None
    if mount.from_tf:
        return mount_from_tf(reader, mount.base_frame, frame_id, topic)
    return None if mount.rpy is None else mount_matrix(mount.rpy)


def rpy_deg(r: F64) -> list[float]:
    """Return REP 103 [roll, pitch, yaw] in degrees of a rotation matrix."""
    return [round(math.degrees(a), 6) for a in matrix_to_rpy(r)]


def mount_matrix(rpy: tuple[float, float, float]) -> F64:
    """Return `R_base_sensor` of a rig mount's REP 103 (roll, pitch, yaw), radians."""
    return rpy_to_matrix(*rpy)
