"""The recording writer: every container round-trips through an independent reader."""

import math
import sqlite3

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from autolabel.bagwriter import HEADING_KINDS, Container, RecordingWriter, encode_raw

T0 = 1_700_000_000 * 10**9


def _write(path, container, **kwargs):
    img = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    with RecordingWriter(path, container, **kwargs) as w:
        for i in range(3):
            t = T0 + i * 100_000_000
            w.write_fix("/fix", t, 59.0 + i * 1e-5, 10.0, 100.0, cov=[0.01, 0.02, 0.04])
            w.write_image("/img", t, img, "bgr8", step=20, header_stamp_ns=t - 5)
            w.write_compressed("/img/compressed", t, b"\xff\xd8bytes", "jpeg")
            for kind in HEADING_KINDS:
                w.write_heading(f"/h/{kind}", t, kind, yaw=0.25, pitch=0.01, roll=0.02)
    return img


def _read_rosbags(path):
    out = {}
    with AnyReader([path]) as r:
        for con, t, raw in r.messages():
            out.setdefault(con.topic, []).append((t, r.deserialize(raw, con.msgtype)))
    return out


@pytest.mark.parametrize("container", ["ros1", "ros1-bz2", "ros1-lz4", "db3", "mcap"])
def test_rosbags_containers_round_trip(tmp_path, container):
    path = tmp_path / ("rec.bag" if container.startswith("ros1") else "rec")
    img = _write(path, container)
    msgs = _read_rosbags(path)
    assert len(msgs) == 3 + len(HEADING_KINDS)
    t, fix = msgs["/fix"][1]
    assert t == T0 + 100_000_000
    assert fix.latitude == pytest.approx(59.00001)
    assert fix.position_covariance[4] == pytest.approx(0.02)
    assert fix.position_covariance_type == 2
    _, im = msgs["/img"][0]
    assert (im.width, im.height, im.step, im.encoding) == (6, 4, 20, "bgr8")
    assert im.header.stamp.nanosec == (T0 - 5) % 10**9
    rows = np.asarray(im.data).reshape(4, 20)
    np.testing.assert_array_equal(rows[:, :18].reshape(4, 6, 3), img)
    assert not rows[:, 18:].any()
    assert bytes(msgs["/img/compressed"][0][1].data) == b"\xff\xd8bytes"
    heading2 = msgs["/h/heading2"][0][1]
    assert heading2.heading == pytest.approx(90 - math.degrees(0.25), abs=1e-4)
    assert heading2.pitch == pytest.approx(-math.degrees(0.01), abs=1e-5)
    q = msgs["/h/imu"][0][1].orientation
    assert math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)) == pytest.approx(0.25)
    relpos = msgs["/h/relposned"][0][1]
    field = "relPosHeading" if container.startswith("ros1") else "rel_pos_heading"
    assert getattr(relpos, field) == round((90 - math.degrees(0.25)) * 1e5)


def test_ros1_mcap_reads_with_the_mcap_ros1_decoder(tmp_path):
    path = tmp_path / "rec.mcap"
    _write(path, Container.ROS1_MCAP)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros1"
        decoded = {
            ch.topic: (msg.log_time, dec) for _, ch, msg, dec in reader.iter_decoded_messages()
        }
    t, fix = decoded["/fix"]
    assert t == T0 + 200_000_000
    assert fix.latitude == pytest.approx(59.00002)
    assert fix.header.stamp.to_nsec() == T0 + 200_000_000
    att = decoded["/h/atteuler"][1]
    assert att.heading == pytest.approx(90 - math.degrees(0.25), abs=1e-4)
    assert decoded["/img"][1].step == 20


def test_single_file_and_stripped_definitions(tmp_path):
    path = tmp_path / "rec.db3"
    _write(path, "db3", single_file=True, strip_definitions=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.db3"]
    with sqlite3.connect(path) as db:
        assert db.execute("SELECT COUNT(*) FROM message_definitions").fetchone() == (0,)
    db.close()
    mcap = tmp_path / "rec.mcap"
    _write(mcap, "mcap", single_file=True)
    assert len(_read_rosbags(mcap)["/fix"]) == 3


def test_writer_refuses_existing_paths_and_bad_options(tmp_path):
    (tmp_path / "x.bag").write_bytes(b"")
    with (
        pytest.raises(FileExistsError, match="exists already"),
        RecordingWriter(tmp_path / "x.bag"),
    ):
        pass
    with pytest.raises(ValueError, match="single_file applies"):
        RecordingWriter(tmp_path / "y.bag", "ros1", single_file=True)
    with (
        RecordingWriter(tmp_path / "z.bag") as w,
        pytest.raises(ValueError, match="unknown heading"),
    ):
        w.write_heading("/h", T0, "compass", 0.0)


def test_make_fills_defaults_and_rejects_unknown_fields(tmp_path):
    w = RecordingWriter(tmp_path / "x.bag")
    fix = w.make("sensor_msgs/msg/NavSatFix", latitude=1.5)
    assert fix.latitude == 1.5
    assert fix.position_covariance.shape == (9,)
    assert fix.header.frame_id == ""
    with pytest.raises(TypeError, match="no field"):
        w.make("sensor_msgs/msg/NavSatFix", lat=1.0)


def test_encode_raw_layouts():
    bgr = np.zeros((4, 6, 3), np.uint8)
    bgr[..., 0], bgr[..., 1], bgr[..., 2] = 10, 20, 30
    assert encode_raw(bgr, "rgb8")[0, 0].tolist() == [30, 20, 10]
    assert encode_raw(bgr, "rgba8")[0, 0].tolist() == [30, 20, 10, 255]
    mosaic = encode_raw(bgr, "bayer_grbg8")
    assert mosaic[:2, :2].tolist() == [[20, 30], [10, 20]]
    assert encode_raw(bgr, "nv21").shape == (6, 6)
    assert encode_raw(bgr, "uyvy").shape == (4, 6, 2)
    grey = np.full((4, 6, 3), 128, np.uint8)
    y = encode_raw(grey, "yuyv")[..., 0]
    assert np.all(y == round(16 + 219 * 128 / 255))  # BT.601 limited range
