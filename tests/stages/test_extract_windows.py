"""A long drive as one task per time window gives the dataset a serial one-task extract writes.

Real ROS 1 bags (drive_fixtures: frames at 5 Hz), windows of 0.4-0.6 s, so a 3 s drive is
several tasks; the process executor with 2 workers, and (slow) a real 2-worker LocalCluster.
"""

import inspect
import json
import shutil

import pyarrow.parquet as pq
import pytest
from drive_fixtures import damaged_copy, rig, write_drive
from test_executors_drives import _contents

from autolabel.dataset import Dataset
from autolabel.recording.reader import RecordingReader, group_recordings
from autolabel.stages.executors import use_executor
from autolabel.stages.extract import drive as drive_module
from autolabel.stages.extract import windows
from autolabel.stages.extract.stage import ExtractOptions, _local_frame_maker, extract
from autolabel.stages.options import parse_options
from autolabel.stages.pipeline import run

SAMPLED = ExtractOptions(every_distance=0.5, stride=2, start=0.3)
"""Sampling that depends on the frame kept before (every-distance) and on the message index."""


def _dataset(root):
    """The dataset's tables and files, and its manifest without the command line."""
    manifest = json.loads((root / "dataset.json").read_text())
    manifest["stages"]["extract"].pop("command_line")
    return _contents(root), manifest


def _extract(bag, out, rig_, options, kind="process", jobs=2, window_s=0.5):
    with use_executor(kind):
        return extract([bag], out, rig_, options, jobs=jobs, window_s=window_s)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    base = tmp_path_factory.mktemp("window")
    bag = write_drive(base / "drive.bag", duration=3.0)
    return bag, rig(base)


@pytest.fixture(scope="module")
def serial(drive, tmp_path_factory):
    bag, rig_ = drive
    out = tmp_path_factory.mktemp("serial") / "ds"
    _extract(bag, out, rig_, SAMPLED, "serial", jobs=1, window_s=None)
    return out


def _plan(bag, rig_, options, window_s, root):
    (rec,) = group_recordings([bag])
    frame, make = _local_frame_maker(options)
    root.mkdir(exist_ok=True)
    return windows.plan(rec, Dataset(root), rig_, rig_.gnss, options, frame, make, None, window_s)


def test_the_plan_splits_the_drive_and_keeps_short_drives_whole(drive, tmp_path):
    bag, rig_ = drive
    plan, frame = _plan(bag, rig_, SAMPLED, 0.5, tmp_path / "a")
    assert frame is not None
    assert plan is not None
    assert len(plan.tasks) >= 4
    kept = [i for t in plan.tasks for i, _ in t.kept]
    assert kept == [r["index"] for r in plan.rows] == sorted(kept)  # every frame, once, in order
    for a, b in zip(plan.tasks, plan.tasks[1:], strict=False):  # disjoint, in time order
        assert a.stop_ns <= b.start_ns
        assert a.first_index < b.first_index
    for t in plan.tasks:
        assert all(t.start_ns <= receive < (t.stop_ns or 2**63) for _, receive in t.kept)
    assert _plan(bag, rig_, SAMPLED, 60.0, tmp_path / "b")[0] is None


def test_windows_run_here_give_the_serial_frames_and_resume(drive, serial, tmp_path):
    """The window tasks run one after the other in this process (the workers' code path)."""
    bag, rig_ = drive
    root = tmp_path / "ds"
    plan, frame = _plan(bag, rig_, SAMPLED, 0.5, root)
    drive_module.init(str(root), rig_, rig_.gnss, SAMPLED, frame, None)
    half = len(plan.tasks) // 2
    for task in plan.tasks[:half]:  # a run killed after half its windows
        windows.run_window(task)
    written = {f: f.stat().st_mtime_ns for f in (root / "frames" / "drive").iterdir()}
    assert 0 < len(written) < len(plan.rows)
    plan, _ = _plan(bag, rig_, SAMPLED, 0.5, root)  # the rerun plans again
    plan.outputs = [windows.run_window(task) for task in plan.tasks]
    part = windows.finish(plan, Dataset(root), rig_, rig_.gnss, SAMPLED, frame, None)
    want = pq.read_table(serial / "frames.parquet")
    assert part.frames.to_pylist() == want.to_pylist()
    assert part.summary == Dataset(serial).manifest()["recordings"][0]
    files = _contents(root)[1]
    assert files == {k: v for k, v in _contents(serial)[1].items() if k.startswith("frames/")}
    assert {f: f.stat().st_mtime_ns for f in written} == written  # not written again


