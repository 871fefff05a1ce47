"""One recording's GNSS track: clock choice, fix filtering, headings in the local frame, errors.

Recordings are real bags written with `RecordingWriter` into `tmp_path`; each test writes
only the few messages it needs.
"""

import math
import re

import numpy as np
import pytest
from drive_fixtures import FIX, LEVER, SECONDARY, TRUTH, base_pose, heading_topic, ns, write_drive
from drive_fixtures import rig as drive_rig
from pyproj import Transformer

from autolabel.bagwriter import RecordingWriter
from autolabel.errors import BagError, SyncError
from autolabel.geo import LocalFrame
from autolabel.recording.reader import RecordingReader, group_recordings
from autolabel.rig import GnssRig
from autolabel.sync.track import (
    PLAUSIBLE_OFFSET_S,
    choose_clock,
    image_header_samples,
    plausible,
    read_track,
)

T0 = 1_700_000_000 * 10**9
DT = 100_000_000  # fixes at 10 Hz
LAG = 3_000_000  # receive time lags the header stamp by 3 ms
FRAME = LocalFrame.enu(59.66, 10.77, 90.0)
GNSS = GnssRig(None, None, (0.0, 0.0, 0.0), None, 0.0)
YAW = 0.3  # direction of travel, local ENU


def path_lla(n, speed=1.0, yaw=YAW, frame=FRAME):
    """WGS84 (n, 3) of a straight drive at `speed` m/s along `yaw`, one point per fix."""
    d = speed * DT / 1e9 * np.arange(n)
    xyz = np.column_stack([d * math.cos(yaw), d * math.sin(yaw), np.zeros(n)])
    return frame.to_wgs84(xyz)


def write_fixes(w, n=10, topic="/fix", header=None, lla=None, status=None, cov=None, **kw):
    """Fix i received at T0 + i DT + LAG, header stamp `header[i]` (default T0 + i DT)."""
    lla = path_lla(n, **kw) if lla is None else lla
    for i, (lat, lon, alt) in enumerate(lla):
        w.write_fix(
            topic,
            T0 + i * DT + LAG,
            lat,
            lon,
            alt,
            2 if status is None else status[i],
            [1e-4, 1e-4, 4e-4] if cov is None else cov[i],
            header_stamp_ns=T0 + i * DT if header is None else header[i],
        )


def recording(tmp_path, fill, name="r.bag", container="ros1"):
    path = tmp_path / name
    with RecordingWriter(path, container) as w:
        fill(w)
    (rec,) = group_recordings([path])
    return rec


def track(rec, fix="/fix", heading=None, info=None, gnss=GNSS, frame=FRAME, **options):
    with RecordingReader(rec) as r:
        return read_track(r, fix, heading, info, gnss, frame, LocalFrame.enu, **options)


# -- the clock -----------------------------------------------------------------------------


def test_plausible_header_stamps():
    r = [T0, T0 + DT, T0 + 2 * DT]
    assert plausible([], []) == (True, "")
    assert plausible(r, [t - LAG for t in r]) == (True, "")
    assert plausible(r, [0, r[1], r[2]]) == (False, "1 of 3 header stamps are 0")
    late = int(PLAUSIBLE_OFFSET_S * 1e9) + 500_000_000
    assert plausible(r, [t + late for t in r]) == (
        False,
        "header stamps are +2.5 s off the recording clock",
    )
    assert plausible(r, [t - 3600 * 10**9 for t in r])[1] == (
        "header stamps are -3600.0 s off the recording clock"
    )
    # One stamp far off does not move the median: the clock is kept (the fix is rejected).
    assert plausible(r, [r[0], r[1] + 10**11, r[2]]) == (True, "")


def test_choose_clock():
    ok = ([T0, T0 + DT], [T0, T0 + DT])
    zeros = ([T0, T0 + DT], [0, 0])
    assert choose_clock("receive", {"/fix": ok}) == ("receive", "--clock receive")
    assert choose_clock("header", {"/fix": zeros}) == ("header", "--clock header")
    assert choose_clock("auto", {"/fix": ok, "/h": ok}) == (
        "header",
        "header stamps agree with the recording clock",
    )
    assert choose_clock("auto", {"/fix": ok, "/cam": zeros}) == (
        "receive",
        "/cam: 2 of 2 header stamps are 0",
    )
    assert choose_clock("auto", {}) == ("header", "header stamps agree with the recording clock")


