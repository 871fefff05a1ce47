"""The extract stage on real recordings of a known drive: poses, files, tables, resume."""

import json
import math
import os
import shutil
from datetime import UTC, datetime, timedelta, timezone

import cv2
import numpy as np
import pandas as pd
import pytest
from drive_fixtures import (
    FIX,
    IMAGE,
    INFO,
    T0,
    TRUTH,
    antenna_xyz,
    base_pose,
    card_image,
    copy_messages,
    damaged_copy,
    frame_times,
    heading_topic,
    rig,
    write_drive,
)

from autolabel.bagwriter import HEADING_KINDS, RecordingWriter
from autolabel.camera import load_camera
from autolabel.dataset import Dataset, read_png
from autolabel.errors import BagError, DatasetError, SyncError
from autolabel.geo import LocalFrame
from autolabel.stages.extract.stage import ExtractOptions, extract
from autolabel.transform import wrap_angle


def _name(container):
    return (
        "drive.bag"
        if container.startswith("ros1") and container != "ros1-mcap"
        else ("drive.mcap" if container == "ros1-mcap" else "drive")
    )


def assert_poses_match(root, atol=1e-3):
    """Every frame's base pose equals the drive's, converted into the dataset's frame."""
    ds = Dataset(root)
    frames = ds.read().to_pandas()
    assert len(frames) > 0
    frame = LocalFrame.from_dict(ds.manifest()["local_frame"])
    t = (frames["stamp_ns"].to_numpy() - T0) / 1e9
    xyz, yaw = base_pose(t)
    llh = TRUTH.to_wgs84(xyz)
    expected = frame.to_local(llh[:, 0], llh[:, 1], llh[:, 2])
    got = frames[["x_m", "y_m", "z_m"]].to_numpy()
    np.testing.assert_allclose(got, expected, atol=atol)
    np.testing.assert_allclose(frames["lat_deg"], llh[:, 0], atol=1e-8)
    np.testing.assert_allclose(frames["lon_deg"], llh[:, 1], atol=1e-8)
    true_yaw = frame.local_yaw(llh[:, 0], llh[:, 1], yaw)
    err = wrap_angle(np.radians(frames["yaw_deg"].to_numpy()) - true_yaw)
    assert np.max(np.abs(err)) < 1e-5
    return frames


@pytest.mark.parametrize("container", ["ros1", "ros1-bz2", "ros1-lz4", "db3", "mcap", "ros1-mcap"])
def test_poses_equal_the_trajectory_in_every_container(tmp_path, container):
    path = write_drive(tmp_path / _name(container), container)
    result = extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    frames = assert_poses_match(tmp_path / "ds")
    assert result.frames == len(frame_times()) == len(frames)
    assert result.dropped == {}
    assert set(frames["clock"]) == {"header"}
    assert set(frames["heading_source"]) == {"novatel_oem7_msgs/msg/HEADING2"}
    np.testing.assert_array_equal(frames["stamp_ns"], [T0 + round(t * 1e9) for t in frame_times()])
    # JPEG bytes are stored exactly as recorded
    jpeg = cv2.imencode(".jpg", card_image())[1].tobytes()
    first = tmp_path / "ds" / frames["image_path"][0]
    assert first.suffix == ".jpg"
    assert first.read_bytes() == jpeg
    assert set(frames["width"]) == {32}
    assert set(frames["height"]) == {24}


@pytest.fixture(scope="module")
def all_kinds(tmp_path_factory):
    root = tmp_path_factory.mktemp("kinds")
    return root, write_drive(root / "drive.bag", "ros1", kinds=HEADING_KINDS)


@pytest.mark.parametrize("kind", HEADING_KINDS)
def test_every_heading_kind_gives_the_base_yaw(tmp_path, all_kinds, kind):
    root, path = all_kinds
    options = ExtractOptions(heading_topic=heading_topic(kind))
    extract([path], tmp_path / "ds", rig(root), options)
    frames = assert_poses_match(tmp_path / "ds")
    assert frames["heading_source"].str.contains(kind[:4], case=False).all() or kind in {
        "quaternion",
        "odometry",
        "relposned",
    }


