"""Topics of a recording: what each is for, and which one is chosen for each purpose."""

import re
from pathlib import Path

import pytest

from autolabel.bagwriter import HEADING_TYPES, RecordingWriter
from autolabel.errors import BagError
from autolabel.recording.containers import Recording
from autolabel.recording.reader import RecordingReader, group_recordings
from autolabel.recording.topics import (
    CAMERA_INFO_TYPE,
    IMAGE_TYPES,
    KIND_OPTIONS,
    TopicInfo,
    select_topic,
    topic_kind,
)

REC = Recording("drive", (Path("/data/drive_0.bag"), Path("/data/drive_1.bag")), "ros1")
WHERE = re.escape("/data/drive_0.bag, /data/drive_1.bag: ")
"""Every error starts with the recording's files."""


def topics(*specs):
    return {name: TopicInfo(name, msgtype, n) for name, msgtype, n in specs}


FIX = ("/gnss/fix", "sensor_msgs/msg/NavSatFix", 120)
FIX2 = ("/rtk/fix", "sensor_msgs/msg/NavSatFix", 80)
EMPTY_FIX = ("/old/fix", "sensor_msgs/msg/NavSatFix", 0)
IMU = ("/imu/data", "sensor_msgs/msg/Imu", 2000)
HEADING2 = ("/novatel/heading2", "novatel_oem7_msgs/msg/HEADING2", 60)
IMAGE = ("/cam/image_raw/compressed", "sensor_msgs/msg/CompressedImage", 300)
RAW = ("/cam/image_raw", "sensor_msgs/msg/Image", 300)
INFO = ("/cam/camera_info", "sensor_msgs/msg/CameraInfo", 300)
TF = ("/tf", "tf2_msgs/msg/TFMessage", 5000)


# -- what a topic is for -------------------------------------------------------------------


def test_kinds_of_message_types():
    assert {"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"} == IMAGE_TYPES
    for t in IMAGE_TYPES:
        assert topic_kind(t) == "image"
    assert topic_kind(CAMERA_INFO_TYPE) == "camera_info"
    assert topic_kind("sensor_msgs/msg/NavSatFix") == "fix"
    for by_ros in HEADING_TYPES.values():
        for t in by_ros.values():
            assert topic_kind(t) == "heading", t
    for other in ("tf2_msgs/msg/TFMessage", "gps_common/msg/GPSStatus", "sensor_msgs/NavSatFix"):
        assert topic_kind(other) is None  # un-normalised names are not guessed at


def test_topic_info_kind_and_options():
    assert TopicInfo(*IMU).kind == "heading"
    assert TopicInfo(*TF).kind is None
    assert TopicInfo(*INFO).kind == "camera_info"
    assert KIND_OPTIONS == {
        "image": "--image-topic",
        "camera_info": "[camera].info_topic",
        "fix": "--fix-topic",
        "heading": "--heading-topic",
    }


# -- choosing without a request -------------------------------------------------------------


def test_the_only_candidate_is_chosen():
    t = topics(FIX, IMU, IMAGE, INFO, TF)
    assert select_topic(REC, t, "fix", None) == "/gnss/fix"
    assert select_topic(REC, t, "heading", None) == "/imu/data"
    assert select_topic(REC, t, "image", None) == "/cam/image_raw/compressed"
    assert select_topic(REC, t, "camera_info", None) == "/cam/camera_info"


def test_no_candidate_is_none_and_empty_topics_are_no_candidates():
    assert select_topic(REC, topics(FIX, TF), "heading", None) is None
    assert select_topic(REC, topics(EMPTY_FIX, IMU), "fix", None) is None
    assert select_topic(REC, topics(EMPTY_FIX, FIX), "fix", None) == "/gnss/fix"


def test_several_candidates_need_a_choice_naming_the_option_and_listing_them():
    with pytest.raises(
        BagError,
        match=f"^{WHERE}2 fix topics, choose one with --fix-topic: "
        r"/gnss/fix \(sensor_msgs/msg/NavSatFix, 120\), "
        r"/rtk/fix \(sensor_msgs/msg/NavSatFix, 80\)$",
    ):
        select_topic(REC, topics(FIX, EMPTY_FIX, FIX2), "fix", None)  # the empty one not listed
    with pytest.raises(
        BagError, match=f"^{WHERE}2 heading topics, choose one with --heading-topic"
    ):
        select_topic(REC, topics(IMU, HEADING2), "heading", None)
    with pytest.raises(BagError, match=f"^{WHERE}2 image topics, choose one with --image-topic"):
        select_topic(REC, topics(IMAGE, RAW), "image", None)
    with pytest.raises(
        BagError, match=r"camera_info topics, choose one with \[camera\]\.info_topic"
    ):
        select_topic(REC, topics(INFO, ("/c2/info", CAMERA_INFO_TYPE, 3)), "camera_info", None)