@pytest.mark.slow
def test_windows_on_process_workers_give_the_serial_dataset_and_resume(drive, serial, tmp_path):
    bag, rig_ = drive
    out = tmp_path / "ds"
    result = _extract(bag, out, rig_, SAMPLED)
    want = _dataset(serial)
    assert _dataset(out) == want
    assert 0 < result.frames < 15
    assert result.dropped["every_distance"] > 0
    # what a run killed in its later windows leaves: their frames missing, a write cut short,
    # no tables, the stage not complete; the rerun redoes those windows and keeps the rest
    frames = sorted((out / "frames" / "drive").iterdir())
    for f in frames[len(frames) // 2 :]:
        f.unlink()
    (out / "frames" / "drive" / ".drive-000099.jpg.abc123.tmp").write_bytes(b"cut")
    (out / "frames.parquet").unlink()
    ds = Dataset(out)
    ds.set_stage("extract", {**ds.stage("extract"), "complete": False})
    kept = {f: f.stat().st_mtime_ns for f in frames[: len(frames) // 2]}
    again = _extract(bag, out, rig_, SAMPLED)
    assert again.resumed
    assert _dataset(out) == want
    assert {f: f.stat().st_mtime_ns for f in kept} == kept  # not written again


@pytest.mark.slow
def test_a_corrupt_image_in_a_window_still_gives_the_serial_dataset(drive, tmp_path):
    """A cut-off JPEG (found only when stored) shifts the every-distance choices after it."""
    bag, rig_ = drive
    bad = tmp_path / "bad.bag"
    with damaged_copy(bag, bad):
        pass
    options = ExtractOptions(every_distance=0.15)
    _extract(bad, tmp_path / "serial", rig_, options, "serial", jobs=1, window_s=None)
    result = _extract(bad, tmp_path / "ds", rig_, options)
    assert result.dropped["corrupt_image"] == 1
    assert result.dropped["corrupt_message"] == 1
    assert _dataset(tmp_path / "ds") == _dataset(tmp_path / "serial")


@pytest.mark.slow
def test_windows_on_a_local_dask_cluster_give_the_serial_dataset(drive, serial, tmp_path):
    pytest.importorskip("distributed")
    bag, rig_ = drive
    shutil.rmtree(tmp_path / "ds", ignore_errors=True)
    _extract(bag, tmp_path / "ds", rig_, SAMPLED, "dask")
    assert _dataset(tmp_path / "ds") == _dataset(serial)


@pytest.mark.parametrize(
    ("container", "name"),
    [("ros1", "d.bag"), ("ros1-mcap", "d.mcap")],  # rosbags' reader (ROS 2 too), mcap's
)
def test_the_reader_reads_a_receive_time_range(container, name, tmp_path):
    """The range [start, stop) of a real recording: what the whole stream has in it, in order."""
    path = write_drive(tmp_path / name, container, duration=1.0)
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as reader:
        every = [(m.topic, m.receive_ns) for m in reader.messages(list(reader.topics))]
        lo, hi = every[len(every) // 3][1], every[2 * len(every) // 3][1]
        span = [(m.topic, m.receive_ns) for m in reader.messages(list(reader.topics), lo, hi)]
    assert span == [m for m in every if lo <= m[1] < hi]
    assert 0 < len(span) < len(every)


def test_run_takes_the_window_from_the_pipeline_table(drive, tmp_path, monkeypatch):
    """`[pipeline.extract] window-s` (as `autolabel extract --window-s`) reaches `run`'s extract."""
    bag, rig_ = drive
    seen = []
    plan_drives = windows.plan_drives

    def spy(*args, **kwargs):
        seen.append(inspect.signature(plan_drives).bind(*args, **kwargs).arguments["window_s"])
        return plan_drives(*args, **kwargs)

    monkeypatch.setattr(windows, "plan_drives", spy)
    table = {"stages": ["extract"], "executor": "serial", "extract": {"window-s": 1.5}}
    run(rig_, [bag], tmp_path / "ds", parse_options(table))
    assert seen == [1.5]
    run(rig_, [bag], tmp_path / "ds2", parse_options({**table, "extract": {}}))
    assert seen == [1.5, windows.DEFAULT_WINDOW_S]