def test_dual_antenna_baseline_across_the_robot(tmp_path):
    """A baseline pointing left (+y) reports the base yaw + 90 deg; the rig undoes it."""
    secondary = (0.2, 1.1, 1.2)
    path = write_drive(tmp_path / "drive.bag", kinds=("atteuler",), secondary=secondary)
    extract([path], tmp_path / "ds", rig(tmp_path, secondary=secondary), ExtractOptions())
    assert_poses_match(tmp_path / "ds")


def test_grid_convergence_in_a_projected_crs(tmp_path):
    """In UTM the yaw is grid yaw: the base's own track (a circle's chord) agrees with it."""
    path = write_drive(tmp_path / "drive.bag", duration=6.0)
    extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions(crs="EPSG:25832"))
    frames = assert_poses_match(tmp_path / "ds")
    ds = Dataset(tmp_path / "ds")
    assert ds.manifest()["local_frame"] == {"kind": "crs", "crs": "EPSG:25832"}
    assert frames["x_m"].iloc[0] > 500_000  # UTM eastings
    x, y, yaw = (frames[c].to_numpy() for c in ("x_m", "y_m", "yaw_deg"))
    chord = np.degrees(np.arctan2(np.diff(y), np.diff(x)))
    mid = yaw[:-1] + np.degrees(wrap_angle(np.radians(yaw[1:] - yaw[:-1]))) / 2
    assert np.max(np.abs(chord - mid)) < 0.01  # degrees; convergence here is ~1.5 deg
    true_heading = np.degrees(base_pose((frames["stamp_ns"] - T0) / 1e9)[1])
    assert np.mean(yaw - true_heading) == pytest.approx(1.53, abs=0.02)


def test_raw_frames_are_decoded_to_png(tmp_path):
    path = write_drive(tmp_path / "drive", "mcap", image="raw", encoding="rgb8")
    extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    frames = assert_poses_match(tmp_path / "ds")
    assert set(frames["encoding"]) == {"rgb8"}
    assert set(frames["stored_as"]) == {"png:bgr8"}
    image = read_png(tmp_path / "ds" / frames["image_path"][0])
    np.testing.assert_array_equal(image, card_image())


def test_mono16_stays_16_bit_and_row_padding_is_dropped(tmp_path):
    card = (np.arange(24 * 32, dtype=np.uint32).reshape(24, 32) * 83 % 65536).astype(np.uint16)
    path = write_drive(tmp_path / "drive", "db3", image="raw", encoding="mono16", raw=card, step=70)
    extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    frames = Dataset(tmp_path / "ds").read().to_pandas()
    assert set(frames["stored_as"]) == {"png:mono16"}
    image = read_png(tmp_path / "ds" / frames["image_path"][0])
    assert image.dtype == np.uint16
    np.testing.assert_array_equal(image, card)


