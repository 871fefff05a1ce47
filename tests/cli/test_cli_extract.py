"""`autolabel info` and `autolabel extract` through the command line."""

import json

import pandas as pd
import pytest
from click.testing import CliRunner
from drive_fixtures import FIX, IMAGE, LEVER, SECONDARY, write_drive

from autolabel.cli import main


def _run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result


def _rig_file(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(
        '[camera]\nintrinsics = "camera_info"\nxyz = [0.3, 0.0, 1.0]\nrpy_deg = [0, 20, 0]\n'
        f'[gnss]\nfix_topic = "{FIX}"\nheading_topic = "/h/heading2"\n'
        f"antenna_xyz = {LEVER.tolist()}\nsecondary_antenna_xyz = {SECONDARY.tolist()}\n"
    )
    return path


def test_info_lists_topics_and_choices(tmp_path):
    path = write_drive(tmp_path / "drive", "mcap", kinds=("heading2", "imu"))
    result = _run("info", path, "-q")
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].startswith("drive  [ros2]")
    row = next(line for line in lines if line.strip().startswith(FIX))
    assert row.split()[1:5] == ["sensor_msgs/msg/NavSatFix", "30", "10.00", "Hz"]
    assert row.split()[-1] == "fix"
    assert any("heading (heading2)" in line for line in lines)
    assert f"  image: {IMAGE}" in lines
    assert "  heading: /h/heading2 (ranks first)" in lines
    i = lines.index("  heading candidates, best first:")
    assert (
        lines[i + 1]
        == "    1. /h/heading2: dual-antenna GNSS attitude, frame 'gnss', earth-referenced"
    )
    assert lines[i + 2] == "    2. /h/imu: earth-referenced IMU, frame 'gnss', earth-referenced"
    as_json = _run("info", path, "-q", "--json")
    assert as_json.exit_code == 0, as_json.output
    (drive,) = json.loads(as_json.stdout)
    fix = next(t for t in drive["topics"] if t["name"] == FIX)
    assert (fix["count"], fix["use"]) == (30, "fix")
    assert fix["rate_hz"] == pytest.approx(10.0)
    assert [c["topic"] for c in drive["heading_candidates"]] == ["/h/heading2", "/h/imu"]
    assert drive["choice"]["heading"] == "/h/heading2 (ranks first)"


def test_info_on_the_real_bags(shared_data):
    bags = shared_data / "bags"
    result = _run("info", bags / "husky_gnss_imu.bag", bags / "aruco_images.bag", "-q")
    assert result.exit_code == 0, result.output
    assert "/imu/data" in result.output
    assert "  11865" in result.output
    assert "heading (odometry)" in result.output
    assert "  image: /raspicam_node/image/compressed" in result.output


def test_extract_end_to_end(tmp_path):
    path = write_drive(tmp_path / "drive.bag", kinds=("heading2", "imu"))
    out = tmp_path / "ds"
    result = _run(
        "extract", path, "-o", out, "--rig", _rig_file(tmp_path), "--every-distance", "0.5"
    )
    assert result.exit_code == 0, result.output
    assert "drive: 5 frames (dropped: every_distance 10)" in result.output
    frames = pd.read_parquet(out / "frames.parquet")
    assert len(frames) == 5  # one frame in three: 0.6 m apart
    assert (out / frames["image_path"][0]).is_file()
    manifest = json.loads((out / "dataset.json").read_text())
    stage = manifest["stages"]["extract"]
    assert stage["command_line"].startswith("autolabel ")
    assert stage["params"]["options"]["every_distance"] == 0.5
    again = _run(
        "extract", path, "-o", out, "--rig", _rig_file(tmp_path), "--every-distance", "0.5"
    )
    assert again.exit_code == 0
    assert "already complete (5 frames); nothing to do" in again.output
    # Without the option it ran with, a re-run takes the recorded one instead of refusing
    plain = _run("extract", path, "-o", out, "--rig", _rig_file(tmp_path))
    assert plain.exit_code == 0, plain.output
    assert "already complete (5 frames)" in plain.output
    other = _run("extract", path, "-o", out, "--rig", _rig_file(tmp_path), "--stride", "2")
    assert other.exit_code == 1
    assert "--overwrite" in other.output
    quiet = _run("extract", path, "-o", tmp_path / "q", "--rig", _rig_file(tmp_path), "-q")
    assert quiet.exit_code == 0
    assert quiet.output == ""


def test_errors_are_one_line_with_exit_code_1(tmp_path):
    path = write_drive(tmp_path / "drive.bag", image=None)
    result = _run("extract", path, "-o", tmp_path / "ds", "-q", "--heading-topic", "/h/heading2")
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("autolabel: error: ")
    assert "no image topic (sensor_msgs/Image or CompressedImage); topics: " in lines[0]
    assert "pass --track-only to extract the GNSS track alone" in lines[0]
    missing = _run("info", tmp_path / "nope.bag")
    assert missing.exit_code == 1
    assert "nope.bag: recording not found" in missing.output
    refused = _run("extract", path, "-o", tmp_path / "t", "-q", "--track-only")
    assert refused.exit_code == 0
    other = _run("extract", path, "-o", tmp_path / "t", "-q", "--track-only", "--max-gap", "1")
    assert other.exit_code == 1
    assert "pass --overwrite to replace the dataset" in other.output
    assert (
        _run(
            "extract",
            path,
            "-o",
            tmp_path / "t",
            "-q",
            "--track-only",
            "--max-gap",
            "1",
            "--overwrite",
        ).exit_code
        == 0
    )