# -- a requested topic ---------------------------------------------------------------------


def test_a_requested_topic_wins_over_the_others():
    t = topics(FIX, FIX2, IMU, HEADING2)
    assert select_topic(REC, t, "fix", "/rtk/fix") == "/rtk/fix"
    assert select_topic(REC, t, "heading", "/novatel/heading2") == "/novatel/heading2"


def test_a_missing_requested_topic_names_the_option_and_the_candidates():
    with pytest.raises(
        BagError,
        match=f"^{WHERE}no topic '/gps' \\(--fix-topic\\); "
        r"fix topics: /gnss/fix \(sensor_msgs/msg/NavSatFix, 120\), "
        r"/old/fix \(sensor_msgs/msg/NavSatFix, 0\)$",
    ):
        select_topic(REC, topics(FIX, EMPTY_FIX, IMU), "fix", "/gps")
    with pytest.raises(
        BagError, match=f"^{WHERE}no topic '/heading' \\(--heading-topic\\); heading topics: none$"
    ):
        select_topic(REC, topics(FIX), "heading", "/heading")


def test_a_requested_topic_of_the_wrong_type():
    with pytest.raises(
        BagError,
        match=f"^{WHERE}topic /imu/data is sensor_msgs/msg/Imu, not a fix topic; "
        r"fix topics: /gnss/fix \(sensor_msgs/msg/NavSatFix, 120\)$",
    ):
        select_topic(REC, topics(FIX, IMU), "fix", "/imu/data")
    with pytest.raises(
        BagError,
        match=f"^{WHERE}topic /tf is tf2_msgs/msg/TFMessage, not a heading topic; "
        "heading topics: none$",
    ):
        select_topic(REC, topics(FIX, TF), "heading", "/tf")


def test_a_requested_empty_topic_suggests_the_others():
    with pytest.raises(
        BagError,
        match=f"^{WHERE}topic /old/fix has no messages; choose another with --fix-topic "
        r"\(/gnss/fix \(sensor_msgs/msg/NavSatFix, 120\)\)$",
    ):
        select_topic(REC, topics(EMPTY_FIX, FIX), "fix", "/old/fix")
    with pytest.raises(
        BagError,
        match=f"^{WHERE}topic /old/fix has no messages; choose another with --fix-topic "
        r"\(no other candidates\)$",
    ):
        select_topic(REC, topics(EMPTY_FIX, IMU), "fix", "/old/fix")


# -- on a real recording -------------------------------------------------------------------


def test_topics_of_a_written_recording(tmp_path):
    path = tmp_path / "d.bag"
    with RecordingWriter(path) as w:
        w.add_topic("/old/fix", "sensor_msgs/msg/NavSatFix")  # declared, never published
        for i in range(3):
            w.write_fix("/gnss/fix", 10**18 + i, 59.66, 10.77)
            w.write_heading("/h/relposned", 10**18 + i, "relposned", 0.3)
            w.write_heading("/h/atteuler", 10**18 + i, "atteuler", 0.3)
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as r:
        found = r.topics
    assert {n: (t.kind, t.msgcount) for n, t in found.items()} == {
        "/old/fix": ("fix", 0),
        "/gnss/fix": ("fix", 3),
        "/h/relposned": ("heading", 3),
        "/h/atteuler": ("heading", 3),
    }
    assert select_topic(rec, found, "fix", None) == "/gnss/fix"
    assert select_topic(rec, found, "image", None) is None
    with pytest.raises(BagError, match=re.escape(f"{path}: 2 heading topics, choose one with")):
        select_topic(rec, found, "heading", None)
    with pytest.raises(BagError, match=re.escape(f"{path}: topic /old/fix has no messages")):
        select_topic(rec, found, "fix", "/old/fix")