def test_header_clock_when_every_topic_agrees(tmp_path):
    def fill(w):
        write_fixes(w)
        for i in range(10):
            w.write_heading("/h", T0 + i * DT + LAG, "imu", YAW, header_stamp_ns=T0 + i * DT)

    t, _ = track(recording(tmp_path, fill), heading="/h")
    assert (t.clock, t.clock_reason) == ("header", "header stamps agree with the recording clock")
    np.testing.assert_array_equal(t.fix_stamp_ns, T0 + DT * np.arange(10))
    np.testing.assert_array_equal(t.heading_stamp_ns, T0 + DT * np.arange(10))


def test_receive_clock_when_a_topic_is_implausible(tmp_path):
    off = 5 * 10**9

    def fill(w):
        write_fixes(w)
        for i in range(10):
            w.write_heading("/h", T0 + i * DT + LAG, "imu", YAW, header_stamp_ns=T0 + i * DT + off)

    rec = recording(tmp_path, fill)
    t, _ = track(rec, heading="/h")
    assert (t.clock, t.clock_reason) == (
        "receive",
        "/h: header stamps are +5.0 s off the recording clock",
    )
    np.testing.assert_array_equal(t.fix_stamp_ns, T0 + LAG + DT * np.arange(10))
    np.testing.assert_array_equal(t.heading_stamp_ns, T0 + LAG + DT * np.arange(10))
    # The camera's stamps take part in the vote too.
    t, _ = track(rec, image_header_samples=([T0, T0 + DT], [0, 0]), image_topic="/cam/image_raw")
    assert (t.clock, t.clock_reason) == ("receive", "/cam/image_raw: 2 of 2 header stamps are 0")
    # --clock header is obeyed, and no fix is then judged by its stamp.
    t, _ = track(rec, heading="/h", clock="header")
    assert (t.clock, t.clock_reason) == ("header", "--clock header")
    assert t.counts["fixes_used"] == 10
    np.testing.assert_array_equal(t.heading_stamp_ns, T0 + off + DT * np.arange(10))


def test_headerless_headings_keep_their_receive_time_on_the_header_clock(tmp_path):
    def fill(w):
        write_fixes(w)
        for i in range(10):
            w.write_heading("/h", T0 + i * DT + 7, "relposned", YAW)  # NAV-RELPOSNED9: no header

    t, _ = track(recording(tmp_path, fill), heading="/h")
    assert t.clock == "header"
    np.testing.assert_array_equal(t.heading_stamp_ns, T0 + 7 + DT * np.arange(10))


# -- fix filtering -------------------------------------------------------------------------


def test_fixes_are_rejected_for_the_first_reason_that_applies(tmp_path):
    n = 12
    lla = path_lla(n)
    status = [2] * n
    cov = [[1e-4, 1e-4, 4e-4]] * n
    header = list(T0 + DT * np.arange(n))
    status[1] = -1  # no fix
    lla[2, 0] = math.nan  # and status -1 too below: not_finite is checked first
    status[2] = -1
    lla[3, 1] = 200.0  # longitude out of range
    lla[4, 0] = 100.0  # latitude out of range
    cov[5] = [4.0, 4.0, 4.0]  # std sqrt(8) m
    header[7] = header[6]  # the same stamp twice: the first one is kept
    header[8] = header[8] + 10 * 10**9  # one stamp 10 s off, the median still fine
    status[9] = 1  # SBAS: exactly --min-status 1, kept
    status[10] = 0  # a plain fix, below --min-status 1

    def fill(w):
        write_fixes(w, n, lla=lla, status=status, cov=cov, header=header)

    t, _ = track(recording(tmp_path, fill), min_status=1, max_std=0.5)
    assert t.fix_reason == [
        "", "status", "not_finite", "out_of_range", "out_of_range", "std",
        "", "duplicate_stamp", "implausible_stamp", "", "status", "",
    ]  # fmt: skip
    assert t.counts["fixes"] == n
    assert t.counts["fixes_used"] == 4
    assert t.counts["fixes_rejected"] == {
        "duplicate_stamp": 1, "implausible_stamp": 1, "not_finite": 1, "out_of_range": 2,
        "status": 2, "std": 1,
    }  # fmt: skip
    assert t.fix_xyz.shape == (n, 3)
    used = [0, 6, 9, 11]
    np.testing.assert_array_equal(t.trajectory.fix_ns, np.asarray(header)[used])
    want = FRAME.to_local(*path_lla(n)[used].T)
    np.testing.assert_allclose(t.trajectory.antenna_xyz, want, atol=1e-6)