def test_dataset_tables_and_manifest(tmp_path):
    path = write_drive(tmp_path / "drive.bag", kinds=("heading2", "imu"))
    options = ExtractOptions(heading_topic=heading_topic("heading2"))
    extract([path], tmp_path / "ds", rig(tmp_path), options, command_line="autolabel extract x")
    ds = Dataset(tmp_path / "ds")
    m = ds.manifest()
    assert m["tool"]["name"] == "autolabel"
    assert m["stages"]["extract"]["complete"] is True
    assert m["stages"]["extract"]["command_line"] == "autolabel extract x"
    assert m["rig"]["gnss"]["antenna_xyz"] == [0.2, 0.3, 1.2]
    assert m["inputs"][0]["size"] == path.stat().st_size
    assert len(m["inputs"][0]["sha256"]) == 64
    assert m["recordings"][0]["topics"] == {
        "image": IMAGE, "fix": FIX, "heading": "/h/heading2", "camera_info": INFO,
    }  # fmt: skip
    assert m["camera"] == {
        "intrinsics": "camera/camera_info.yaml",
        "xyz": [0.3, 0.0, 1.0],
        "rpy_deg": pytest.approx([0.0, 20.0, 0.0]),
    }
    camera = load_camera(tmp_path / "ds" / m["camera"]["intrinsics"])
    assert (camera.width, camera.height) == (32, 24)
    gnss = pd.read_parquet(tmp_path / "ds" / "gnss.parquet")
    fixes = gnss[gnss["kind"] == "fix"]
    assert len(fixes) == 30
    assert fixes["used"].all()
    assert fixes["horizontal_std_m"].iloc[0] == pytest.approx(math.sqrt(2e-4))
    assert len(fixes["position_covariance"].iloc[0]) == 9
    headings = gnss[gnss["kind"] == "heading"]
    assert len(headings) == 60
    assert headings["pitch_deg"].abs().max() < 1e-6
    # base poses at the fixes come from the same trajectory
    t = (fixes["stamp_ns"].to_numpy() - T0) / 1e9
    llh = TRUTH.to_wgs84(base_pose(t)[0])
    frame = LocalFrame.from_dict(m["local_frame"])
    expected = frame.to_local(llh[:, 0], llh[:, 1], llh[:, 2])
    np.testing.assert_allclose(fixes[["base_x_m", "base_y_m", "base_z_m"]], expected, atol=1e-3)


def test_rig_calibration_file_is_copied(tmp_path):
    calib = tmp_path / "camera_info.yaml"
    from autolabel.camera.formats import write_camera_info_yaml

    write_camera_info_yaml(
        calib, 32, 24, "plumb_bob", [0, 0, 0, 0, 0], [20, 0, 16, 0, 20, 12, 0, 0, 1]
    )
    (tmp_path / "mycam.yaml").write_bytes(calib.read_bytes())
    path = write_drive(tmp_path / "drive.bag")
    r = rig(tmp_path, intrinsics="mycam.yaml", max_incidence_deg=50.0)
    extract([path], tmp_path / "ds", r, ExtractOptions())
    m = Dataset(tmp_path / "ds").manifest()
    assert m["camera"]["intrinsics"] == "camera/mycam.yaml"
    assert m["camera"]["max_incidence_deg"] == pytest.approx(50.0)
    assert (tmp_path / "ds" / "camera" / "mycam.yaml").read_bytes() == calib.read_bytes()
    assert (tmp_path / "ds" / "camera" / "camera_info.yaml").is_file()  # the recorded one too


def test_subsampling_options(tmp_path):
    path = write_drive(tmp_path / "drive.bag", duration=6.0)
    r = rig(tmp_path)
    by_distance = extract([path], tmp_path / "a", r, ExtractOptions(every_distance=0.55))
    frames = Dataset(tmp_path / "a").read().to_pandas()
    steps = np.hypot(np.diff(frames["x_m"]), np.diff(frames["y_m"]))
    assert steps.min() >= 0.55
    assert steps.max() < 0.55 + 0.2 + 1e-6  # frames come every 0.2 m at 1 m/s
    assert by_distance.dropped["every_distance"] == 30 - len(frames)
    by_time = extract([path], tmp_path / "b", r, ExtractOptions(every_time=0.5))
    assert by_time.frames == 10
    stride = extract([path], tmp_path / "c", r, ExtractOptions(stride=3))
    ids = Dataset(tmp_path / "c").read().column("frame_id").to_pylist()
    assert ids == [f"drive-{i:06d}" for i in range(0, 30, 3)]
    assert stride.dropped == {"stride": 20}
    window = extract([path], tmp_path / "d", r, ExtractOptions(start=1.0, end=2.0))
    t = (Dataset(tmp_path / "d").read().column("receive_ns").to_numpy() - T0) / 1e9
    assert t.min() >= 1.0
    assert t.max() <= 2.0 + 0.003
    assert window.frames == 5
    # The same window as absolute times, in UTC and in another zone, and mixed with seconds
    utc = datetime.fromtimestamp(T0 / 1e9 + 1.0, tz=UTC)
    plus2 = utc.astimezone(timezone(timedelta(hours=2))).isoformat()
    for i, (lo, hi) in enumerate(
        [
            (utc.strftime("%Y-%m-%dT%H:%M:%S.%fZ"), (utc + timedelta(seconds=1)).isoformat()),
            (plus2, 2.0),
            (utc.replace(tzinfo=None).isoformat(sep=" "), 2.0),  # no zone: UTC
        ]
    ):
        again = extract([path], tmp_path / f"abs{i}", r, ExtractOptions(start=lo, end=hi))
        assert again.frames == 5, (lo, hi)
        same = Dataset(tmp_path / f"abs{i}").read().column("receive_ns").to_numpy()
        assert np.array_equal(same, Dataset(tmp_path / "d").read().column("receive_ns"))


