"""Drives in several files: a camera bag and a GNSS bag of one drive are one recording."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from drive_fixtures import FIX, frame_times, rig, write_drive

from autolabel.cli import main
from autolabel.dataset import Dataset
from autolabel.errors import BagError
from autolabel.recording.containers import group_recordings
from autolabel.recording.drive import group_drives
from autolabel.stages.extract.stage import ExtractOptions, extract

POSE_COLUMNS = ["stamp_ns", "x_m", "y_m", "z_m", "yaw_deg", "gap_s", "heading_gap_s"]


@pytest.mark.parametrize(("cam", "gnss"), [("db3", "ros1"), ("ros1-mcap", "mcap")])
def test_a_camera_bag_and_a_gnss_bag_give_the_dataset_of_one_file(tmp_path, cam, gnss):
    one = write_drive(tmp_path / "one.bag", "ros1")
    cam_path = write_drive(
        tmp_path / ("cam.mcap" if cam == "ros1-mcap" else "cam"), cam, kinds=(), fixes=False
    )
    gnss_path = write_drive(tmp_path / ("gnss.bag" if gnss == "ros1" else "gnss"), gnss, image=None)
    single = extract([one], tmp_path / "ds1", rig(tmp_path), ExtractOptions())
    joined = extract([cam_path, gnss_path], tmp_path / "ds2", rig(tmp_path), ExtractOptions())
    assert len(joined.recordings) == 1
    rec = joined.recordings[0]
    assert rec["name"] == "cam"
    assert rec["container"] == f"{'ros1-mcap' if cam == 'ros1-mcap' else 'ros2'}+" + (
        "ros1" if gnss == "ros1" else "ros2"
    )
    assert rec["topics"] == single.recordings[0]["topics"]
    assert joined.frames == single.frames == len(frame_times())
    a = Dataset(tmp_path / "ds1").read().to_pandas()
    b = Dataset(tmp_path / "ds2").read().to_pandas()
    np.testing.assert_array_equal(a["stamp_ns"], b["stamp_ns"])
    np.testing.assert_allclose(a[POSE_COLUMNS], b[POSE_COLUMNS], atol=1e-9)
    assert (tmp_path / "ds2" / b["image_path"][0]).read_bytes() == (
        tmp_path / "ds1" / a["image_path"][0]
    ).read_bytes()


def test_a_topic_in_two_files_of_one_drive_is_an_error_naming_both(tmp_path):
    one = write_drive(tmp_path / "one.bag", "ros1")
    gnss = write_drive(tmp_path / "gnss.bag", "ros1", image=None)
    with pytest.raises(BagError, match=rf"one\.bag and .*gnss\.bag both hold {FIX} over the same"):
        extract([one, gnss], tmp_path / "ds", rig(tmp_path), ExtractOptions())


def test_only_overlapping_files_are_joined(tmp_path):
    cam = write_drive(tmp_path / "cam.bag", kinds=(), fixes=False)
    gnss = write_drive(tmp_path / "gnss.bag", image=None)
    (drive,) = group_drives(group_recordings([cam, gnss]))
    assert drive.paths == (cam, gnss)
    assert [p.name for p in drive.parts] == ["cam", "gnss"]
    assert group_drives(group_recordings([cam])) == group_recordings([cam])


def test_a_camera_without_gnss_extracts_frames_without_poses(tmp_path):
    cam = write_drive(tmp_path / "cam.bag", kinds=(), fixes=False)
    result = extract([cam], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    assert result.frames == len(frame_times())
    rec = result.recordings[0]
    assert rec["frames_without_pose"] == len(frame_times())
    assert rec["topics"]["fix"] is None
    assert any("no GNSS topic: frames are extracted without poses" in n for n in result.notes)
    frames = Dataset(tmp_path / "ds").read().to_pandas()
    assert frames[["x_m", "y_m", "yaw_deg"]].isna().all().all()
    assert (frames["attitude"] == "").all()
    assert "local_frame" not in Dataset(tmp_path / "ds").manifest()
    # they get views, without masks
    views = CliRunner().invoke(
        main, ["views", str(tmp_path / "ds"), "--size", "16x12", "-j", "1", "-q"]
    )
    assert views.exit_code == 0, views.output
    table = pq.read_table(tmp_path / "ds" / "views.parquet")
    assert table.num_rows == len(frame_times())
    assert table.column("mask_path").null_count == table.num_rows


def test_no_fix_topic_at_all_never_asks_for_fix_topic(tmp_path):
    path = write_drive(tmp_path / "imu.bag", kinds=("imu",), fixes=False, image=None)
    with pytest.raises(BagError, match=r"no sensor_msgs/NavSatFix topic with messages$"):
        extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions(track_only=True))