@pytest.mark.parametrize("frame", [FRAME, LocalFrame.projected("EPSG:25832")], ids=["enu", "utm"])
def test_one_fix_with_an_impossible_latitude_is_rejected_not_fatal(tmp_path, frame):
    """A receiver's garbage fix (latitude 100) is an `out_of_range` rejection; it used to make
    the conversion of every fix to the local frame raise GeoError."""
    lla = path_lla(6)
    lla[3, 0] = 100.0

    def fill(w):
        write_fixes(w, 6, lla=lla)

    t, _ = track(recording(tmp_path, fill), frame=frame)
    assert t.fix_reason == ["", "", "", "out_of_range", "", ""]
    assert np.isnan(t.fix_xyz[3]).all()
    assert np.isfinite(np.delete(t.fix_xyz, 3, axis=0)).all()
    assert t.trajectory.fix_ns.size == 5


def test_unknown_covariance_fails_a_std_limit_only_when_one_is_given(tmp_path):
    def fill(w):
        for i, (lat, lon, alt) in enumerate(path_lla(5)):
            w.write_fix("/fix", T0 + i * DT, lat, lon, alt, 2, None if i == 2 else [0.01] * 3)

    rec = recording(tmp_path, fill)
    t, _ = track(rec)
    assert t.counts["fixes_used"] == 5
    t, _ = track(rec, max_std=1.0)
    assert t.fix_reason == ["", "", "std", "", ""]
    assert t.fixes.horizontal_std()[0] == pytest.approx(math.sqrt(0.02))


def test_fixes_out_of_recording_order_are_sorted_and_counted(tmp_path):
    header = list(T0 + DT * np.arange(6))
    header[2], header[3] = header[3], header[2]

    def fill(w):
        write_fixes(w, 6, header=header)

    t, _ = track(recording(tmp_path, fill))
    assert t.counts["fixes_out_of_order"] == 1
    np.testing.assert_array_equal(t.trajectory.fix_ns, T0 + DT * np.arange(6))
    np.testing.assert_array_equal(t.fix_stamp_ns, header)  # recording order kept here


def test_fewer_than_two_fixes_pass(tmp_path):
    def fill(w):
        write_fixes(w, 5, status=[2, -1, -1, -1, -1])

    rec = recording(tmp_path, fill)
    with pytest.raises(
        SyncError,
        match=f"^{re.escape(str(rec))}: 1 of 5 fixes on /fix pass the filters "
        r"\(rejected: 4 status\); at least 2 are needed: check --min-status and --max-std$",
    ):
        track(rec)
    with pytest.raises(
        SyncError, match=r"0 of 5 fixes on /fix pass the filters \(rejected: 4 status, 1 std\)"
    ):
        track(rec, max_std=1e-6)


# -- bad topics ----------------------------------------------------------------------------


def test_fix_topic_without_decodable_messages(tmp_path):
    def fill(w):
        w.add_topic("/fix", "sensor_msgs/msg/NavSatFix")

    rec = recording(tmp_path, fill)
    with pytest.raises(
        BagError,
        match=f"^{re.escape(str(rec))}: fix topic /fix has no decodable messages \\(0 corrupt\\)$",
    ):
        track(rec)

    def corrupt(w):
        for i in range(3):
            w.write_raw("/fix", "sensor_msgs/msg/NavSatFix", T0 + i, b"\x01\x02")

    with pytest.raises(BagError, match=r"fix topic /fix has no decodable messages \(3 corrupt\)"):
        track(recording(tmp_path, corrupt, "c.bag"))


def test_corrupt_messages_are_counted_per_topic(tmp_path):
    def fill(w):
        write_fixes(w, 5)
        w.write_raw("/fix", "sensor_msgs/msg/NavSatFix", T0 + 1, b"\x00")
        w.write_heading("/h", T0, "imu", YAW)
        w.write_heading("/h", T0 + DT, "imu", YAW)
        w.write_raw("/h", "sensor_msgs/msg/Imu", T0 + 2, b"\x00")

    t, _ = track(recording(tmp_path, fill), heading="/h")
    assert t.counts["corrupt_messages"] == {"/fix": 1, "/h": 1}
    assert t.counts["fixes"] == 5


