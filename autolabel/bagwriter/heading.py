"""Heading and attitude messages of every kind, from ENU yaw and REP 103 pitch and roll."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from autolabel.transform import rpy_to_quaternion

__all__ = ["HEADING_KINDS", "HEADING_TYPES", "SEPTENTRIO_DO_NOT_USE", "heading_message"]

HEADING_TYPES: dict[str, dict[int, str]] = {
    "imu": {1: "sensor_msgs/msg/Imu", 2: "sensor_msgs/msg/Imu"},
    "quaternion": {
        1: "geometry_msgs/msg/QuaternionStamped",
        2: "geometry_msgs/msg/QuaternionStamped",
    },
    "odometry": {1: "nav_msgs/msg/Odometry", 2: "nav_msgs/msg/Odometry"},
    "gpsfix": {1: "gps_common/msg/GPSFix", 2: "gps_msgs/msg/GPSFix"},
    "atteuler": {
        1: "septentrio_gnss_driver/msg/AttEuler",
        2: "septentrio_gnss_driver/msg/AttEuler",
    },
    "heading2": {1: "novatel_oem7_msgs/msg/HEADING2", 2: "novatel_oem7_msgs/msg/HEADING2"},
    "relposned": {1: "ublox_msgs/msg/NavRELPOSNED9", 2: "ublox_msgs/msg/NavRELPOSNED9"},
}
"""Message type of each heading kind in ROS 1 and ROS 2 recordings."""

HEADING_KINDS = tuple(HEADING_TYPES)

SEPTENTRIO_DO_NOT_USE = -2e10
"""Septentrio's do-not-use value for float fields."""


def _heading_deg(yaw: float) -> float:
    """Return the heading clockwise from north in [0, 360) degrees of an ENU yaw (rad)."""
    return (90.0 - math.degrees(yaw)) % 360.0


def heading_message(
    w: Any,
    kind: str,
    stamp_ns: int,
    header: Any,
    yaw: float,
    pitch: float,
    roll: float,
    valid: bool,
) -> tuple[str, Any]:
    """Return (msgtype, message) of one heading/attitude sample of `kind`, built with `w`.

    Angles are what the message reports, converted here into its own convention:
    `yaw` is ENU (radians, 0 = east, counter-clockwise) of the sensor (imu, quaternion,
    odometry), of the direction of travel (gpsfix track) or of the antenna baseline
    (atteuler, heading2, relposned); `pitch` and `roll` are REP 103 radians (positive
    pitch = nose down). NED messages get heading = 90 deg - yaw, pitch negated.
    `valid=False` writes the message's own "do not use" marking.
    """
    if kind not in HEADING_TYPES:
        raise ValueError(f"unknown heading kind {kind!r}; expected one of {HEADING_KINDS}")
    msgtype = HEADING_TYPES[kind][w.ros]
    hdr = header
    heading = _heading_deg(yaw)
    pitch_ned, roll_ned = -math.degrees(pitch), math.degrees(roll)
    if kind in {"imu", "quaternion", "odometry"}:
        qx, qy, qz, qw = rpy_to_quaternion(roll, pitch, yaw)
        q = w.make("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw)
        if kind == "imu":
            cov = np.zeros(9) if valid else np.array([-1.0, *[0.0] * 8])
            msg = w.make(msgtype, header=hdr, orientation=q, orientation_covariance=cov)
        elif kind == "quaternion":
            msg = w.make(msgtype, header=hdr, quaternion=q)
        else:
            pose = w.make("geometry_msgs/msg/Pose", orientation=q)
            cov = w.make("geometry_msgs/msg/PoseWithCovariance", pose=pose)
            msg = w.make(msgtype, header=hdr, child_frame_id="base_link", pose=cov)
    elif kind == "gpsfix":
        status = w.make(msgtype.replace("GPSFix", "GPSStatus"), status=0 if valid else -1)
        msg = w.make(
            msgtype, header=hdr, status=status, track=heading, pitch=pitch_ned, roll=roll_ned
        )
    elif kind == "atteuler":
        dnu = SEPTENTRIO_DO_NOT_USE
        msg = w.make(
            msgtype,
            header=hdr,
            nr_sv=12,
            error=0 if valid else 1,
            mode=3 if valid else 0,
            heading=heading if valid else dnu,
            pitch=pitch_ned if valid else dnu,
            roll=roll_ned if valid else dnu,
        )
    elif kind == "heading2":
        msg = w.make(
            msgtype,
            header=hdr,
            sol_status=w.make("novatel_oem7_msgs/msg/SolutionStatus", status=0 if valid else 1),
            pos_type=w.make("novatel_oem7_msgs/msg/PositionOrVelocityType", type=50),
            length=1.0,
            heading=heading,
            pitch=pitch_ned,
        )
    else:
        h = math.radians(heading)
        flags = 1 | 2 | 4 | 16 | 32 | (256 if valid else 0)
        names = (
            ("relPosN", "relPosE", "relPosLength", "relPosHeading", "iTOW")
            if w.ros == 1
            else ("rel_pos_n", "rel_pos_e", "rel_pos_length", "rel_pos_heading", "i_tow")
        )
        values = (
            round(100 * math.cos(h)),
            round(100 * math.sin(h)),
            100,
            round(heading * 1e5),
            (int(stamp_ns) // 1_000_000) % (7 * 86_400_000),
        )
        msg = w.make(msgtype, version=1, flags=flags, **dict(zip(names, values, strict=True)))
    return msgtype, msg
