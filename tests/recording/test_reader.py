"""Reading recordings: containers, topics, frames in every encoding, heading messages, bad input."""

import math

import cv2
import numpy as np
import pytest
from drive_fixtures import FIX, IMAGE, T0, card_image, write_drive

from autolabel.bagwriter import RecordingWriter, encode_raw
from autolabel.errors import BagError, CorruptFrame, UnsupportedEncoding
from autolabel.recording.frames import RAW_ENCODINGS, check_encoding, compressed_frame, decode_raw
from autolabel.recording.gnss import base_attitude, read_attitude
from autolabel.recording.msgdefs import HERE as MSGDEFS
from autolabel.recording.reader import RecordingReader, group_recordings, select_topic

# -- frames -----------------------------------------------------------------------------

CARD = card_image(48, 32)
EIGHT = ["mono8", "bgr8", "rgb8", "bgra8", "rgba8", "8UC1", "8UC3", "8UC4"]
SIXTEEN = ["mono16", "bgr16", "rgb16", "bgra16", "rgba16", "16UC1", "16UC3"]
BAYER = [f"bayer_{p}{d}" for p in ("rggb", "bggr", "gbrg", "grbg") for d in (8, 16)]
YUV = ["uyvy", "yuv422", "yuyv", "yuv422_yuy2", "nv12", "nv21"]


def _expected(encoding, card):
    grey = encoding in {"mono8", "mono16", "8UC1", "16UC1"}
    return cv2.cvtColor(card, cv2.COLOR_BGR2GRAY) if grey else card


def _layout(card, encoding):
    generic = {
        "8UC1": "mono8",
        "8UC3": "bgr8",
        "8UC4": "bgra8",
        "16UC1": "mono16",
        "16UC3": "bgr16",
    }
    return encode_raw(card, generic.get(encoding, encoding))


def _roundtrip(tmp_path, container, card, encodings, pad=6, bigendian=False):
    """Write each encoding as a sensor_msgs/Image with padded rows, read it back decoded."""
    path = tmp_path / ("rec.bag" if container == "ros1" else "rec")
    with RecordingWriter(path, container) as w:
        for i, enc in enumerate(encodings):
            pixels = _layout(card, enc)
            row = pixels.shape[1] * (pixels.shape[2] if pixels.ndim == 3 else 1) * pixels.itemsize
            w.write_image(f"/{i}", T0 + i, pixels, enc, step=row + pad, is_bigendian=bigendian)
    (rec,) = group_recordings([path])
    out = {}
    with RecordingReader(rec) as r:
        for m in r.messages([f"/{i}" for i in range(len(encodings))]):
            msg = m.msg
            assert msg.step > msg.width  # padded
            out[msg.encoding] = decode_raw(
                msg.width, msg.height, msg.encoding, msg.step, msg.data, bool(msg.is_bigendian)
            )
    return out


@pytest.mark.parametrize("container", ["ros1", "db3"])
def test_8_bit_encodings_decode_exactly(tmp_path, container):
    out = _roundtrip(tmp_path, container, CARD, EIGHT)
    for enc in EIGHT:
        np.testing.assert_array_equal(out[enc], _expected(enc, CARD), err_msg=enc)


@pytest.mark.parametrize("bigendian", [False, True])
def test_16_bit_encodings_stay_16_bit(tmp_path, bigendian):
    card16 = CARD.astype(np.uint16) * 257 + np.arange(48, dtype=np.uint16)[None, :, None]
    out = _roundtrip(tmp_path, "mcap", card16, SIXTEEN, bigendian=bigendian)
    for enc in SIXTEEN:
        assert out[enc].dtype == np.uint16, enc
        if enc in {"mono16", "16UC1"}:
            assert out[enc].ndim == 2
            continue
        np.testing.assert_array_equal(out[enc], card16, err_msg=enc)


def test_bayer_patterns_demosaic_to_the_right_colours(tmp_path):
    card16 = CARD.astype(np.uint16) * 257
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    out8 = _roundtrip(tmp_path / "a", "ros1", CARD, [e for e in BAYER if e.endswith("8")])
    out16 = _roundtrip(tmp_path / "b", "ros1", card16, [e for e in BAYER if e.endswith("16")])
    inner = (slice(2, 14), slice(2, 14))  # inside the first (blue) bar, away from edges
    for enc, img in {**out8, **out16}.items():
        assert img.shape == (32, 48, 3), enc
        want = CARD if img.dtype == np.uint8 else card16
        np.testing.assert_array_equal(img[inner], want[inner], err_msg=enc)
        np.testing.assert_array_equal(img[2:14, 34:46], want[2:14, 34:46], err_msg=enc)  # red


