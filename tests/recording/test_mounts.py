"""Attitude mounts: every message type, in every container, gives the base's exact attitude.

Each case has non-zero roll, pitch and yaw and a mount with non-zero angles on every axis, so
a pitch sign error, a roll/pitch swap or a NED/ENU slip in any reader fails here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbags.typesys import get_types_from_msg

from autolabel.bagwriter import HEADING_KINDS, RecordingWriter
from autolabel.errors import BagError, RigError
from autolabel.recording.containers import group_recordings
from autolabel.recording.gnss import BASELINE_KINDS, HeadingTable, base_attitude
from autolabel.recording.mounts import apply_mount, mount_from_tf, mount_matrix
from autolabel.recording.reader import RecordingReader
from autolabel.rig import parse_rig
from autolabel.transform import matrix_to_rpy, rpy_to_matrix

T0 = 1_700_000_000 * 10**9
CONTAINERS = ["ros1", "ros1-bz2", "ros1-lz4", "db3", "mcap", "ros1-mcap"]
BASE_RPY = np.radians([4.0, -7.0, 37.75])
"""The base's true roll, pitch, yaw (ENU)."""
MOUNT_RPY = np.radians([25.0, -10.0, 70.0])
"""The sensor frame in the base frame (IMU, quaternion, odometry, GPSFix)."""
# Dual-antenna sources: the baseline points backwards (yaw 180 deg in the base frame), and
# their angles are float32 or 1e-5 deg integers, so the truth is chosen exactly representable:
# baseline heading 232.25 deg from north, baseline elevation 3.5 deg.
PRIMARY, SECONDARY = (0.5, 0.0, 1.0), (-0.5, 0.0, 1.0)
BASELINE_YAW = math.radians(90.0 - 232.25)
BASELINE_PITCH = math.radians(-3.5)


def _name(container: str) -> str:
    return {"ros1-mcap": "rec.mcap"}.get(container, "rec.bag" if "ros1" in container else "rec")


def sensor_rpy() -> tuple[float, float, float]:
    """Return the sensor frame's (roll, pitch, yaw) in the world: R_ws = R_wb @ R_bs."""
    r = rpy_to_matrix(*BASE_RPY) @ rpy_to_matrix(*MOUNT_RPY)
    return matrix_to_rpy(r)


def expected(kind: str) -> tuple[float, float, float]:
    """Return the base's (yaw, pitch, roll) the reader must give (NaN: not measured)."""
    if kind == "relposned":
        return BASELINE_YAW - math.pi, math.nan, math.nan
    if kind in BASELINE_KINDS:  # the baseline's elevation is minus the base's pitch
        return BASELINE_YAW - math.pi, -BASELINE_PITCH, math.nan
    return BASE_RPY[2], BASE_RPY[1], BASE_RPY[0]


@pytest.fixture(scope="module", params=CONTAINERS)
def every_kind(request, tmp_path_factory):
    """One recording per container with every heading kind on its own topic."""
    path = tmp_path_factory.mktemp(request.param) / _name(request.param)
    roll, pitch, yaw = sensor_rpy()
    with RecordingWriter(path, request.param) as w:
        for kind in HEADING_KINDS:
            for k in range(3):
                if kind in BASELINE_KINDS:
                    angles = (BASELINE_YAW, BASELINE_PITCH, math.radians(1.25))
                else:
                    angles = (yaw, pitch, roll)
                w.write_heading(f"/h/{kind}", T0 + k * 10**8, kind, *angles, frame_id="imu_link")
    return path


@pytest.mark.parametrize("kind", HEADING_KINDS)
def test_every_kind_gives_the_exact_base_attitude(every_kind, kind):
    rig = parse_rig(
        {
            "camera": {"intrinsics": "camera_info"},
            "gnss": {"antenna_xyz": list(PRIMARY), "secondary_antenna_xyz": list(SECONDARY)},
            "attitude": {"rpy_deg": np.degrees(MOUNT_RPY).tolist()},
        }
    )
    table = HeadingTable(kind)
    (rec,) = group_recordings([every_kind])
    with RecordingReader(rec) as reader:
        for m in reader.messages([f"/h/{kind}"]):
            table.add(m.receive_ns, m.msg)
    assert len(table) == 3
    mount = rig.mount_for(f"/h/{kind}")
    assert mount is not None
    assert mount.rpy is not None
    r = None if kind in BASELINE_KINDS else mount_matrix(mount.rpy)
    yaw, pitch, roll = base_attitude(
        kind, np.array(table.yaw), np.array(table.pitch), np.array(table.roll),
        rig.gnss.baseline_yaw, rig.gnss.heading_offset, r,
    )  # fmt: skip
    want = np.degrees(expected(kind))
    got = np.degrees(np.stack([yaw, pitch, roll], -1))
    wrapped = (got - want + 180.0) % 360.0 - 180.0
    np.testing.assert_array_equal(np.isnan(got), np.isnan(np.broadcast_to(want, got.shape)))
    assert np.nanmax(np.abs(wrapped)) <= 1e-6, (kind, got[0], want)
    if kind in {"imu", "quaternion", "gpsfix"}:
        assert table.frame_id == "imu_link"