def test_heading_topic_with_only_invalid_samples(tmp_path):
    def fill(w):
        write_fixes(w, 5)
        for i in range(4):
            w.write_heading("/h", T0 + i * DT, "heading2", YAW, valid=False)

    rec = recording(tmp_path, fill)
    with pytest.raises(
        BagError,
        match=f"^{re.escape(str(rec))}: heading topic /h has no valid samples \\(4 marked invalid "
        r"by the receiver\); use --heading-topic none for course over ground$",
    ):
        track(rec, heading="/h")


# -- the local frame and headings in it ------------------------------------------------------


def test_a_new_frame_is_made_at_the_first_usable_fix(tmp_path):
    lla = path_lla(5)

    def fill(w):
        write_fixes(w, 5, lla=lla, status=[-1, 2, 2, 2, 2])

    rec = recording(tmp_path, fill)
    made = []

    def make_frame(lat, lon, alt):
        made.append((lat, lon, alt))
        return LocalFrame.enu(lat, lon, alt)

    with RecordingReader(rec) as r:
        t, frame = read_track(r, "/fix", None, None, GNSS, None, make_frame)
    assert made == [tuple(lla[1])]
    assert frame.datum == pytest.approx(tuple(lla[1]))
    np.testing.assert_allclose(t.fix_xyz[1], 0.0, atol=1e-6)
    # A dataset's frame is used as it is.
    t, same = track(rec, frame=FRAME)
    assert same is FRAME
    np.testing.assert_allclose(t.fix_xyz[0], 0.0, atol=1e-6)  # path_lla starts at FRAME's datum


def test_true_north_heading_turns_by_the_grid_convergence(tmp_path):
    """In UTM 32N, east of its central meridian (9 E), grid north is east of true north."""
    utm = LocalFrame.projected("EPSG:25832")

    def fill(w):
        write_fixes(w, 10)
        for i in range(10):
            w.write_heading("/h", T0 + i * DT, "imu", math.pi / 2, header_stamp_ns=T0 + i * DT)

    rec = recording(tmp_path, fill)
    t, _ = track(rec, heading="/h", frame=utm)
    # The meridian through the fixes, projected by pyproj directly.
    lat, lon = 59.66, 10.77
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:25832", always_xy=True)
    (x0, x1), (y0, y1) = to_utm.transform([lon, lon], [lat, lat + 1e-4])
    meridian = math.atan2(y1 - y0, x1 - x0)
    np.testing.assert_allclose(t.heading_base[0], meridian, atol=1e-6)
    convergence = math.degrees(t.heading_base[0][0]) - 90.0
    assert convergence == pytest.approx((lon - 9.0) * math.sin(math.radians(lat)), abs=0.01)
    # In the ENU plane at the datum, true north stays north.
    t, _ = track(rec, heading="/h", frame=FRAME)
    np.testing.assert_allclose(t.heading_base[0], math.pi / 2, atol=1e-6)
    assert t.heading_source == "sensor_msgs/msg/Imu"


def test_dual_antenna_heading_becomes_the_base_yaw(tmp_path):
    # Secondary antenna 1 m to the left of the primary: the baseline points 90 deg left.
    rig = GnssRig(None, None, (0.5, -0.5, 1.0), (0.5, 0.5, 1.0), math.radians(2.0))
    base_yaw = 0.4

    def fill(w):
        write_fixes(w, 10)
        for i in range(10):
            stamp = T0 + i * DT
            w.write_heading("/att", stamp, "atteuler", base_yaw + math.pi / 2, 0.0, 0.0)
            w.write_heading("/imu", stamp, "imu", base_yaw, 0.0, 0.0)

    rec = recording(tmp_path, fill)
    t, _ = track(rec, heading="/att", gnss=rig)
    yaw, pitch, roll = t.heading_base
    np.testing.assert_allclose(yaw, base_yaw + math.radians(2.0), atol=1e-5)
    assert np.isnan(pitch).all()  # a baseline along y measures roll only
    np.testing.assert_allclose(roll, 0.0, atol=1e-6)
    assert t.heading_source == "septentrio_gnss_driver/msg/AttEuler"
    # An IMU on the base is the base: only the heading offset applies.
    t, _ = track(rec, heading="/imu", gnss=rig)
    np.testing.assert_allclose(t.heading_base[0], base_yaw + math.radians(2.0), atol=1e-6)