def test_yuv_encodings_decode_within_rounding(tmp_path):
    out = _roundtrip(tmp_path, "ros1", CARD, YUV)
    for enc in YUV:
        img = out[enc]
        assert img.shape == CARD.shape, enc
        for rows, cols in ((slice(2, 14), slice(2, 14)), (slice(18, 30), slice(18, 30))):
            diff = np.abs(img[rows, cols].astype(int) - CARD[rows, cols].astype(int))
            assert diff.max() <= 3, enc


def test_every_rosbags_image_encoding_is_covered():
    from rosbags.image.image import ENCODINGMAP

    assert set(ENCODINGMAP) <= set(RAW_ENCODINGS)
    assert set(EIGHT + SIXTEEN + BAYER + YUV) <= set(RAW_ENCODINGS)


def test_corrupt_and_unsupported_raw_images():
    with pytest.raises(
        CorruptFrame, match="mono16 image 32x2 needs rows of 64 bytes; got step 96 and 100 bytes"
    ):
        decode_raw(32, 2, "mono16", 96, bytes(100))
    with pytest.raises(CorruptFrame, match="odd size"):
        decode_raw(31, 2, "yuyv", 62, bytes(124))
    with pytest.raises(
        UnsupportedEncoding, match=r"/depth: image encoding '32FC1' is not a camera"
    ):
        check_encoding("32FC1", "/depth")


