"""Extract's plausibility checks: each one fires where it must and stays quiet where it must not.

The drives are straight lines (the heading check needs straight stretches), written with the
project's bag writer; the base has non-zero roll, pitch and yaw and the IMU a known mount.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from rosbags.typesys import get_types_from_msg

from autolabel.bagwriter import RecordingWriter
from autolabel.cli import main
from autolabel.errors import DatasetError, PoseCheckError
from autolabel.geo import LocalFrame
from autolabel.rig import parse_rig
from autolabel.stages.extract.stage import ExtractOptions, extract
from autolabel.transform import matrix_to_rpy, rpy_to_matrix

T0 = 1_700_000_000 * 10**9
FRAME = LocalFrame.enu(59.66, 10.77, 90.0)
BASE_RPY_DEG = (3.0, -4.0, 30.0)
MOUNT_DEG = [25.0, -10.0, 70.0]
FIX, HEADING = "/gnss/fix", "/imu/data"


def ns(t: float) -> int:
    return T0 + round(t * 1e9)


def straight_drive(
    path,
    *,
    kind="imu",
    mount_deg=MOUNT_DEG,
    roll_deg=BASE_RPY_DEG[0],
    reverse_after=None,
    duration=10.0,
    fix_header_offset_s=0.0,
    secondary=None,
    odom_yaw_deg=0.0,
    tf_static=False,
):
    """Drive straight along yaw 30 deg at 1 m/s (backwards after `reverse_after` s)."""
    roll, pitch, yaw = np.radians([roll_deg, BASE_RPY_DEG[1], BASE_RPY_DEG[2]])
    direction = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    with RecordingWriter(path) as w:
        for t in np.arange(0.0, duration, 0.1):
            s = t if reverse_after is None or t < reverse_after else 2 * reverse_after - t
            lat, lon, alt = FRAME.to_wgs84((s * direction)[None])[0]
            w.write_fix(
                FIX, ns(t), lat, lon, alt, 2, [1e-4, 1e-4, 4e-4],
                header_stamp_ns=ns(t + fix_header_offset_s),
            )  # fmt: skip
        if kind == "odometry":  # yaw relative to where the odometry frame started
            sr, sp, sy = roll, pitch, yaw - math.radians(odom_yaw_deg)
        elif kind == "imu":
            r = rpy_to_matrix(roll, pitch, yaw) @ rpy_to_matrix(*np.radians(mount_deg))
            sr, sp, sy = matrix_to_rpy(r)
        else:  # a dual-antenna baseline along +x, or reversed
            sr, sp, sy = 0.0, pitch, yaw + (0.0 if secondary is None else math.pi)
        for t in np.arange(0.0, duration, 0.05):
            w.write_heading(
                HEADING, ns(t) + 1_000_000, kind, sy, sp, sr, header_stamp_ns=ns(t),
                frame_id="imu_link",
            )  # fmt: skip
        if tf_static:
            write_tf_static(w, "base_link", "imu_link", rpy_to_matrix(*np.radians(mount_deg)))
    return path


def write_tf_static(w, parent, child, rotation):
    """Write one /tf_static message: `child` in `parent` with `rotation` (R_parent_child)."""
    if "tf2_msgs/msg/TFMessage" not in w.typestore.fielddefs:  # not in rosbags' noetic store
        w.typestore.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
    r = rotation
    qw = math.sqrt(1.0 + r[0, 0] + r[1, 1] + r[2, 2]) / 2
    q = (
        (r[2, 1] - r[1, 2]) / (4 * qw),
        (r[0, 2] - r[2, 0]) / (4 * qw),
        (r[1, 0] - r[0, 1]) / (4 * qw),
    )
    tf = w.make(
        "geometry_msgs/msg/TransformStamped",
        header=w.header(T0, parent),
        child_frame_id=child,
        transform=w.make(
            "geometry_msgs/msg/Transform",
            rotation=w.make("geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=qw),
        ),
    )
    w.write(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        T0,
        w.make("tf2_msgs/msg/TFMessage", transforms=[tf]),
    )


def make_rig(mount_deg=MOUNT_DEG, **gnss):
    data = {"camera": {"intrinsics": "camera_info"}, "gnss": {"fix_topic": FIX, **gnss}}
    if mount_deg is not None:
        data["attitude"] = {"topic": HEADING, "rpy_deg": list(mount_deg)}
    return parse_rig(data)


def run(path, out, rig, **options):
    return extract(
        [path], out, rig, ExtractOptions(heading_topic=HEADING, track_only=True, **options)
    )


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    return straight_drive(tmp_path_factory.mktemp("straight") / "drive.bag")


def test_a_true_heading_and_mount_pass_and_the_figures_are_recorded(tmp_path, drive):
    result = run(drive, tmp_path / "ds", make_rig())
    checks = result.recordings[0]["checks"]
    assert checks["heading"]["samples"] > 50
    assert checks["heading"]["reverse"] == 0
    assert abs(checks["heading"]["median_offset_deg"]) < 0.01
    assert checks["tilt"]["median_abs_roll_deg"] == pytest.approx(3.0, abs=1e-4)
    assert checks["tilt"]["median_abs_pitch_deg"] == pytest.approx(4.0, abs=1e-4)
    assert checks["mount"]["rpy_deg"] == pytest.approx(MOUNT_DEG)
    manifest = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert manifest["recordings"][0]["checks"] == checks


def test_a_mount_yaw_off_by_10_deg_is_refused_naming_the_rig_key(tmp_path, drive):
    rig = make_rig([MOUNT_DEG[0], MOUNT_DEG[1], MOUNT_DEG[2] + 10.0])
    match = r"is \+10\.0 deg off the course over ground.*\[attitude\]\.rpy_deg.*= 10\.0.*--accept"
    with pytest.raises(PoseCheckError, match=match):
        run(drive, tmp_path / "ds", rig)
    result = run(drive, tmp_path / "ds2", rig, accept_heading_offset=True)
    assert result.recordings[0]["checks"]["heading"]["median_offset_deg"] == pytest.approx(
        10.0, abs=0.01
    )


def test_a_missing_imu_mount_is_refused_as_a_mount_error(tmp_path):
    # an IMU lying on its side (y up): without a mount the base seems rolled by 90 deg
    path = straight_drive(tmp_path / "d.bag", mount_deg=[90.0, 0.0, 0.0])
    with pytest.raises(
        PoseCheckError, match=r"median \|roll\| .* is 93\.0 deg; likely the IMU mount"
    ):
        run(path, tmp_path / "ds", make_rig(None))
    run(path, tmp_path / "ds2", make_rig(None), accept_tilt=True)
    run(path, tmp_path / "ds3", make_rig([90.0, 0.0, 0.0]))


def test_driving_in_reverse_is_told_apart_by_the_fix_motion(tmp_path):
    path = straight_drive(tmp_path / "d.bag", reverse_after=7.0, duration=11.0)
    result = run(path, tmp_path / "ds", make_rig())
    h = result.recordings[0]["checks"]["heading"]
    assert h["reverse"] > 10
    assert h["samples"] > h["reverse"]
    assert abs(h["median_offset_deg"]) < 0.01


def test_a_reversed_antenna_baseline_is_refused(tmp_path):
    path = straight_drive(tmp_path / "d.bag", kind="heading2", secondary="swapped")
    rig = make_rig(None, antenna_xyz=[0.0, 0.0, 1.0], secondary_antenna_xyz=[1.0, 0.0, 1.0])
    with pytest.raises(
        PoseCheckError, match=r"180\.0 deg off.*baseline reversed.*secondary_antenna_xyz"
    ):
        run(path, tmp_path / "ds", rig)
    swapped = make_rig(None, antenna_xyz=[1.0, 0.0, 1.0], secondary_antenna_xyz=[0.0, 0.0, 1.0])
    assert (
        abs(
            run(path, tmp_path / "ds2", swapped).recordings[0]["checks"]["heading"][
                "median_offset_deg"
            ]
        )
        < 0.01
    )


def test_gps_time_header_stamps_are_corrected_to_utc(tmp_path):
    path = straight_drive(tmp_path / "d.bag", fix_header_offset_s=18.0)
    result = run(path, tmp_path / "ds", make_rig())
    rec = result.recordings[0]
    assert rec["clock"] == "header"
    offsets = rec["checks"]["clock_offsets"]
    assert offsets[FIX]["offset_s"] == pytest.approx(18.0)
    assert offsets[FIX]["looks_like"].startswith("GPS time")
    assert offsets[FIX]["corrected_s"] == -18.0
    assert offsets[HEADING]["offset_s"] == pytest.approx(-0.001)
    assert "corrected_s" not in offsets[HEADING]
    corrected = "/gnss/fix header stamps are GPS time: corrected by -18 s"
    assert any(corrected in n for n in result.notes)
    gnss = pq.read_table(tmp_path / "ds" / "gnss.parquet").to_pandas()
    fixes = gnss[gnss["kind"] == "fix"]
    np.testing.assert_array_equal(fixes["stamp_ns"], fixes["header_ns"] - 18 * 10**9)
    assert abs(rec["checks"]["heading"]["median_offset_deg"]) < 0.01


def test_a_device_clock_hours_off_is_reported_and_never_silently_mixed(tmp_path):
    path = straight_drive(tmp_path / "d.bag", fix_header_offset_s=3 * 3600.0)
    rec = run(path, tmp_path / "ds", make_rig()).recordings[0]
    assert rec["clock"] == "receive"
    assert rec["checks"]["clock_offsets"][FIX] == {
        "offset_s": 10800.0,
        "looks_like": "another clock",
    }
    forced = run(path, tmp_path / "ds2", make_rig(), clock="header")
    mixed = "--clock header mixes clocks: /gnss/fix header stamps are +10800.000 s"
    assert any(mixed in note for note in forced.notes)


def test_the_cli_refuses_in_one_line_and_accepts_knowingly(tmp_path, drive):
    rig = tmp_path / "rig.toml"
    rig.write_text(
        f'[camera]\nintrinsics = "camera_info"\n[gnss]\nfix_topic = "{FIX}"\n'
        f"[attitude]\nrpy_deg = [25.0, -10.0, 75.0]\n"
    )
    args = ["extract", str(drive), "-o", str(tmp_path / "ds"), "--rig", str(rig),
            "--heading-topic", HEADING, "--track-only", "-q"]  # fmt: skip
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1
    assert "+5.0 deg off the course over ground" in result.output
    assert "Traceback" not in result.output
    result = CliRunner().invoke(main, [*args[:-1], "--accept-heading-offset"])
    assert result.exit_code == 0, result.output
    assert "checks: heading +5.0 deg off the course over ground" in result.output


def test_the_husky_imu_needs_its_mount(tmp_path, shared_data):
    """The real Husky's IMU lies on its side: refused without a mount, agreeing with it.

    The mount comes from the bag's own data: at rest the accelerometer reads +9.79 m/s^2 on
    the IMU's y axis, so y is up (roll 90 deg); the yaw is the median heading offset extract
    reports with that roll alone (-157 deg with rpy_deg = [90, 0, 0]).
    """
    bag = shared_data / "bags" / "husky_gnss_imu.bag"
    rig = parse_rig({"camera": {"intrinsics": "camera_info"}})
    with pytest.raises(
        PoseCheckError, match=r"median \|roll\| from /imu/data is 89\.\d deg; likely the IMU"
    ):
        run(bag, tmp_path / "ds", rig)
    mounted = parse_rig(
        {"camera": {"intrinsics": "camera_info"}, "attitude": {"rpy_deg": [90.0, 0.0, 157.0]}}
    )
    checks = run(bag, tmp_path / "ds2", mounted).recordings[0]["checks"]
    assert abs(checks["heading"]["median_offset_deg"]) < 3.0
    assert checks["heading"]["samples"] > 300
    assert checks["tilt"]["median_abs_roll_deg"] < 3.0
    assert checks["tilt"]["median_abs_pitch_deg"] < 3.0


def test_odometry_yaw_is_aligned_to_the_course_over_ground(tmp_path):
    path = straight_drive(tmp_path / "d.bag", kind="odometry", odom_yaw_deg=40.0)
    result = run(path, tmp_path / "ds", make_rig(None))
    checks = result.recordings[0]["checks"]
    assert checks["earth_referenced"] is False
    assert checks["aligned_offset_deg"] == pytest.approx(40.0, abs=1e-3)
    assert abs(checks["heading"]["median_offset_deg"]) < 1e-3
    assert any("not earth-referenced" in n and "+40.0 deg" in n for n in result.notes)


def test_odometry_yaw_without_a_straight_stretch_is_refused(tmp_path):
    path = straight_drive(tmp_path / "d.bag", kind="odometry", duration=1.5)  # too short
    with pytest.raises(PoseCheckError, match=r"not earth-referenced.*never drove straight"):
        run(path, tmp_path / "ds", make_rig(None))
    rig = parse_rig(
        {"camera": {"intrinsics": "camera_info"}, "attitude": {"earth_referenced": True}}
    )
    run(path, tmp_path / "ds2", rig)


def test_the_husky_wheel_odometry_is_aligned(tmp_path, shared_data):
    bag = shared_data / "bags" / "husky_gnss_imu.bag"
    rig = parse_rig({"camera": {"intrinsics": "camera_info"}})
    options = ExtractOptions(heading_topic="/husky_velocity_controller/odom", track_only=True)
    result = extract([bag], tmp_path / "ds", rig, options)
    checks = result.recordings[0]["checks"]
    assert checks["earth_referenced"] is False
    assert abs(checks["heading"]["median_offset_deg"]) < 1.0


def test_the_mount_from_tf_static_through_extract(tmp_path):
    path = straight_drive(tmp_path / "d.bag", tf_static=True)
    rig = parse_rig({"camera": {"intrinsics": "camera_info"}, "attitude": {"from_tf": True}})
    checks = run(path, tmp_path / "ds", rig).recordings[0]["checks"]
    assert checks["mount"]["from_tf"] is True
    assert checks["mount"]["frame_id"] == "imu_link"
    assert checks["mount"]["rpy_deg"] == pytest.approx(MOUNT_DEG, abs=1e-6)
    assert abs(checks["heading"]["median_offset_deg"]) < 0.01
    assert checks["tilt"]["median_abs_roll_deg"] == pytest.approx(3.0, abs=1e-4)


def test_a_baseline_mount_in_attitude_works_like_the_antenna_positions(tmp_path):
    path = straight_drive(tmp_path / "d.bag", kind="heading2", secondary="swapped")
    checks = run(path, tmp_path / "ds", make_rig([0.0, 0.0, 180.0])).recordings[0]["checks"]
    assert abs(checks["heading"]["median_offset_deg"]) < 0.01


def test_a_changed_mount_or_acceptance_is_refused_without_overwrite(tmp_path, drive):
    run(drive, tmp_path / "ds", make_rig())
    with pytest.raises(DatasetError, match="other parameters"):
        run(drive, tmp_path / "ds", make_rig([25.0, -10.0, 71.0]))
    with pytest.raises(DatasetError, match="other parameters"):
        run(drive, tmp_path / "ds", make_rig(), accept_tilt=True)