def test_frames_outside_gnss_or_across_gaps_are_dropped_not_extrapolated(tmp_path):
    path = tmp_path / "drive.bag"
    card = cv2.imencode(".jpg", card_image())[1].tobytes()
    with RecordingWriter(path) as w:
        fix_t = [*np.arange(1.0, 2.0, 0.1), *np.arange(2.6, 3.5, 0.1)]  # a 0.6 s gap
        for t in fix_t:
            w.write_fix(FIX, T0 + round(t * 1e9), 59.66 + t * 1e-5, 10.77, 90.0)
        for t in np.arange(0.0, 4.0, 0.05):
            w.write_heading("/h", T0 + round(t * 1e9), "heading2", math.pi / 2)  # north
        for t in [0.5, 1.55, 2.3, 3.05, 3.8]:
            w.write_compressed(IMAGE, T0 + round(t * 1e9), card)
    result = extract([path], tmp_path / "ds", None, ExtractOptions())
    assert result.frames == 2
    assert result.dropped == {"fix_gap": 1, "outside_gnss": 2}
    gaps = Dataset(tmp_path / "ds").read().column("gap_s").to_pylist()
    assert gaps == pytest.approx([0.05, 0.05])


def test_fix_filters(tmp_path):
    path = tmp_path / "drive.bag"
    card = cv2.imencode(".jpg", card_image())[1].tobytes()
    with RecordingWriter(path) as w:
        for i, t in enumerate(np.arange(0.0, 2.0, 0.1)):
            status = 0 if i % 4 == 1 else 2
            std2 = 0.04 if i % 4 == 2 else 1e-4
            w.write_fix(
                FIX, T0 + round(t * 1e9), 59.66 + t * 1e-5, 10.77, 90.0, status, [std2, std2, std2]
            )
        for t in np.arange(0.0, 2.0, 0.05):
            w.write_heading("/h", T0 + round(t * 1e9), "imu", 0.0)
        w.write_compressed(IMAGE, T0 + 500_000_000, card)
    extract([path], tmp_path / "ds", None, ExtractOptions(min_status=2, max_std=0.1, max_gap=0.5))
    gnss = Dataset(tmp_path / "ds").read("gnss.parquet").to_pandas()
    fixes = gnss[gnss["kind"] == "fix"]
    assert (fixes["reject_reason"] == "status").sum() == 5
    assert (fixes["reject_reason"] == "std").sum() == 5
    assert fixes["used"].sum() == 10
    frames = Dataset(tmp_path / "ds").read().to_pandas()
    assert frames["fix_status"].tolist() == [2]
    with pytest.raises(
        SyncError, match=r"0 of 20 fixes on /gnss/fix pass the filters \(rejected: 20 status\); "
    ):
        extract([path], tmp_path / "ds2", None, ExtractOptions(min_status=3))


def test_reject_reason_is_the_first_failing_check(tmp_path):
    # receivers publish "no fix" as status -1 with a NaN position
    path = tmp_path / "drive.bag"
    with RecordingWriter(path) as w:
        for i, t in enumerate(np.arange(0.0, 2.0, 0.1)):
            lat, status = (math.nan, -1) if i % 5 == 3 else (59.66 + t * 1e-5, 2)
            w.write_fix(FIX, T0 + round(t * 1e9), lat, 10.77, 90.0, status, [1e-4] * 3)
        for t in np.arange(0.0, 2.0, 0.05):
            w.write_heading("/h", T0 + round(t * 1e9), "imu", 0.0)
    extract([path], tmp_path / "ds", None, ExtractOptions(min_status=0, track_only=True))
    gnss = Dataset(tmp_path / "ds").read("gnss.parquet").to_pandas()
    fixes = gnss[gnss["kind"] == "fix"]
    expected = ["not_finite" if i % 5 == 3 else "" for i in range(20)]
    assert fixes["reject_reason"].tolist() == expected