def test_husky_drive_track_only(shared_data, tmp_path):
    """A real GNSS + IMU drive without a camera: the GNSS outputs alone."""
    bag = shared_data / "bags" / "husky_gnss_imu.bag"
    out = tmp_path / "husky"
    info = _run("info", bag, "-q")
    assert (
        "    1. /imu/data: earth-referenced IMU, frame 'imu_link', earth-referenced" in info.output
    )
    assert (
        "    2. /husky_velocity_controller/odom: wheel odometry, frame 'base_link' in 'odom', "
        "not earth-referenced"
    ) in info.output
    assert "  heading: /imu/data (ranks first)" in info.output
    # extract picks the IMU, and its unmounted attitude is refused before it labels anything
    picked = _run("extract", bag, "-o", out, "--track-only", "-q")
    assert picked.exit_code == 1
    assert "median |roll| from /imu/data is 89.5 deg; likely the IMU mount" in picked.output
    result = _run("extract", bag, "-o", out, "--track-only", "--heading-topic", "none")
    assert result.exit_code == 0, result.output
    assert "course over ground" in result.output
    gnss = pd.read_parquet(out / "gnss.parquet")
    fixes = gnss[gnss["kind"] == "fix"]
    assert len(fixes) == 989
    assert fixes["used"].all()
    assert set(fixes["fix_status"]) == {1}
    assert fixes["horizontal_std_m"].min() == pytest.approx(1.131, abs=1e-3)  # sqrt(0.64 * 2)
    span = (fixes["stamp_ns"].max() - fixes["stamp_ns"].min()) / 1e9
    assert span == pytest.approx(395, abs=1)
    extent = max(fixes["x_m"].max() - fixes["x_m"].min(), fixes["y_m"].max() - fixes["y_m"].min())
    assert 50 < extent < 500
    headings = gnss[gnss["kind"] == "heading"]
    assert len(headings) > 500  # course over ground while the Husky drives
    assert fixes["base_x_m"].notna().mean() > 0.9
    assert pd.read_parquet(out / "frames.parquet").empty
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["recordings"][0]["clock"] == "header"
    assert "camera" not in manifest


def test_track_only_takes_a_rig_without_camera(tmp_path):
    path = write_drive(tmp_path / "drive.bag", image=None)
    rig = tmp_path / "gnss_only.toml"
    rig.write_text(
        f'[gnss]\nfix_topic = "{FIX}"\nheading_topic = "/h/heading2"\n'
        f"antenna_xyz = {LEVER.tolist()}\nsecondary_antenna_xyz = {SECONDARY.tolist()}\n"
    )
    done = _run("extract", path, "-o", tmp_path / "t", "--rig", rig, "--track-only", "-q")
    assert done.exit_code == 0, done.output
    refused = _run("extract", path, "-o", tmp_path / "f", "--rig", rig, "-q")
    assert refused.exit_code == 1
    assert "[camera].intrinsics: missing" in refused.output


def test_info_and_extract_say_a_ros1_bag_is_cut_short(tmp_path, monkeypatch):
    import re

    import drive_fixtures

    whole = write_drive(tmp_path / "drive.bag", "ros1", duration=3.0)
    data = whole.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) * 2 // 3])
    info = _run("info", whole, cut, "-q")
    assert info.exit_code == 0, info.output
    assert "cut short or damaged: " in info.output
    assert re.search(r"cut\.bag: truncated at byte \d+ of \d+", info.output)
    # ROS 1 spelling, and each topic's own time range
    row = next(line for line in info.output.splitlines() if line.strip().startswith(FIX))
    assert "sensor_msgs/NavSatFix " in row
    assert "/msg/" not in info.output
    assert re.search(r"22:13:20\.\d{3} \.\. 22:13:22\.\d{3}", row)
    extracted = _run("extract", cut, "-o", tmp_path / "ds", "-q")
    assert extracted.exit_code == 1
    assert "cut short or damaged" in extracted.output
    assert "--track-only" not in extracted.output
    assert not (tmp_path / "ds").exists()
    # two drives an hour apart are separate drives, each with its time range
    monkeypatch.setattr(drive_fixtures, "T0", drive_fixtures.T0 + 3600 * 10**9)
    later = write_drive(tmp_path / "later.bag", "ros1", duration=2.0)
    both = _run("info", whole, later, "-q")
    assert both.exit_code == 0, both.output
    last = both.output.strip().splitlines()[-1]
    assert last.startswith("2 separate drives (their times do not overlap")
    assert "drive 2023-11-14 22:13:20" in last
    assert "later 2023-11-14 23:13:20" in last
