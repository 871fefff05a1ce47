"""GNSS fixes and heading/attitude messages as arrays, in one convention.

Expected values come from independent geometry written out here: rotation matrices built
axis by axis, a matrix-to-quaternion conversion, compass bearings as east/north unit vectors,
and the NED->ENU / FRD->FLU axis swaps applied to whole rotation matrices. Messages are real
rosbags messages (ROS 1 and ROS 2 type stores, with the bundled GNSS definitions); genpy
messages come from a ROS 1 MCAP written and read back.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import get_types_from_msg

from autolabel.bagwriter import HEADING_TYPES, SEPTENTRIO_DO_NOT_USE, RecordingWriter
from autolabel.recording.gnss import (
    BASELINE_KINDS,
    HEADING_KINDS_BY_TYPE,
    RELPOS_HEADING_VALID,
    FixTable,
    HeadingTable,
    base_attitude,
    baseline_attitude,
    header_stamp_ns,
    read_attitude,
    read_fix,
    stamp_ns,
)
from autolabel.recording.reader import RecordingReader, group_recordings

T0 = 1_700_000_000 * 10**9 + 123_456_789
W1 = RecordingWriter("never-opened.bag", "ros1")  # make() only: real ROS 1 message classes
W2 = RecordingWriter("never-opened", "db3")  # ROS 2 (snake_case u-blox fields, gps_msgs)
ATT = "septentrio_gnss_driver/msg/AttEuler"
HEADING2 = "novatel_oem7_msgs/msg/HEADING2"
RELPOS = "ublox_msgs/msg/NavRELPOSNED9"


# -- independent geometry ----------------------------------------------------------------


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rpy_matrix(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll) (docs/conventions.md)."""
    return rz(yaw) @ ry(pitch) @ rx(roll)


def matrix_rpy(r):
    """(roll, pitch, yaw) of R = Rz Ry Rx, read off the matrix (|pitch| < 90 deg)."""
    return (
        math.atan2(r[2, 1], r[2, 2]),
        -math.asin(r[2, 0]),
        math.atan2(r[1, 0], r[0, 0]),
    )


def matrix_quaternion(r):
    """(x, y, z, w) of a rotation matrix (Shepperd's method, largest pivot first)."""
    t = np.trace(r)
    pivots = [t, r[0, 0], r[1, 1], r[2, 2]]
    k = int(np.argmax(pivots))
    if k == 0:
        w = math.sqrt(1 + t) / 2
        x, y, z = (
            (r[2, 1] - r[1, 2]) / (4 * w),
            (r[0, 2] - r[2, 0]) / (4 * w),
            (r[1, 0] - r[0, 1]) / (4 * w),
        )
    elif k == 1:
        x = math.sqrt(1 + r[0, 0] - r[1, 1] - r[2, 2]) / 2
        y, z, w = (
            (r[0, 1] + r[1, 0]) / (4 * x),
            (r[0, 2] + r[2, 0]) / (4 * x),
            (r[2, 1] - r[1, 2]) / (4 * x),
        )
    elif k == 2:
        y = math.sqrt(1 - r[0, 0] + r[1, 1] - r[2, 2]) / 2
        x, z, w = (
            (r[0, 1] + r[1, 0]) / (4 * y),
            (r[1, 2] + r[2, 1]) / (4 * y),
            (r[0, 2] - r[2, 0]) / (4 * y),
        )
    else:
        z = math.sqrt(1 - r[0, 0] - r[1, 1] + r[2, 2]) / 2
        x, y, w = (
            (r[0, 2] + r[2, 0]) / (4 * z),
            (r[1, 2] + r[2, 1]) / (4 * z),
            (r[1, 0] - r[0, 1]) / (4 * z),
        )
    return x, y, z, w


NED_TO_ENU = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
"""Maps NED coordinates to ENU (swap north/east, flip down)."""
FLU_TO_FRD = np.diag([1, -1, -1])
"""Maps REP 103 body coordinates (x forward, y left, z up) to forward-right-down."""


