"""GNSS fixes and heading/attitude messages as arrays, in one convention.

Long because every heading message type, and the dual-antenna baseline's exact decomposition
into the base's attitude, live together; each function is short.

Every heading source is turned into a true-ENU yaw (radians, 0 = east, counter-clockwise)
with REP 103 pitch and roll (positive pitch = nose down; NaN where the message does not
measure it). Receivers that report NED angles clockwise from north are converted with
yaw = 90 deg - heading, pitch negated. Dual-antenna sources report the direction of the
antenna baseline; `base_attitude` turns that into the robot base's attitude with the rig.

Messages come from rosbags (fields `sec`/`nanosec`, numpy arrays) or from the mcap ROS 1
decoder (genpy: `secs`/`nsecs`, tuples); the accessors here read both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.recording.mounts import apply_mount
from autolabel.rig import AttitudeMount

__all__ = [
    "BASELINE_KINDS",
    "HEADING_KINDS_BY_TYPE",
    "FixTable",
    "HeadingTable",
    "base_attitude",
    "baseline_attitude",
    "earth_referenced",
    "header_stamp_ns",
    "read_attitude",
    "read_fix",
    "stamp_ns",
]

F64 = NDArray[np.float64]

FIX_TYPE = "sensor_msgs/msg/NavSatFix"

HEADING_KINDS_BY_TYPE: dict[str, str] = {
    "sensor_msgs/msg/Imu": "imu",
    "geometry_msgs/msg/QuaternionStamped": "quaternion",
    "nav_msgs/msg/Odometry": "odometry",
    "gps_common/msg/GPSFix": "gpsfix",
    "gps_msgs/msg/GPSFix": "gpsfix",
    "septentrio_gnss_driver/msg/AttEuler": "atteuler",
    "novatel_oem7_msgs/msg/HEADING2": "heading2",
    "ublox_msgs/msg/NavRELPOSNED9": "relposned",
}
"""Message types accepted as heading sources, and the kind each one is read as."""

BASELINE_KINDS = frozenset({"atteuler", "heading2", "relposned"})
"""Kinds that measure the dual-antenna baseline (primary -> secondary), not the base itself."""

SEPTENTRIO_DNU_BELOW = -1e10
"""Septentrio marks unusable float fields with -2e10; anything below this is such a value."""

RELPOS_HEADING_VALID = 256
"""u-blox NAV-RELPOSNED flags bit: relPosHeading is valid."""


def stamp_ns(stamp: Any) -> int:
    """Return integer nanoseconds of a ROS time (rosbags `sec`/`nanosec` or genpy)."""
    if hasattr(stamp, "nanosec"):
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)


def header_stamp_ns(msg: Any) -> int | None:
    """Return the header stamp (ns) of a message, or None when it has no header."""
    header = getattr(msg, "header", None)
    if header is None:
        header = getattr(msg, "ROS_Header", None)
    return None if header is None else stamp_ns(header.stamp)


def _get(msg: Any, *names: str) -> Any:
    for name in names:
        if hasattr(msg, name):
            return getattr(msg, name)
    raise AttributeError(f"message has none of the fields {names}")


def read_fix(msg: Any) -> tuple[float, float, float, int, F64, int]:
    """Return (lat_deg, lon_deg, alt_m, status, covariance (9,) m^2 ENU, covariance type)."""
    cov = np.asarray(msg.position_covariance, dtype=np.float64).reshape(9)
    return (
        float(msg.latitude),
        float(msg.longitude),
        float(msg.altitude),
        int(msg.status.status),
        cov,
        int(msg.position_covariance_type),
    )


def _quaternion_rpy(q: Any) -> tuple[float, float, float] | None:
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-6:
        return None
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    return yaw, pitch, roll


def _ned(
    heading_deg: float, pitch_deg: float = math.nan, roll_deg: float = math.nan
) -> tuple[float, float, float] | None:
    """Return ENU yaw and REP 103 pitch, roll (rad) of NED heading, pitch, roll (degrees)."""
    if not math.isfinite(heading_deg):
        return None
    return (
        math.radians(90.0 - heading_deg),
        -math.radians(pitch_deg),
        math.radians(roll_deg),
    )


def _dnu(value: float) -> float:
    v = float(value)
    return math.nan if not math.isfinite(v) or v < SEPTENTRIO_DNU_BELOW else v


def read_attitude(kind: str, msg: Any) -> tuple[float, float, float] | None:
    """Return (yaw ENU, pitch, roll) in radians of one heading message, or None when invalid.

    Invalid means the message itself says so: an Imu with orientation covariance -1 (no
    orientation), a zero quaternion, a GPSFix without a fix, septentrio do-not-use values or
    error bits, a HEADING2 whose solution is not computed, a NAV-RELPOSNED9 without its
    heading-valid flag. Angles a message does not measure are NaN.
    """
    if kind == "imu":
        cov = np.asarray(msg.orientation_covariance, dtype=np.float64)
        return None if cov.size and cov[0] == -1 else _quaternion_rpy(msg.orientation)
    if kind == "quaternion":
        return _quaternion_rpy(msg.quaternion)
    if kind == "odometry":
        return _quaternion_rpy(msg.pose.pose.orientation)
    if kind == "gpsfix":
        if int(msg.status.status) < 0:
            return None
        return _ned(float(msg.track), float(msg.pitch), float(msg.roll))
    if kind == "atteuler":
        error = int(_get(msg, "error", "Error"))
        mode = int(_get(msg, "mode", "Mode"))
        heading = _dnu(_get(msg, "heading", "Heading"))
        if error & 0b11 or mode == 0:
            return None
        pitch = _dnu(_get(msg, "pitch", "Pitch"))
        roll = _dnu(_get(msg, "roll", "Roll"))
        return _ned(heading, pitch, roll)
    if kind == "heading2":
        if int(msg.sol_status.status) != 0:
            return None
        return _ned(float(msg.heading), float(msg.pitch))
    if kind == "relposned":
        flags = int(msg.flags)
        if not flags & RELPOS_HEADING_VALID:
            return None
        return _ned(int(_get(msg, "relPosHeading", "rel_pos_heading")) * 1e-5)
    raise ValueError(f"unknown heading kind {kind!r}")


def base_attitude(
    kind: str,
    yaw: F64,
    pitch: F64,
    roll: F64,
    baseline_yaw: float,
    heading_offset: float,
    mount: F64 | None = None,
) -> tuple[F64, F64, F64]:
    """Return the base's (yaw, pitch, roll) from measured angles (true ENU, REP 103, rad).

    For sensors that report their own frame's attitude (imu, quaternion, odometry, gpsfix),
    `mount` is that frame's rotation in the base frame, `R_base_sensor` (None: the identity),
    applied as `R_world_base = R_world_sensor @ R_base_sensor.T` (see `mounts.apply_mount`).
    A dual-antenna source measures the baseline's direction in ENU (`yaw`, and `pitch` =
    minus its elevation); see `baseline_attitude` for how that becomes the base's yaw and the
    one tilt component a baseline can see. The rig's `heading_offset` is added to the yaw last.
    """
    yaw = np.asarray(yaw, dtype=np.float64)
    pitch = np.asarray(pitch, dtype=np.float64)
    roll = np.asarray(roll, dtype=np.float64)
    if kind not in BASELINE_KINDS:
        if mount is not None:
            yaw, pitch, roll = apply_mount(yaw, pitch, roll, mount)
        return yaw + heading_offset, pitch, roll
    yaw, pitch, roll = baseline_attitude(yaw, pitch, baseline_yaw)
    return yaw + heading_offset, pitch, roll


AXIS_ALIGNED = 1e-9
"""A baseline within this (rad) of the base's x or y axis leaves the other angle unknown (NaN)."""