def test_course_over_ground_without_a_heading_topic(tmp_path):
    path = write_drive(tmp_path / "drive.bag", kinds=())
    result = extract([path], tmp_path / "ds", rig(tmp_path, secondary=None), ExtractOptions())
    assert any("course over ground" in n for n in result.notes)
    frames = Dataset(tmp_path / "ds").read().to_pandas()
    assert set(frames["heading_source"]) == {"course_over_ground"}
    # the course is the antenna's: 0.2 m ahead of the base on a 10 m circle it runs
    # atan(0.2 / 9.7) = 1.2 deg outside the base's yaw
    t = (frames["stamp_ns"].to_numpy() - T0) / 1e9
    dt = 1e-4
    v = antenna_xyz(t + dt) - antenna_xyz(t - dt)
    course = np.arctan2(v[:, 1], v[:, 0])
    err = np.degrees(wrap_angle(np.radians(frames["yaw_deg"]) - course))
    assert np.max(np.abs(err)) < 0.01
    off = np.degrees(wrap_angle(np.radians(frames["yaw_deg"]) - base_pose(t)[1]))
    assert np.allclose(off, math.degrees(math.atan2(0.2, 9.7)), atol=0.01)
    manifest = Dataset(tmp_path / "ds").manifest()
    assert manifest["recordings"][0]["heading_source"] == "course_over_ground"


def test_implausible_header_stamps_fall_back_to_receive_time(tmp_path):
    hours = 3 * 3600 * 10**9
    path = write_drive(tmp_path / "drive.bag", header_offset_ns=hours)
    extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    m = Dataset(tmp_path / "ds").manifest()
    assert m["recordings"][0]["clock"] == "receive"
    assert "+10800.0 s off" in m["recordings"][0]["clock_reason"]
    frames = Dataset(tmp_path / "ds").read().to_pandas()
    assert set(frames["clock"]) == {"receive"}
    assert (frames["stamp_ns"] == frames["receive_ns"]).all()
    extract([path], tmp_path / "forced", rig(tmp_path), ExtractOptions(clock="header"))
    assert Dataset(tmp_path / "forced").manifest()["recordings"][0]["clock"] == "header"