def ned_to_enu_rpy(heading_deg, pitch_deg, roll_deg):
    """REP 103 (roll, pitch, yaw) in ENU of an aircraft-style NED attitude (degrees)."""
    r_ned_frd = rpy_matrix(*np.radians([roll_deg, pitch_deg, heading_deg]))
    return matrix_rpy(NED_TO_ENU @ r_ned_frd @ FLU_TO_FRD)


def same_angle(a, b, abs_=1e-9):
    """Angles equal modulo a full turn."""
    return abs(math.remainder(a - b, 2 * math.pi)) <= abs_


def quaternion_msg(w, roll, pitch, yaw, scale=1.0):
    x, y, z, qw = (scale * v for v in matrix_quaternion(rpy_matrix(roll, pitch, yaw)))
    return w.make("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=qw)


def orientation_message(kind, q, w=W1):
    if kind == "imu":
        return w.make("sensor_msgs/msg/Imu", orientation=q)
    if kind == "quaternion":
        return w.make("geometry_msgs/msg/QuaternionStamped", quaternion=q)
    pose = w.make("geometry_msgs/msg/PoseWithCovariance", pose=w.make("geometry_msgs/msg/Pose",
                  orientation=q))  # fmt: skip
    return w.make("nav_msgs/msg/Odometry", pose=pose)


def deg(angles):
    return [math.degrees(a) for a in angles]


def test_the_reference_geometry_itself():
    # The helpers above are the truth; check them on cases that can be seen by hand.
    nose_down = rpy_matrix(0.0, math.radians(10), 0.0)
    assert nose_down[:, 0] @ [0, 0, 1] == pytest.approx(-math.sin(math.radians(10)))
    left_up = rpy_matrix(math.radians(5), 0.0, 0.0)
    assert left_up[:, 1] @ [0, 0, 1] == pytest.approx(math.sin(math.radians(5)))
    r = rpy_matrix(0.1, -0.2, 0.3)
    q = np.array(matrix_quaternion(r))
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert matrix_rpy(r) == pytest.approx((0.1, -0.2, 0.3))


# -- stamps and fixes --------------------------------------------------------------------


def test_stamps_in_integer_nanoseconds():
    assert stamp_ns(W2.stamp(T0)) == T0
    assert stamp_ns(W1.stamp(1_999_999_999)) == 1_999_999_999  # nanosec just below a second
    fix = W1.make("sensor_msgs/msg/NavSatFix", header=W1.header(T0))
    assert header_stamp_ns(fix) == T0
    assert header_stamp_ns(W2.make(RELPOS)) is None  # NAV-RELPOSNED9 has no header


def test_read_fix_fields_and_covariance():
    cov = np.arange(1.0, 10.0)
    msg = W2.make(
        "sensor_msgs/msg/NavSatFix",
        status=W2.make("sensor_msgs/msg/NavSatStatus", status=2),
        latitude=59.66,
        longitude=10.77,
        altitude=95.5,
        position_covariance=cov,
        position_covariance_type=3,
    )
    lat, lon, alt, status, got_cov, cov_type = read_fix(msg)
    assert (lat, lon, alt, status, cov_type) == (59.66, 10.77, 95.5, 2, 3)
    assert got_cov.shape == (9,)
    np.testing.assert_array_equal(got_cov, cov)


def _fix(w, stamp, status=2, cov=(0.0,) * 9, cov_type=2):
    return w.make(
        "sensor_msgs/msg/NavSatFix",
        header=w.header(stamp),
        status=w.make("sensor_msgs/msg/NavSatStatus", status=status),
        latitude=59.66,
        longitude=10.77,
        position_covariance=np.asarray(cov, dtype=np.float64),
        position_covariance_type=cov_type,
    )


def test_fix_table_status_stamps_and_horizontal_std():
    t = FixTable()
    assert len(t) == 0
    assert t.horizontal_std().shape == (0,)
    diag = np.diag([4.0, 9.0, 100.0]).reshape(-1)  # east, north, up variances (m^2)
    t.add(T0 + 5, _fix(W1, T0, status=2, cov=diag))
    t.add(T0 + 6, _fix(W1, T0 + 1, status=-1, cov=diag, cov_type=0))  # unknown covariance
    negative = np.diag([-1.0, 1.0, 1.0]).reshape(-1)  # a driver's -1 "unknown" variance
    t.add(T0 + 7, _fix(W1, 0, status=0, cov=negative))
    assert len(t) == 3
    assert t.receive_ns == [T0 + 5, T0 + 6, T0 + 7]
    assert t.header_ns == [T0, T0 + 1, 0]
    assert t.status == [2, -1, 0]
    assert t.cov_type == [2, 0, 2]
    std = t.horizontal_std()
    assert std[0] == pytest.approx(math.sqrt(4.0 + 9.0))  # the vertical variance is left out
    assert math.isnan(std[1])
    assert std[2] == pytest.approx(1.0)  # the negative variance counts as 0


# -- orientation sources: quaternions ----------------------------------------------------


@pytest.mark.parametrize("kind", ["imu", "quaternion", "odometry"])
@pytest.mark.parametrize("w", [W1, W2], ids=["ros1", "ros2"])
def test_quaternion_with_roll_pitch_and_yaw_gives_them_back(kind, w):
    roll, pitch, yaw = np.radians([7.0, -12.0, 33.0])
    msg = orientation_message(kind, quaternion_msg(w, roll, pitch, yaw), w)
    assert deg(read_attitude(kind, msg)) == pytest.approx([33.0, -12.0, 7.0], abs=1e-9)


def test_quaternion_angles_follow_the_documented_signs():
    """Nose down is positive pitch, right side down positive roll, left turn positive yaw."""
    a = math.radians(10)
    # Body axes as columns, in ENU: the nose points east and 10 deg below the horizon.
    x = np.array([math.cos(a), 0.0, -math.sin(a)])
    y = np.array([0.0, 1.0, 0.0])
    nose_down = np.column_stack([x, y, np.cross(x, y)])
    # The left side 10 deg above the horizon (the right side down), nose east.
    y = np.array([0.0, math.cos(a), math.sin(a)])
    x = np.array([1.0, 0.0, 0.0])
    right_down = np.column_stack([x, y, np.cross(x, y)])
    # Nose north-east: turned 45 deg left of east.
    x = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    y = np.array([-1.0, 1.0, 0.0]) / math.sqrt(2)
    north_east = np.column_stack([x, y, np.cross(x, y)])
    for r, want in ((nose_down, (0, 10, 0)), (right_down, (0, 0, 10)), (north_east, (45, 0, 0))):
        q = W1.make(
            "geometry_msgs/msg/Quaternion", **dict(zip("xyzw", matrix_quaternion(r), strict=True))
        )
        assert deg(read_attitude("imu", orientation_message("imu", q))) == pytest.approx(
            want, abs=1e-9
        )


@settings(max_examples=40, deadline=None)
@given(
    roll=st.floats(-80, 80),
    pitch=st.floats(-80, 80),
    yaw=st.floats(-179.9, 179.9),
    scale=st.sampled_from([1.0, -1.0, 2.5, 1e-3]),
)
def test_any_quaternion_gives_its_angles(roll, pitch, yaw, scale):
    # -q is the same rotation, and a non-unit quaternion is normalised first.
    q = quaternion_msg(W1, *np.radians([roll, pitch, yaw]), scale=scale)
    got = read_attitude("quaternion", orientation_message("quaternion", q))
    assert deg(got) == pytest.approx([yaw, pitch, roll], abs=1e-7)


def test_invalid_orientations():
    q = quaternion_msg(W1, 0.1, 0.2, 0.3)
    no_orientation = np.array([-1.0, *[0.0] * 8])  # sensor_msgs/Imu: "no orientation estimate"
    imu = W1.make("sensor_msgs/msg/Imu", orientation=q, orientation_covariance=no_orientation)
    assert read_attitude("imu", imu) is None
    known = W1.make("sensor_msgs/msg/Imu", orientation=q, orientation_covariance=np.eye(3).ravel())
    assert read_attitude("imu", known) is not None
    zero = W1.make("geometry_msgs/msg/Quaternion", w=0.0)
    nan = W1.make("geometry_msgs/msg/Quaternion", x=math.nan, w=1.0)
    for kind in ("imu", "quaternion", "odometry"):
        assert read_attitude(kind, orientation_message(kind, zero)) is None
        assert read_attitude(kind, orientation_message(kind, nan)) is None


# -- NED sources: clockwise from north, degrees -----------------------------------------


def _gpsfix(w, track, pitch, roll, status=0):
    t = HEADING_TYPES["gpsfix"][w.ros]
    s = w.make(t.replace("GPSFix", "GPSStatus"), status=status)
    return w.make(t, status=s, track=track, pitch=pitch, roll=roll)


def _atteuler(w, heading, pitch, roll, error=0, mode=3):
    return w.make(ATT, heading=heading, pitch=pitch, roll=roll, error=error, mode=mode)


def _heading2(w, heading, pitch, status=0):
    sol = w.make("novatel_oem7_msgs/msg/SolutionStatus", status=status)
    return w.make(HEADING2, heading=heading, pitch=pitch, sol_status=sol)


def _relposned(w, heading_deg, flags=1 | 2 | 4 | RELPOS_HEADING_VALID):
    field = "relPosHeading" if w.ros == 1 else "rel_pos_heading"
    return w.make(RELPOS, flags=flags, **{field: round(heading_deg * 1e5)})


def test_thirty_degrees_clockwise_from_north_is_yaw_sixty():
    for w in (W1, W2):
        for kind, msg in (
            ("gpsfix", _gpsfix(w, 30.0, 0.0, 0.0)),
            ("atteuler", _atteuler(w, 30.0, 0.0, 0.0)),
            ("heading2", _heading2(w, 30.0, 0.0)),
            ("relposned", _relposned(w, 30.0)),
        ):
            assert math.degrees(read_attitude(kind, msg)[0]) == pytest.approx(60.0), kind


@pytest.mark.parametrize("w", [W1, W2], ids=["ros1", "ros2"])
def test_ned_attitude_on_every_axis_becomes_rep103_enu(w):
    """Heading 30, pitch 4 (nose up), roll -3 (NED): the whole rotation, converted by matrices."""
    roll, pitch, yaw = ned_to_enu_rpy(30.0, 4.0, -3.0)
    assert deg((yaw, pitch, roll)) == pytest.approx([60.0, -4.0, -3.0])  # the swap, by hand
    for kind, msg in (
        ("gpsfix", _gpsfix(w, 30.0, 4.0, -3.0)),
        ("atteuler", _atteuler(w, 30.0, 4.0, -3.0)),
    ):
        y, p, r = read_attitude(kind, msg)
        assert (y, p, r) == pytest.approx((yaw, pitch, roll), abs=1e-6), kind  # float32 fields
    y, p, r = read_attitude("heading2", _heading2(w, 30.0, 4.0))  # HEADING2 has no roll
    assert (y, p) == pytest.approx((yaw, pitch), abs=1e-6)
    assert math.isnan(r)


@settings(max_examples=40, deadline=None)
@given(
    heading=st.floats(0, 359.99),
    pitch=st.floats(-80, 80),
    roll=st.floats(-80, 80),
)
def test_any_ned_attitude_matches_the_matrix_conversion(heading, pitch, roll):
    want_roll, want_pitch, want_yaw = ned_to_enu_rpy(heading, pitch, roll)
    yaw, p, r = read_attitude("gpsfix", _gpsfix(W1, heading, pitch, roll))
    assert same_angle(yaw, want_yaw)
    assert (p, r) == pytest.approx((want_pitch, want_roll), abs=1e-9)
    # The bearing as a compass needle: east component sin(heading), north cos(heading).
    b = math.radians(heading)
    assert (math.cos(yaw), math.sin(yaw)) == pytest.approx((math.sin(b), math.cos(b)), abs=1e-9)


def test_gpsfix_status():
    assert read_attitude("gpsfix", _gpsfix(W1, 10.0, 0.0, 0.0, status=-1)) is None  # no fix
    for status in (0, 2, 18):  # fix, GBAS, DGPS
        assert read_attitude("gpsfix", _gpsfix(W2, 10.0, 0.0, 0.0, status=status)) is not None


def test_septentrio_do_not_use_values_and_error_bits():
    dnu = SEPTENTRIO_DO_NOT_USE
    y, p, r = read_attitude("atteuler", _atteuler(W1, 30.0, dnu, -3.0))
    assert math.degrees(y) == pytest.approx(60.0)
    assert math.isnan(p)
    assert math.degrees(r) == pytest.approx(-3.0, abs=1e-6)
    y, p, r = read_attitude("atteuler", _atteuler(W2, 30.0, 4.0, dnu))
    assert math.degrees(p) == pytest.approx(-4.0, abs=1e-6)
    assert math.isnan(r)
    assert read_attitude("atteuler", _atteuler(W1, dnu, 4.0, -3.0)) is None
    assert read_attitude("atteuler", _atteuler(W1, math.nan, 4.0, -3.0)) is None
    for error in (1, 2, 3):  # bits 0-1: the main-aux1 baseline's error code
        assert read_attitude("atteuler", _atteuler(W1, 30.0, 4.0, -3.0, error=error)) is None
    assert read_attitude("atteuler", _atteuler(W1, 30.0, 4.0, -3.0, mode=0)) is None  # no attitude


def test_legacy_capitalised_septentrio_fields_and_ros_header():
    """Older septentrio drivers spell the fields `Heading`, `Error` ... and the header
    `ROS_Header`; both spellings are read."""
    text = (
        "std_msgs/Header ROS_Header\nuint8 Error\nuint16 Mode\n"
        "float32 Heading\nfloat32 Pitch\nfloat32 Roll\n"
    )
    w = RecordingWriter("never-opened", "db3")
    w.typestore.register(get_types_from_msg(text, "legacy_septentrio/msg/AttEuler"))
    msg = w.make(
        "legacy_septentrio/msg/AttEuler",
        ROS_Header=w.header(T0),
        Mode=4,
        Heading=30.0,
        Pitch=4.0,
        Roll=-3.0,
    )
    assert header_stamp_ns(msg) == T0
    assert deg(read_attitude("atteuler", msg)) == pytest.approx([60.0, -4.0, -3.0], abs=1e-5)
    bad = w.make("legacy_septentrio/msg/AttEuler", Error=2, Mode=4, Heading=30.0)
    assert read_attitude("atteuler", bad) is None


def test_novatel_heading2_needs_a_computed_solution():
    assert read_attitude("heading2", _heading2(W1, 30.0, 4.0, status=1)) is None  # insufficient obs
    assert read_attitude("heading2", _heading2(W2, 30.0, 4.0, status=0)) is not None


@pytest.mark.parametrize("w", [W1, W2], ids=["ros1", "ros2"])
def test_ublox_relposned_heading_in_1e_5_degrees_and_its_valid_flag(w):
    y, p, r = read_attitude("relposned", _relposned(w, 195.23456))
    assert math.degrees(y) == pytest.approx(90.0 - 195.23456, abs=1e-9)
    assert math.isnan(p)
    assert math.isnan(r)
    assert read_attitude("relposned", _relposned(w, 30.0, flags=1 | 2 | 4)) is None


def test_unknown_kind():
    with pytest.raises(ValueError, match="unknown heading kind 'compass'"):
        read_attitude("compass", W1.make("sensor_msgs/msg/Imu"))


def test_every_writer_heading_type_has_a_kind():
    for kind, by_ros in HEADING_TYPES.items():
        for msgtype in by_ros.values():
            assert HEADING_KINDS_BY_TYPE[msgtype] == kind
    assert set(HEADING_KINDS_BY_TYPE.values()) == set(HEADING_TYPES)
    assert {"atteuler", "heading2", "relposned"} == BASELINE_KINDS


# -- heading tables ----------------------------------------------------------------------


def test_heading_table_counts_invalid_and_keeps_header_stamps():
    t = HeadingTable("heading2")
    for i, status in enumerate((0, 1, 0, 0)):
        msg = _heading2(W1, 10.0 * i, 1.0, status=status)
        msg.header.stamp = W1.stamp(T0 + i)
        t.add(T0 + 1000 + i, msg)
    assert len(t) == 3
    assert t.invalid == 1
    assert t.has_header
    assert t.receive_ns == [T0 + 1000, T0 + 1002, T0 + 1003]
    assert t.header_ns == [T0, T0 + 2, T0 + 3]
    assert deg(t.yaw) == pytest.approx([90.0, 70.0, 60.0])
    assert deg(t.pitch) == pytest.approx([-1.0] * 3)
    assert all(math.isnan(r) for r in t.roll)


def test_heading_table_without_headers_uses_receive_time():
    t = HeadingTable("relposned")
    t.add(T0, _relposned(W2, 30.0))
    t.add(T0 + 1, _relposned(W2, 30.0, flags=0))
    assert not t.has_header
    assert t.header_ns == t.receive_ns == [T0]
    assert t.invalid == 1


# -- base attitude from the measured angles ----------------------------------------------


def arr(*v):
    return tuple(np.array([x], dtype=np.float64) for x in v)


@pytest.mark.parametrize("kind", ["imu", "quaternion", "odometry", "gpsfix"])
def test_sensors_on_the_base_only_get_the_heading_offset(kind):
    y, p, r = base_attitude(kind, *arr(1.0, -0.05, 0.02), baseline_yaw=0.7, heading_offset=0.1)
    assert (y[0], p[0], r[0]) == pytest.approx((1.1, -0.05, 0.02))


def baseline_measurement(base_roll, base_pitch, base_yaw, baseline_yaw):
    """(yaw, REP 103 pitch) a dual-antenna receiver reports: the baseline direction in ENU."""
    d = rpy_matrix(base_roll, base_pitch, base_yaw) @ [
        math.cos(baseline_yaw),
        math.sin(baseline_yaw),
        0.0,
    ]
    elevation = math.asin(d[2])
    return math.atan2(d[1], d[0]), -elevation


@pytest.mark.parametrize("kind", sorted(BASELINE_KINDS))
def test_baseline_along_x_measures_yaw_and_pitch(kind):
    pitch = math.radians(3.0)
    for baseline_yaw in (0.0, math.pi):  # secondary antenna ahead of, or behind, the primary
        yaw, measured = baseline_measurement(0.0, pitch, 0.4, baseline_yaw)
        y, p, r = base_attitude(kind, *arr(yaw, measured, math.nan), baseline_yaw, 0.0)
        assert same_angle(y[0], 0.4)
        assert p[0] == pytest.approx(pitch, abs=1e-12)
        assert math.isnan(r[0])  # a baseline along x cannot see roll


def test_baseline_along_y_measures_roll():
    roll = math.radians(4.0)
    for baseline_yaw in (math.pi / 2, -math.pi / 2):  # secondary antenna left, or right
        yaw, measured = baseline_measurement(roll, 0.0, -2.0, baseline_yaw)
        y, p, r = base_attitude("heading2", *arr(yaw, measured, math.nan), baseline_yaw, 0.0)
        assert same_angle(y[0], -2.0)
        assert math.isnan(p[0])
        assert r[0] == pytest.approx(roll, abs=1e-12)


def test_oblique_baseline_and_heading_offset():
    pitch = math.radians(2.0)
    baseline_yaw = math.radians(25.0)
    yaw, measured = baseline_measurement(0.0, pitch, 1.0, baseline_yaw)
    y, p, r = base_attitude("relposned", *arr(yaw, measured, math.nan), baseline_yaw, 0.05)
    assert same_angle(y[0], 1.05, abs_=1e-3)  # a pitched oblique baseline tilts its bearing
    # Only the tilt along the baseline is seen: cos(25 deg) of the pitch, never more.
    along = pitch * math.cos(baseline_yaw) ** 2
    assert p[0] == pytest.approx(along, abs=1e-5)
    assert abs(p[0]) < pitch  # the old small-angle rule gave elevation / cos(25 deg) = pitch
    assert r[0] == pytest.approx(-pitch * math.cos(baseline_yaw) * math.sin(baseline_yaw), abs=1e-5)


def tilt_along(baseline_yaw, alpha):
    """R_a(alpha): a turn by alpha about the horizontal axis perpendicular to the baseline."""
    c, s = math.cos(baseline_yaw), math.sin(baseline_yaw)
    axis = np.array([-s, c, 0.0])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(alpha) * k + (1 - math.cos(alpha)) * (k @ k)


BASELINES_DEG = (0.0, 30.0, 45.0, 90.0, 135.0, -60.0)


@pytest.mark.parametrize("baseline_deg", BASELINES_DEG)
def test_baseline_tilt_decomposed_against_full_rotation(baseline_deg):
    """Non-zero yaw, pitch, roll: the result turns the baseline exactly as the true base."""
    by = math.radians(baseline_deg)
    b = np.array([math.cos(by), math.sin(by), 0.0])
    rng = np.random.default_rng(int(baseline_deg) + 100)
    for _ in range(20):
        roll, pitch = rng.uniform(-0.35, 0.35, 2)
        yaw = rng.uniform(-math.pi, math.pi)
        true = rpy_matrix(roll, pitch, yaw)
        m_yaw, m_pitch = baseline_measurement(roll, pitch, yaw, by)
        y, p, r = base_attitude("atteuler", *arr(m_yaw, m_pitch, math.nan), by, 0.0)
        got = rpy_matrix(np.nan_to_num(r[0]), np.nan_to_num(p[0]), y[0])
        np.testing.assert_allclose(got @ b, true @ b, atol=1e-12)
        # What is missing is the tilt about the baseline: the estimate differs from the truth
        # by a rotation about b (world-frame b), never by more than the true tilt.
        diff = true @ got.T
        axis_w = true @ b
        np.testing.assert_allclose(diff @ axis_w, axis_w, atol=1e-12)
        err = math.acos(np.clip((np.trace(diff) - 1) / 2, -1, 1))
        tilt = math.acos(np.clip(true[2, 2], -1, 1))
        assert err <= tilt + 1e-12


@pytest.mark.parametrize("baseline_deg", BASELINES_DEG)
def test_baseline_tilt_along_the_baseline_is_recovered_exactly(baseline_deg):
    """A base tilted only along its baseline (large angles too) is recovered in full."""
    by = math.radians(baseline_deg)
    b = np.array([math.cos(by), math.sin(by), 0.0])
    for alpha in (-0.6, -0.05, 0.2, 0.7):
        true = rz(-2.2) @ tilt_along(by, alpha)
        d = true @ b
        heading, elevation = math.atan2(d[1], d[0]), math.asin(d[2])
        y, p, r = base_attitude("heading2", *arr(heading, -elevation, math.nan), by, 0.0)
        roll, pitch, yaw = matrix_rpy(true)
        assert same_angle(y[0], yaw, abs_=1e-12)
        if abs(math.cos(by)) > 1e-6:
            assert p[0] == pytest.approx(pitch, abs=1e-12)
        else:
            assert math.isnan(p[0])
            assert abs(pitch) < 1e-12
        if abs(math.sin(by)) > 1e-6:
            assert r[0] == pytest.approx(roll, abs=1e-12)
        else:
            assert math.isnan(r[0])
            assert abs(roll) < 1e-12


def test_baseline_at_45_deg_no_longer_amplifies_the_tilt():
    """Issue 16 item 12: a pure roll seen by a 45 deg baseline was all pitch, 1.41 times."""
    by = math.radians(45.0)
    roll = math.radians(3.0)
    m_yaw, m_pitch = baseline_measurement(roll, 0.0, 0.3, by)
    _, p, r = base_attitude("relposned", *arr(m_yaw, m_pitch, math.nan), by, 0.0)
    assert math.hypot(p[0], r[0]) <= roll  # never more tilt than there is
    assert r[0] == pytest.approx(roll / 2, rel=1e-3)  # the half of it along the baseline
    assert p[0] == pytest.approx(-roll / 2, rel=1e-3)


def test_baseline_elevation_in_the_base_frame():
    """Antennas at different heights: a level base measures the baseline's own elevation."""
    by, e0 = math.radians(30.0), math.radians(5.0)
    b = np.array([math.cos(e0) * math.cos(by), math.cos(e0) * math.sin(by), math.sin(e0)])
    true = rz(0.8) @ tilt_along(by, 0.1)
    d = true @ b
    y, p, r = baseline_attitude(
        np.array([math.atan2(d[1], d[0])]), np.array([-math.asin(d[2])]), by, e0
    )
    roll, pitch, yaw = matrix_rpy(true)
    assert (y[0], p[0], r[0]) == pytest.approx((yaw, pitch, roll), abs=1e-12)


def test_baseline_without_elevation_gives_yaw_only():
    y, p, r = base_attitude("relposned", *arr(1.0, math.nan, math.nan), math.radians(45), 0.0)
    assert y[0] == pytest.approx(1.0 - math.radians(45))
    assert math.isnan(p[0])
    assert math.isnan(r[0])


# -- decoding paths: ROS 1 (genpy via MCAP) and ROS 2 recordings ----------------------------


NO_MARKING = {"quaternion", "odometry"}
"""Kinds whose messages cannot mark themselves invalid."""


@pytest.mark.parametrize("container", ["ros1-mcap", "db3"])
def test_every_kind_read_from_a_recording(tmp_path, container):
    path = tmp_path / ("d.mcap" if container == "ros1-mcap" else "d")
    roll, pitch, yaw = np.radians([7.0, -12.0, 33.0])
    with RecordingWriter(path, container) as w:
        w.write_fix("/fix", T0 + 10, 59.66, 10.77, 95.0, 2, [1.0, 4.0, 9.0], header_stamp_ns=T0)
        for kind in HEADING_TYPES:
            w.write_heading(f"/h/{kind}", T0 + 20, kind, yaw, pitch, roll, header_stamp_ns=T0 + 1)
            if kind not in NO_MARKING:
                w.write_heading(f"/h/{kind}", T0 + 30, kind, yaw, pitch, roll, valid=False)
    (rec,) = group_recordings([path])
    fixes = FixTable()
    tables = {kind: HeadingTable(kind) for kind in HEADING_TYPES}
    with RecordingReader(rec) as r:
        for m in r.messages(["/fix", *(f"/h/{k}" for k in HEADING_TYPES)]):
            if m.topic == "/fix":
                fixes.add(m.receive_ns, m.msg)
            else:
                tables[m.topic[3:]].add(m.receive_ns, m.msg)
    assert fixes.header_ns == [T0]
    assert fixes.horizontal_std()[0] == pytest.approx(math.sqrt(5.0))
    assert fixes.lat == [59.66]
    # What each kind can measure: full attitude, NED angles with or without roll, yaw only.
    measures = {"heading2": (True, True, False), "relposned": (True, False, False)}
    for kind, t in tables.items():
        assert (len(t), t.invalid) == (1, 0 if kind in NO_MARKING else 1), kind
        got = (t.yaw[0], t.pitch[0], t.roll[0])
        for g, want, measured in zip(got, (yaw, pitch, roll), measures.get(kind, (True,) * 3),
                                     strict=True):  # fmt: skip
            if measured:
                assert same_angle(g, want, abs_=1e-5), kind  # float32 and 1e-5 deg fields
            else:
                assert math.isnan(g), kind
        assert t.header_ns == ([T0 + 20] if kind == "relposned" else [T0 + 1])