def test_heading_samples_are_sorted_and_deduplicated(tmp_path):
    header = [T0 + k * DT for k in (0, 2, 1, 3, 3, 4)]
    yaws = [0.0, 0.2, 0.1, 0.3, 0.9, 0.4]

    def fill(w):
        write_fixes(w, 6)
        for i, (h, y) in enumerate(zip(header, yaws, strict=True)):
            w.write_heading("/h", T0 + i * DT + LAG, "imu", y, header_stamp_ns=h)
        w.write_heading("/h", T0 + 6 * DT, "imu", 1.0, valid=False)

    t, _ = track(recording(tmp_path, fill), heading="/h")
    assert t.clock == "header"
    np.testing.assert_array_equal(t.heading_stamp_ns, T0 + DT * np.arange(5))
    np.testing.assert_array_equal(t.heading_order, [0, 2, 1, 3, 5])  # the first of two stamps
    np.testing.assert_allclose(t.heading_base[0], [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-6)
    assert t.counts["heading_samples"] == 5
    assert t.counts["heading_invalid"] == 1


def test_without_a_heading_topic_yaw_is_the_course_over_ground(tmp_path):
    def fill(w):
        write_fixes(w, 10)

    rec = recording(tmp_path, fill)
    t, _ = track(rec)
    assert t.heading_source == "course_over_ground"
    assert t.headings is None
    np.testing.assert_allclose(t.heading_base[0], YAW, atol=1e-6)
    assert np.isnan(t.heading_base[1]).all()
    assert np.isnan(t.heading_base[2]).all()
    np.testing.assert_array_equal(t.heading_stamp_ns, T0 + DT // 2 + DT * np.arange(9))
    assert t.notes == [
        "r: no heading topic: yaw is the course over ground between fixes "
        "(valid only while driving forwards)"
    ]
    assert t.trajectory.heading_source == "course_over_ground"


def test_standing_still_without_a_heading_topic_gives_no_trajectory(tmp_path):
    def fill(w):
        write_fixes(w, 10, speed=0.01)

    t, _ = track(recording(tmp_path, fill))
    assert t.trajectory is None
    assert t.heading_stamp_ns.size == 0
    assert t.notes[-1] == "r: no heading samples (the robot never moved): no poses"


def test_camera_info_and_progress(tmp_path):
    def fill(w):
        write_fixes(w, 4)
        for i in range(3):
            w.write_camera_info("/info", T0 + i, 32 + i, 24, np.eye(3))

    calls = []
    t, _ = track(recording(tmp_path, fill), info="/info", advance=calls.append)
    assert t.camera_info.width == 32  # the first one
    assert calls == [1] * 7


# -- the whole drive -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["heading2", "imu"])
def test_the_trajectory_places_the_base_on_the_known_drive(tmp_path, kind):
    path = write_drive(tmp_path / "d.bag", kinds=(kind,), duration=2.0, image=None)
    (rec,) = group_recordings([path])
    gnss = drive_rig(tmp_path, SECONDARY).gnss
    assert gnss.antenna_xyz == tuple(LEVER)
    t, _ = track(rec, fix=FIX, heading=heading_topic(kind), gnss=gnss, frame=TRUTH)
    assert t.clock == "header"
    times = np.arange(0.0, 1.9, 0.15)
    poses = t.trajectory.pose_at([ns(s) for s in times])
    assert poses.valid.all()
    xyz, yaw = base_pose(times)
    np.testing.assert_allclose(poses.xyz, xyz, atol=2e-3)  # linear between fixes on a circle
    np.testing.assert_allclose(poses.yaw, yaw, atol=1e-4)


def test_gap_limits_reach_the_trajectory(tmp_path):
    def fill(w):
        write_fixes(w, 10)

    t, _ = track(recording(tmp_path, fill), max_gap=0.15, max_heading_gap=0.25)
    assert (t.trajectory.max_gap, t.trajectory.max_heading_gap) == (0.15, 0.25)
    stamps = T0 + DT * np.arange(10)
    poses = t.trajectory.pose_at([stamps[4] + DT // 2])
    assert poses.valid.all()
    t, _ = track(recording(tmp_path, fill, "b.bag"), max_gap=0.04)
    assert list(t.trajectory.pose_at([stamps[4] + DT // 2]).reason) == ["fix_gap"]


def test_image_header_samples_for_the_clock_vote(tmp_path):
    def fill(w):
        for i in range(30):
            if i == 1:
                w.write_raw("/img", "sensor_msgs/msg/CompressedImage", T0 + i * DT, b"\x00")
                continue
            w.write_compressed("/img", T0 + i * DT + LAG, b"jpeg", header_stamp_ns=T0 + i * DT)

    with RecordingReader(recording(tmp_path, fill)) as r:
        receive, header = image_header_samples(r, "/img")
        assert len(receive) == len(header) == 20  # the first 20 decodable messages
        assert receive[:2] == [T0 + LAG, T0 + 2 * DT + LAG]  # the corrupt one is skipped
        assert header[:2] == [T0, T0 + 2 * DT]
        assert image_header_samples(r, "/img", limit=3) == (
            [T0 + LAG, T0 + 2 * DT + LAG, T0 + 3 * DT + LAG],
            [T0, T0 + 2 * DT, T0 + 3 * DT],
        )


def test_heading_check_measures_the_base_course_not_the_antennas():
    from autolabel.sync.checks import heading_check

    # A gentle left arc (radius 20 m, 0.5 m/s: 2.9 deg of turn per 2 s stretch), antenna
    # 0.8 m ahead of the base and 0.3 m to the left: the antenna's own course leads the yaw.
    t = np.arange(0, 60, 0.1)
    phi = 0.5 * t / 20.0
    base = np.column_stack([20 * np.sin(phi), 20 * (1 - np.cos(phi)), np.zeros_like(t)])
    yaw = phi
    lever = np.array([0.8, 0.3, 1.2])
    c, s = np.cos(yaw), np.sin(yaw)
    antenna = base + np.column_stack(
        [c * lever[0] - s * lever[1], s * lever[0] + c * lever[1], 0 * t]
    )
    ns = (t * 1e9).astype(np.int64)
    raw = heading_check(ns, antenna, ns, yaw, 0.3)
    fixed = heading_check(ns, antenna, ns, yaw, 0.3, lever_arm=lever)
    assert raw["median_offset_deg"] > 1.0  # what the check saw before: a false mount error
    assert abs(fixed["median_offset_deg"]) < 0.05
    assert fixed["samples"] > 400


def test_heading_check_moves_the_fixes_with_roll_and_pitch_too():
    """A tall antenna on a rolling robot swings sideways: only the whole attitude undoes it.

    Straight north-east at 0.5 m/s, the antenna 1.25 m up (and 0.4 m behind), roll 1.5 deg
    and pitch 1 deg swinging with periods of 7 and 5.3 s (the demo's drive): over a 2 s
    stretch the roll moves the antenna up to 6 cm across a 1 m chord. On a drive of 3.5 s
    while the robot rolls one way (as the 20-frame demo's straight stretches did), the median
    of the stretches reads -2.7 deg, close to the 3 deg at which the check refuses a drive.
    """
    from autolabel.sync.checks import heading_check
    from autolabel.sync.trajectory import rotate_rpy

    t = np.arange(-1.5, 2.0, 0.1)
    yaw = np.full(t.size, math.radians(35.0))
    roll = math.radians(1.5) * np.sin(2 * np.pi * t / 7.0)
    pitch = math.radians(1.0) * np.sin(2 * np.pi * t / 5.3 + 1.0)
    base = np.column_stack([0.5 * t * np.cos(yaw), 0.5 * t * np.sin(yaw), np.zeros_like(t)])
    lever = np.array([-0.4, 0.0, 1.25])
    antenna = base + rotate_rpy(roll, pitch, yaw, lever)
    ns = ((t + 5.0) * 1e9).astype(np.int64)
    level = heading_check(ns, antenna, ns, yaw, 0.3, lever_arm=lever)
    whole = heading_check(ns, antenna, ns, yaw, 0.3, lever_arm=lever, pitch=pitch, roll=roll)
    assert level["median_offset_deg"] == pytest.approx(-2.73, abs=0.01)  # a false mount error
    assert whole["samples"] == level["samples"] == 15
    assert abs(whole["median_offset_deg"]) < 1e-6  # exact on a straight line
    assert whole["spread_deg"] < 1e-6
    # NaN attitude (a heading-only source) is level, as the trajectory takes it.
    nan = np.full(t.size, np.nan)
    flat = heading_check(ns, antenna, ns, yaw, 0.3, lever_arm=lever, pitch=nan, roll=nan)
    assert flat["median_offset_deg"] == level["median_offset_deg"]