def test_split_bags_are_one_recording_and_drives_stay_separate(tmp_path):
    whole = write_drive(tmp_path / "whole.bag", duration=3.0)
    parts = [tmp_path / "split_0.bag", tmp_path / "split_1.bag"]
    from autolabel.recording.reader import RecordingReader, group_recordings

    (rec,) = group_recordings([whole])
    with (
        RecordingReader(rec) as reader,
        RecordingWriter(parts[0]) as a,
        RecordingWriter(parts[1]) as b,
    ):
        for m in reader.messages(list(reader.topics)):
            w = a if m.receive_ns < T0 + 1_500_000_000 else b
            w.write(m.topic, m.msgtype, m.receive_ns, m.msg)
    result = extract([parts[1], parts[0]], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    assert [r["name"] for r in result.recordings] == ["split"]
    extract([whole], tmp_path / "ds-whole", rig(tmp_path), ExtractOptions())
    a = Dataset(tmp_path / "ds").read().to_pandas()
    b = Dataset(tmp_path / "ds-whole").read().to_pandas()
    assert len(a) == len(b) == 15
    np.testing.assert_allclose(
        a[["x_m", "y_m", "yaw_deg"]], b[["x_m", "y_m", "yaw_deg"]], atol=1e-9
    )
    assert a["image_path"][0] == "frames/split/split-000000.jpg"
    # files of different names whose times do not overlap are separate drives
    shutil.copy(parts[0], tmp_path / "morning.bag")
    shutil.copy(parts[1], tmp_path / "afternoon.bag")
    drives = [tmp_path / "morning.bag", tmp_path / "afternoon.bag"]
    result = extract(drives, tmp_path / "ds2", rig(tmp_path), ExtractOptions())
    assert [r["name"] for r in result.recordings] == ["morning", "afternoon"]


def test_resume_refuse_and_overwrite(tmp_path):
    path = write_drive(tmp_path / "drive.bag")
    r = rig(tmp_path)
    out = tmp_path / "ds"

    class Stop(Exception):
        pass

    seen = 0

    def advance(n):
        nonlocal seen
        seen += n
        if seen > 91 + 5:  # 30 fixes, 60 headings, 1 camera_info, then 5 frames
            raise Stop

    with pytest.raises(Stop):
        extract([path], out, r, ExtractOptions(), advance=advance)
    m = Dataset(out).manifest()
    assert m["stages"]["extract"]["complete"] is False
    assert not (out / "frames.parquet").exists()
    written = sorted((out / "frames" / "drive").iterdir())
    assert 0 < len(written) < 15
    stamps = {p.name: p.stat().st_mtime_ns for p in written}
    os.utime(written[0], ns=(1, 1))  # a file that exists is complete: never rewritten
    resumed = extract([path], out, r, ExtractOptions())
    assert resumed.resumed
    assert resumed.frames == 15
    assert written[0].stat().st_mtime_ns == 1
    assert all(p.stat().st_mtime_ns == stamps[p.name] for p in written[1:])
    assert Dataset(out).manifest()["stages"]["extract"]["complete"] is True
    again = extract([path], out, r, ExtractOptions())
    assert again.already_complete
    with pytest.raises(
        DatasetError,
        match=r"extract ran here with other parameters \(options\.stride: 1 -> 2\); "
        r"pass --overwrite",
    ):
        extract([path], out, r, ExtractOptions(stride=2))
    redone = extract([path], out, r, ExtractOptions(stride=2), overwrite=True)
    assert redone.frames == 8
    assert len(list((out / "frames" / "drive").iterdir())) == 8
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="folder is not empty and not a dataset"):
        extract([path], tmp_path / "other", r, ExtractOptions(), overwrite=True)


def test_the_dataset_loads_with_pyarrow_pandas_and_json(tmp_path):
    path = write_drive(tmp_path / "drive.bag")
    extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    import pyarrow.parquet as pq

    for name in ("frames.parquet", "gnss.parquet"):
        table = pq.read_table(tmp_path / "ds" / name)
        assert table.num_rows == len(pd.read_parquet(tmp_path / "ds" / name))
    json.loads((tmp_path / "ds" / "dataset.json").read_text())