def test_apply_mount_undoes_the_mount_and_keeps_unmeasured_tilt_unknown():
    r_bs = rpy_to_matrix(*MOUNT_RPY)
    roll, pitch, yaw = sensor_rpy()
    by, bp, br = apply_mount(np.array([yaw]), np.array([pitch]), np.array([roll]), r_bs)
    np.testing.assert_allclose([br[0], bp[0], by[0]], BASE_RPY, atol=1e-12)
    # a yaw-only source with a pure-yaw mount: yaw minus the mount's yaw, tilt still unknown
    y, p, r = apply_mount(
        np.array([1.0]), np.array([np.nan]), np.array([np.nan]), rpy_to_matrix(0, 0, 0.25)
    )
    assert y[0] == pytest.approx(0.75)
    assert np.isnan(p[0])
    assert np.isnan(r[0])


def _tf_recording(path, container="ros1"):
    """A recording whose /tf_static chains base_link -> mast -> imu_link (two hops)."""
    mast = rpy_to_matrix(0.0, 0.0, math.radians(30.0))  # R_base_mast
    transforms = [
        ("base_link", "mast", mast),
        ("mast", "imu_link", mast.T @ rpy_to_matrix(*MOUNT_RPY)),  # R_mast_imu
    ]
    with RecordingWriter(path, container) as w:
        if "tf2_msgs/msg/TFMessage" not in w.typestore.fielddefs:  # not in rosbags' noetic store
            w.typestore.register(
                get_types_from_msg(
                    "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
                )
            )
        msgs = []
        for parent, child, rot in transforms:
            x, y, z, qw = _matrix_quaternion(rot)
            msgs.append(
                w.make(
                    "geometry_msgs/msg/TransformStamped",
                    header=w.header(T0, parent),
                    child_frame_id=child,
                    transform=w.make(
                        "geometry_msgs/msg/Transform",
                        translation=w.make("geometry_msgs/msg/Vector3", x=0.1, y=0.0, z=0.5),
                        rotation=w.make("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=qw),
                    ),
                )
            )
        w.write(
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            T0,
            w.make("tf2_msgs/msg/TFMessage", transforms=msgs),
        )
        roll, pitch, yaw = sensor_rpy()
        w.write_heading("/imu/data", T0 + 10**8, "imu", yaw, pitch, roll, frame_id="imu_link")
    return path


def _matrix_quaternion(r):
    """Return (x, y, z, w) of a rotation matrix (Shepperd's method, for w > 0 here)."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    return (
        (r[2, 1] - r[1, 2]) / (4 * w),
        (r[0, 2] - r[2, 0]) / (4 * w),
        (r[1, 0] - r[0, 1]) / (4 * w),
        w,
    )


@pytest.mark.parametrize("container", ["ros1", "db3", "ros1-mcap"])
def test_from_tf_reads_the_mount_through_a_chain(tmp_path, container):
    (rec,) = group_recordings([_tf_recording(tmp_path / _name(container), container)])
    with RecordingReader(rec) as reader:
        r = mount_from_tf(reader, "base_link", "/imu_link", "/imu/data")
        np.testing.assert_allclose(r, rpy_to_matrix(*MOUNT_RPY), atol=1e-12)
        with pytest.raises(
            BagError, match=r"no chain from 'base_footprint' to 'imu_link'.*base_frame"
        ):
            mount_from_tf(reader, "base_footprint", "imu_link", "/imu/data")


def test_from_tf_without_tf_static_is_a_clear_error(tmp_path):
    path = tmp_path / "rec.bag"
    with RecordingWriter(path) as w:
        w.write_heading("/imu/data", T0, "imu", 0.1, 0.2, 0.3, frame_id="imu_link")
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as reader, pytest.raises(BagError, match=r"no /tf_static.*rpy_deg"):
        mount_from_tf(reader, "base_link", "imu_link", "/imu/data")


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"rpy_deg": [1, 2]}, r"\[attitude\]\.rpy_deg: expected \[roll, pitch, yaw\] in degrees"),
        ({"earth_referenced": 1}, r"\[attitude\]\.earth_referenced: expected true or false"),
        ({"rpy_deg": [0, 0, 0], "from_tf": True}, r"give either rpy_deg"),
        ({"from_tf": "yes"}, r"\[attitude\]\.from_tf: expected true or false"),
        ({"rpy_deg": [0, 0, 0], "frame": "x"}, r"\[attitude\]\.frame: unknown key"),
        ([{"rpy_deg": [0, 0, 0]}, {"rpy_deg": [0, 0, 0]}], r"each of several"),
    ],
)
def test_attitude_table_errors_name_the_key(table, match):
    with pytest.raises(RigError, match=match):
        parse_rig({"camera": {"intrinsics": "camera_info"}, "attitude": table}, where="r.toml")


def test_mount_for_picks_the_named_source_then_the_default():
    rig = parse_rig(
        {
            "camera": {"intrinsics": "camera_info"},
            "attitude": [
                {"topic": "/imu/data", "rpy_deg": [90, 0, 0]},
                {"topic": "/odom", "from_tf": True, "base_frame": "base_footprint"},
            ],
        }
    )
    imu, odom = rig.mount_for("/imu/data"), rig.mount_for("/odom")
    assert imu is not None
    assert imu.rpy == pytest.approx((math.pi / 2, 0, 0))
    assert odom is not None
    assert odom.from_tf
    assert odom.base_frame == "base_footprint"
    assert rig.mount_for("/other") is None