def test_compressed_bytes_pass_through_with_their_size():
    jpeg = cv2.imencode(".jpg", CARD)[1].tobytes()
    frame = compressed_frame("rgb8; jpeg compressed bgr8", jpeg)
    assert frame.data == jpeg
    assert (frame.width, frame.height, frame.ext, frame.stored_as) == (48, 32, ".jpg", "jpeg")
    png = cv2.imencode(".png", CARD)[1].tobytes()
    assert compressed_frame("png", png)[1:4] == (".png", 48, 32)
    bmp = cv2.imencode(".bmp", CARD)[1].tobytes()
    converted = compressed_frame("bmp", bmp)
    assert converted.stored_as == "png:bgr8"
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(converted.data, np.uint8), -1), CARD)
    with pytest.raises(CorruptFrame, match="truncated or corrupt JPEG"):
        compressed_frame("jpeg", jpeg[: len(jpeg) // 2])
    with pytest.raises(CorruptFrame, match="truncated or corrupt PNG"):
        compressed_frame("png", png[:-20])
    with pytest.raises(CorruptFrame, match="OpenCV cannot decode"):
        compressed_frame("jpeg", b"not an image at all")
    with pytest.raises(CorruptFrame, match="format 'jpeg': 0 bytes OpenCV cannot decode"):
        compressed_frame("jpeg", b"")  # a driver's empty message


def test_real_jpeg_frame_passes_through_unchanged(shared_data):
    (rec,) = group_recordings([shared_data / "bags" / "aruco_images.bag"])
    with RecordingReader(rec) as r:
        (m,) = list(r.messages(["/raspicam_node/image/compressed"]))
        info = next(iter(r.messages(["/raspicam_node/camera_info"]))).msg
    data = bytes(memoryview(m.msg.data))
    frame = compressed_frame(m.msg.format, data)
    assert m.msg.format == "jpg"
    assert frame.data == data
    assert (frame.width, frame.height) == (info.width, info.height) == (1280, 960)
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert decoded.shape[:2] == (frame.height, frame.width)


# -- heading messages -------------------------------------------------------------------


def test_ned_headings_become_enu_yaw():
    """Clockwise-from-north headings: north is yaw 90 deg, east 0, west 180; nose up: pitch < 0."""
    w = RecordingWriter("x.bag")
    status = w.make("novatel_oem7_msgs/msg/SolutionStatus", status=0)
    for heading, yaw in ((0.0, 90.0), (90.0, 0.0), (270.0, -180.0), (200.0, -110.0)):
        msg = w.make(
            "novatel_oem7_msgs/msg/HEADING2", heading=heading, pitch=5.0, sol_status=status
        )
        y, p, r = read_attitude("heading2", msg)
        assert math.degrees(y) % 360 == pytest.approx(yaw % 360)
        assert math.degrees(p) == pytest.approx(-5.0)
        assert math.isnan(r)
    bad = w.make("novatel_oem7_msgs/msg/HEADING2", heading=10.0, sol_status=w.make(
        "novatel_oem7_msgs/msg/SolutionStatus", status=1))  # fmt: skip
    assert read_attitude("heading2", bad) is None


def test_septentrio_do_not_use_and_errors():
    w = RecordingWriter("x.bag")
    att = "septentrio_gnss_driver/msg/AttEuler"
    ok = w.make(att, heading=45.0, pitch=-2e10, roll=1.5, mode=3)
    y, p, r = read_attitude("atteuler", ok)
    assert math.degrees(y) == pytest.approx(45.0)
    assert math.isnan(p)
    assert math.degrees(r) == pytest.approx(1.5)
    assert read_attitude("atteuler", w.make(att, heading=-2e10, mode=3)) is None
    assert read_attitude("atteuler", w.make(att, heading=45.0, mode=3, error=1)) is None
    assert read_attitude("atteuler", w.make(att, heading=45.0, mode=0)) is None


def test_ublox_relposned_needs_its_heading_valid_flag():
    for ros, field in ((1, "relPosHeading"), (2, "rel_pos_heading")):
        w = RecordingWriter("x.bag" if ros == 1 else "x", "ros1" if ros == 1 else "db3")
        t = "ublox_msgs/msg/NavRELPOSNED9"
        msg = w.make(t, flags=256 | 4 | 1, **{field: 4_500_000})  # 45 deg
        assert math.degrees(read_attitude("relposned", msg)[0]) == pytest.approx(45.0)
        assert read_attitude("relposned", w.make(t, flags=4 | 1, **{field: 4_500_000})) is None


def test_orientation_sources():
    w = RecordingWriter("x.bag")
    half = math.radians(30) / 2
    q = w.make("geometry_msgs/msg/Quaternion", z=math.sin(half), w=math.cos(half))
    imu = w.make("sensor_msgs/msg/Imu", orientation=q)
    assert [math.degrees(a) for a in read_attitude("imu", imu)] == pytest.approx([30, 0, 0])
    cov = np.array([-1.0, *[0.0] * 8])
    assert (
        read_attitude(
            "imu", w.make("sensor_msgs/msg/Imu", orientation=q, orientation_covariance=cov)
        )
        is None
    )
    assert (
        read_attitude("quaternion", w.make("geometry_msgs/msg/QuaternionStamped")) is None
    )  # zero
    fix = w.make("gps_common/msg/GPSFix", track=180.0, pitch=0.0, roll=0.0)
    assert math.degrees(read_attitude("gpsfix", fix)[0]) == pytest.approx(-90.0)


def test_baseline_attitude_to_the_base():
    yaw, pitch, roll = (np.array([v]) for v in (1.0, -0.05, np.nan))
    y, p, r = base_attitude("heading2", yaw, pitch, roll, baseline_yaw=0.0, heading_offset=0.1)
    assert (y[0], p[0]) == pytest.approx((1.1, -0.05))
    assert np.isnan(r[0])
    # a baseline pointing left: its yaw is the base's + 90 deg, its rise is the base's roll
    y, p, r = base_attitude(
        "heading2", yaw, pitch, roll, baseline_yaw=math.pi / 2, heading_offset=0
    )
    assert y[0] == pytest.approx(1.0 - math.pi / 2)
    assert np.isnan(p[0])
    assert r[0] == pytest.approx(0.05)  # left antenna higher: left side up, positive roll
    y, p, _ = base_attitude("imu", yaw, pitch, roll, baseline_yaw=math.pi / 2, heading_offset=0)
    assert (y[0], p[0]) == pytest.approx((1.0, -0.05))  # the IMU is the base's own attitude


def test_real_heading2_stream(shared_data):
    (rec,) = group_recordings([shared_data / "bags" / "novatel_heading2.bag"])
    with RecordingReader(rec) as r:
        msgs = [m.msg for m in r.messages(["/novatel/oem7/heading2"])]
    assert len(msgs) == 12
    angles = [read_attitude("heading2", m) for m in msgs]
    for m, (yaw, pitch, _) in zip(msgs, angles, strict=True):
        assert math.degrees(yaw) == pytest.approx(90.0 - m.heading, abs=1e-9)
        assert math.degrees(pitch) == pytest.approx(-m.pitch, abs=1e-9)
    yaws = np.degrees([a[0] for a in angles])
    assert np.ptp(yaws) < 0.05  # a static dual-antenna baseline heading 195.23 deg
    assert yaws.mean() == pytest.approx(90.0 - 195.236, abs=0.01)


# -- recordings and topics ----------------------------------------------------------------


def test_split_files_group_into_one_recording(tmp_path):
    for name in ("drive_1.bag", "drive_0.bag", "other.bag", "drive_10.bag"):
        write_drive(tmp_path / name, duration=0.5)
    recs = group_recordings(
        [tmp_path / n for n in ("drive_1.bag", "other.bag", "drive_0.bag", "drive_10.bag")]
    )
    assert [r.name for r in recs] == ["drive", "other"]
    assert [p.name for p in recs[0].paths] == ["drive_0.bag", "drive_1.bag", "drive_10.bag"]
    with RecordingReader(recs[0]) as r:
        assert r.topics[FIX].msgcount == 15
        times = [m.receive_ns for m in r.messages([FIX])]
    assert times == sorted(times)


def test_single_storage_files_and_ros2_folders(tmp_path):
    for container in ("db3", "mcap"):
        single = write_drive(tmp_path / f"s.{container}", container, duration=0.5, single_file=True)
        folder = write_drive(tmp_path / container, container, duration=0.5)
        for path in (single, folder):
            (rec,) = group_recordings([path])
            assert rec.container == "ros2"
            with RecordingReader(rec) as r:
                assert r.topics[IMAGE].msgcount == 3
                assert r.start_ns == T0  # the camera_info
                assert r.time_ranges()[FIX] == (T0 + 3_000_000, T0 + 403_000_000)


def test_ros1_mcap_is_read_with_the_mcap_decoder(tmp_path):
    path = write_drive(tmp_path / "d.mcap", "ros1-mcap", duration=0.5, kinds=("atteuler",))
    (rec,) = group_recordings([path])
    assert rec.container == "ros1-mcap"
    with RecordingReader(rec) as r:
        assert r.topics["/h/atteuler"].msgtype == "septentrio_gnss_driver/msg/AttEuler"
        msg = next(m.msg for m in r.messages(["/h/atteuler"]))
    assert type(msg).__module__ != "rosbags"  # genpy, from mcap-ros1-support
    assert read_attitude("atteuler", msg)[0] == pytest.approx(0.3, abs=1e-6)


def test_topic_selection(tmp_path):
    path = write_drive(tmp_path / "d.bag", duration=0.5, kinds=("imu", "heading2"))
    with RecordingWriter(tmp_path / "e.bag") as w:
        w.add_topic("/empty/fix", "sensor_msgs/msg/NavSatFix")
        w.write_fix(FIX, T0, 59.0, 10.0)
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as r:
        topics = r.topics
    assert select_topic(rec, topics, "image", None) == IMAGE
    assert select_topic(rec, topics, "fix", "/gnss/fix") == FIX
    with pytest.raises(
        BagError,
        match=r"2 heading topics, choose one with --heading-topic: /h/heading2 "
        r"\(novatel_oem7_msgs/msg/HEADING2, 10\), /h/imu \(sensor_msgs/msg/Imu, 10\)",
    ):
        select_topic(rec, topics, "heading", None)
    with pytest.raises(BagError, match=r"no topic '/gps' \(--fix-topic\); fix topics: /gnss/fix"):
        select_topic(rec, topics, "fix", "/gps")
    with pytest.raises(BagError, match="topic /h/imu is sensor_msgs/msg/Imu, not a fix topic"):
        select_topic(rec, topics, "fix", "/h/imu")
    (empty,) = group_recordings([tmp_path / "e.bag"])
    with RecordingReader(empty) as r:
        assert r.topics["/empty/fix"].msgcount == 0
        assert select_topic(empty, r.topics, "fix", None) == FIX  # empty topics are no candidates
        with pytest.raises(
            BagError,
            match=r"topic /empty/fix has no messages; choose another with --fix-topic "
            r"\(/gnss/fix \(sensor_msgs/msg/NavSatFix, 1\)\)",
        ):
            select_topic(empty, r.topics, "fix", "/empty/fix")


# -- bad input ---------------------------------------------------------------------------


def test_missing_and_unknown_paths(tmp_path):
    with pytest.raises(BagError, match=r"nothere.bag: recording not found"):
        group_recordings([tmp_path / "nothere.bag"])
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(BagError, match=r"notes.txt: not a recording \(expected a .bag"):
        group_recordings([tmp_path / "notes.txt"])
    folder = write_drive(tmp_path / "r2", "db3", duration=0.3)
    (folder / "metadata.yaml").unlink()
    with pytest.raises(
        BagError,
        match=r"r2: ROS 2 bag folder without metadata.yaml; restore it, or give the storage "
        r"file\(s\) inside directly \(r2.db3\)",
    ):
        group_recordings([folder])
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(20))
    with pytest.raises(BagError, match=r"junk\.mcap: not a readable MCAP file"):
        group_recordings([tmp_path / "junk.mcap"])


def _truncate(path, fraction=0.6):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


def test_truncated_ros1_bag_is_read_up_to_the_cut(tmp_path):
    """Its header points past the end: no index; the chunks before the cut are read (test_bag1)."""
    path = write_drive(tmp_path / "d.bag", duration=1.0)
    _truncate(path)
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as r:
        (damage,) = r.damage
        assert damage.truncated or damage.summary_missing
        assert all(m.msg is not None for m in r.messages(list(r.topics)))


@pytest.mark.parametrize(
    ("container", "options"), [("ros1-mcap", {}), ("mcap", {"single_file": True})]
)
def test_truncated_mcap_is_read_up_to_the_cut(tmp_path, container, options):
    """A recorder that crashed: no summary; read what is whole (see test_salvage.py)."""
    path = write_drive(tmp_path / "d.mcap", container, duration=1.0, **options)
    _truncate(path, 0.999)
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as r:
        (damage,) = r.damage
        assert damage.summary_missing or damage.truncated
        assert r.topics[FIX].msgcount > 0
        assert all(m.msg is not None for m in r.messages([FIX]))


def test_corrupt_db3(tmp_path):
    path = write_drive(tmp_path / "d.db3", "db3", duration=1.0, single_file=True)
    data = bytearray(path.read_bytes())
    data[:16] = b"definitely nope!"
    path.write_bytes(bytes(data))
    (rec,) = group_recordings([path])
    with pytest.raises(BagError, match=r"d.db3: not a ROS 2 SQLite bag \(it does not start wi"):
        RecordingReader(rec).__enter__()


def test_types_missing_from_old_db3_need_msg_dir(tmp_path):
    path = write_drive(tmp_path / "old", "db3", duration=0.5, strip_definitions=True)
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as r:
        r.check_decodable(FIX)  # a standard type: rosbags knows it
        with pytest.raises(
            BagError,
            match=r"topic /h/heading2 has type novatel_oem7_msgs/msg/HEADING2, whose definition "
            r"the recording does not carry; give its .msg files with --msg-dir DIR",
        ):
            list(r.messages(["/h/heading2"]))
    from autolabel.recording.msgdefs import types_from_dir

    with RecordingReader(rec, types_from_dir(MSGDEFS / "ros2")) as r:
        msgs = [m.msg for m in r.messages(["/h/heading2"])]
    assert len(msgs) == 10
    assert msgs[0].heading == pytest.approx(90 - math.degrees(0.3), abs=1e-4)
    with pytest.raises(BagError, match=r"no \.msg files found"):
        types_from_dir(tmp_path)


def test_undecodable_messages_are_yielded_with_their_error(tmp_path):
    path = tmp_path / "d.bag"
    with RecordingWriter(path) as w:
        w.write_fix(FIX, T0, 59.0, 10.0)
        w.write_raw(FIX, "sensor_msgs/msg/NavSatFix", T0 + 1, b"\x01\x02")
        w.write_fix(FIX, T0 + 2, 59.0, 10.0)
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as r:
        msgs = list(r.messages([FIX]))
    assert [m.msg is None for m in msgs] == [False, True, False]
    assert msgs[1].error


def test_real_husky_bag_topics_and_times(shared_data):
    (rec,) = group_recordings([shared_data / "bags" / "husky_gnss_imu.bag"])
    with RecordingReader(rec) as r:
        counts = {t.name: t.msgcount for t in r.topics.values()}
        ranges = r.time_ranges()
    assert counts == {"/fix": 989, "/imu/data": 11865, "/husky_velocity_controller/odom": 3952}
    first, last = ranges["/fix"]
    assert (last - first) / 1e9 == pytest.approx(395, abs=1)