def baseline_attitude(
    heading: F64, pitch: F64, baseline_yaw: float, baseline_elevation: float = 0.0
) -> tuple[F64, F64, F64]:
    """Return the base's (yaw, pitch, roll) from a dual-antenna baseline's ENU direction.

    One baseline measures two angles (its heading and elevation) of the base's three: the yaw
    and the tilt *along* the baseline. The tilt about the baseline itself is unobservable and
    taken as zero: the base is rotated by `R_world_base = Rz(psi) @ R_a(alpha)`, where
    `R_a(alpha)` turns about the horizontal axis `a = z x b` perpendicular to the baseline
    `b = (cos e0 cos yb, cos e0 sin yb, sin e0)` (base frame; `baseline_yaw` yb,
    `baseline_elevation` e0), so that `R_world_base @ b` has the measured heading and elevation
    exactly; REP 103 yaw, pitch and roll are read from that matrix (exact, no small angles).
    Along x this is the old rule (the elevation is minus the pitch, roll unknown: NaN); along
    y the elevation is the roll (pitch NaN); a baseline at 45 deg splits the tilt between
    pitch and roll instead of giving all of it to one, amplified by 1/cos(45 deg). When the
    base's true tilt has a component about the baseline, that component is missing from the
    result, never amplified: the error is at most that component. Where `pitch` is NaN (a
    receiver that does not measure elevation) only the yaw is returned, pitch and roll NaN.

    Args:
        heading: The baseline's ENU yaw (rad; 0 = east, counter-clockwise).
        pitch: Minus the baseline's elevation above the horizontal (rad), NaN if unmeasured.
        baseline_yaw: The baseline's yaw in the base frame (rad).
        baseline_elevation: The baseline's elevation in the base frame (rad), e.g. antennas at
            different heights.
    """
    heading = np.asarray(heading, dtype=np.float64)
    pitch = np.asarray(pitch, dtype=np.float64)
    c, s = math.cos(baseline_yaw), math.sin(baseline_yaw)
    measured = np.isfinite(pitch)
    # R_a(alpha) takes the baseline's elevation from e0 to e0 - alpha = -pitch.
    alpha = np.where(measured, baseline_elevation + pitch, 0.0)
    ca, sa = np.cos(alpha), np.sin(alpha)
    # Rodrigues for a = (-s, c, 0): the entries of R_a(alpha) that REP 103 angles need.
    r00 = ca + (1 - ca) * s * s
    r10 = -(1 - ca) * s * c
    r20, r21, r22 = -c * sa, -s * sa, ca
    yaw = heading - baseline_yaw + np.arctan2(r10, r00)
    base_pitch = np.arcsin(np.clip(-r20, -1.0, 1.0))
    base_roll = np.arctan2(r21, r22)
    unknown = ~measured
    base_pitch = np.where(unknown | (abs(c) < AXIS_ALIGNED), np.nan, base_pitch)
    base_roll = np.where(unknown | (abs(s) < AXIS_ALIGNED), np.nan, base_roll)
    return yaw, base_pitch, base_roll