def test_one_bad_frame_does_not_abort_the_drive(tmp_path):
    """A corrupt message and a cut-off JPEG are skipped and counted; out-of-order stamps kept."""
    path = tmp_path / "drive.bag"
    write_drive(path, duration=2.0)
    bad = tmp_path / "bad.bag"
    jpeg = cv2.imencode(".jpg", card_image())[1].tobytes()
    with damaged_copy(path, bad) as w:
        w.write_compressed(IMAGE, T0 + 1_900_000_000, jpeg, header_stamp_ns=T0 + 500_000_000)
    result = extract([bad], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    assert result.dropped == {"corrupt_image": 1, "corrupt_message": 1}
    assert result.frames == 11
    assert any("1 frames arrived out of stamp order" in n for n in result.notes)
    assert_poses_match(tmp_path / "ds")


def test_unsupported_encoding_and_empty_image_topic(tmp_path):
    path = tmp_path / "depth.bag"
    write_drive(path, image=None, duration=1.0)
    with RecordingWriter(tmp_path / "d.bag") as w:
        copy_messages(path, w)
        w.write_image("/depth", T0 + 10**8, np.zeros((4, 4), np.float32), "32FC1")
        w.add_topic("/cam/empty", "sensor_msgs/msg/CompressedImage")
    d = tmp_path / "d.bag"
    with pytest.raises(BagError, match=r"/depth: image encoding '32FC1' is not a camera image"):
        extract([d], tmp_path / "a", None, ExtractOptions(image_topic="/depth"))
    with pytest.raises(
        BagError, match=r"topic /cam/empty has no messages; choose another with --image-topic"
    ):
        extract([d], tmp_path / "b", None, ExtractOptions(image_topic="/cam/empty"))


def test_msg_dir_for_old_ros2_bags(tmp_path):
    from autolabel.recording.msgdefs import HERE

    path = write_drive(tmp_path / "old", "db3", strip_definitions=True)
    with pytest.raises(BagError, match=r"give its \.msg files with --msg-dir DIR"):
        extract([path], tmp_path / "a", rig(tmp_path), ExtractOptions())
    options = ExtractOptions(msg_dir=str(HERE / "ros2"))
    extract([path], tmp_path / "b", rig(tmp_path), options)
    assert_poses_match(tmp_path / "b")


def test_field_survey_sets_the_datum(tmp_path):
    survey = tmp_path / "centreline.csv"
    survey.write_text(
        "lat,lon,alt,row\n59.6601,10.7702,88.5,1\n59.6602,10.7702,88.6,1\n59.6603,10.7702,88.7,1\n"
    )
    path = write_drive(tmp_path / "drive.bag")
    extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions(field=str(survey)))
    frame = Dataset(tmp_path / "ds").manifest()["local_frame"]
    assert frame == {"kind": "enu", "lat_deg": 59.6601, "lon_deg": 10.7702, "alt_m": 88.5}
    assert_poses_match(tmp_path / "ds")


def test_frame_rows_stream_to_parquet_in_batches(tmp_path):
    from autolabel.stages.extract.outputs import FRAME_SCHEMA, FrameSink

    row = {f.name: None for f in FRAME_SCHEMA}
    with FrameSink(tmp_path / "f.parquet", batch=2) as sink:
        for i in range(5):
            sink.add({**row, "frame_id": f"r-{i:06d}", "index": i})
        assert len(sink.rows) == 1  # two batches written, one row queued
    table = pd.read_parquet(tmp_path / "f.parquet")
    assert table["index"].tolist() == [0, 1, 2, 3, 4]
    assert list(table.columns) == FRAME_SCHEMA.names


def test_option_errors():
    from autolabel.errors import ExtractError

    with pytest.raises(ExtractError, match="every-distance must be > 0, got -1"):
        ExtractOptions(every_distance=-1)
    with pytest.raises(ExtractError, match=r"--end 1.0 must be after --start 2.0"):
        ExtractOptions(start=2.0, end=1.0)
    with pytest.raises(ExtractError, match="--end 2024-06-01T10:00:00Z must be after"):
        ExtractOptions(start="2024-06-01T12:00:00+01:00", end="2024-06-01T10:00:00Z")
    with pytest.raises(ExtractError, match="--start 'noon': give seconds from the recording"):
        ExtractOptions(start="noon")
    with pytest.raises(ExtractError, match="clock must be auto, header or receive"):
        ExtractOptions(clock="gps")


def test_standing_still_without_heading_is_a_clear_error(tmp_path):
    path = tmp_path / "still.bag"
    card = cv2.imencode(".jpg", card_image())[1].tobytes()
    with RecordingWriter(path) as w:
        for t in np.arange(0.0, 2.0, 0.1):
            w.write_fix(FIX, T0 + round(t * 1e9), 59.66, 10.77, 90.0)
        w.write_compressed(IMAGE, T0 + 500_000_000, card)
    with pytest.raises(SyncError, match=r"never moved faster than 0\.3 m/s.*give --heading-topic"):
        extract([path], tmp_path / "ds", None, ExtractOptions())
    result = extract([path], tmp_path / "track", None, ExtractOptions(track_only=True))
    assert any("no heading samples" in n for n in result.notes)


def test_no_recording_is_one_line(tmp_path):
    with pytest.raises(BagError, match=r"^no recording given: name a \.bag, \.mcap or \.db3 file"):
        extract([], tmp_path / "ds", None, ExtractOptions())