def earth_referenced(kind: str, world_frame: str, mount: AttitudeMount | None) -> tuple[bool, str]:
    """Return whether a source's yaw is earth-referenced (true north), and why not.

    GNSS attitude, GPSFix and IMUs (REP 145: ENU with a magnetometer) are; an Odometry's yaw
    is relative to where its frame started. The rig's `[attitude].earth_referenced` decides.
    """
    if mount is not None and mount.earth_referenced is not None:
        why = "" if mount.earth_referenced else "[attitude].earth_referenced = false"
        return mount.earth_referenced, why
    if kind == "odometry":
        return False, f"odometry in frame {world_frame or '(none)'!r}"
    return True, ""


@dataclass
class FixTable:
    """Every NavSatFix of one topic, in recording order."""

    receive_ns: list[int] = field(default_factory=list)
    header_ns: list[int] = field(default_factory=list)
    lat: list[float] = field(default_factory=list)
    lon: list[float] = field(default_factory=list)
    alt: list[float] = field(default_factory=list)
    status: list[int] = field(default_factory=list)
    cov: list[F64] = field(default_factory=list)
    cov_type: list[int] = field(default_factory=list)

    def add(self, receive_ns: int, msg: Any) -> None:
        """Append one NavSatFix message."""
        lat, lon, alt, status, cov, cov_type = read_fix(msg)
        self.receive_ns.append(receive_ns)
        self.header_ns.append(header_stamp_ns(msg) or 0)
        self.lat.append(lat)
        self.lon.append(lon)
        self.alt.append(alt)
        self.status.append(status)
        self.cov.append(cov)
        self.cov_type.append(cov_type)

    def __len__(self) -> int:
        return len(self.receive_ns)

    def horizontal_std(self) -> F64:
        """Return sqrt(var_east + var_north) (m) per fix; NaN where the covariance is unknown."""
        if not self.cov:
            return np.zeros(0)
        cov = np.stack(self.cov)
        std = np.sqrt(np.clip(cov[:, 0], 0, None) + np.clip(cov[:, 4], 0, None))
        return np.where(np.asarray(self.cov_type) == 0, np.nan, std)


@dataclass
class HeadingTable:
    """Every usable heading sample of one topic, and how many were marked invalid."""

    kind: str
    receive_ns: list[int] = field(default_factory=list)
    header_ns: list[int] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    pitch: list[float] = field(default_factory=list)
    roll: list[float] = field(default_factory=list)
    invalid: int = 0
    has_header: bool = True
    frame_id: str = ""
    """The sensor frame of the first sample: header.frame_id (an Odometry's child_frame_id)."""
    world_frame: str = ""
    """The frame the attitude is given in: header.frame_id of an Odometry, else ''."""

    def add(self, receive_ns: int, msg: Any) -> None:
        """Append one heading message, or count it when the message marks itself invalid."""
        angles = read_attitude(self.kind, msg)
        if angles is None or not math.isfinite(angles[0]):
            self.invalid += 1
            return
        stamp = header_stamp_ns(msg)
        self.has_header = stamp is not None
        if not self.receive_ns and stamp is not None:
            header = msg.header if hasattr(msg, "header") else msg.ROS_Header
            self.frame_id = str(getattr(msg, "child_frame_id", "") or header.frame_id)
            self.world_frame = str(header.frame_id) if self.kind == "odometry" else ""
        self.receive_ns.append(receive_ns)
        self.header_ns.append(receive_ns if stamp is None else stamp)
        self.yaw.append(angles[0])
        self.pitch.append(angles[1])
        self.roll.append(angles[2])

    def __len__(self) -> int:
        return len(self.receive_ns)
