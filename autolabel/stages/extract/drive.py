"""One drive of the extract stage: its topics, its track, its frames; and as a worker's task.

`one_recording` is the whole of one drive's extraction. `DriveTask`, `init` and `run` run it on
a worker (process or Dask: one task per recording), which returns the drive's frames table,
GNSS columns, summary and notes for the driver to merge; `local_frame` finds the dataset's
local frame first, so every worker places its drive in the same frame a serial run would.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import pyarrow as pa

from autolabel.dataset import Dataset
from autolabel.errors import BagError, SyncError
from autolabel.geo import LocalFrame
from autolabel.recording.frames import check_encoding
from autolabel.recording.gnss import BASELINE_KINDS
from autolabel.recording.ranking import best_heading, rank_headings
from autolabel.recording.reader import Recording, RecordingReader, select_topic
from autolabel.recording.topics import spelled
from autolabel.rig import Checks, GnssRig, Rig
from autolabel.stages.extract.frames import Selection, Store, write_frames
from autolabel.stages.extract.options import NO_HEADING, ExtractOptions
from autolabel.stages.extract.outputs import (
    frame_table,
    gnss_columns,
    info_topic_for,
    plain_camera_info,
)
from autolabel.sync.checks import enforce
from autolabel.sync.track import Track, camera_only_track, image_header_samples, read_track
from autolabel.sync.trajectory import COG_MIN_SPEED

__all__ = [
    "DriveOutput",
    "DriveTask",
    "init",
    "local_frame",
    "no_frame",
    "one_recording",
    "run",
    "worker_state",
]


class DriveTask(NamedTuple):
    """One recording (drive) to extract on a worker."""

    recording: Recording


class DriveOutput(NamedTuple):
    """What a worker returns for one drive: everything the driver merges."""

    summary: dict[str, Any]
    gnss: dict[str, Any]
    """The drive's `gnss_columns`."""
    notes: list[str]
    camera_info: tuple[str, Any] | None
    """(topic, the recorded CameraInfo as plain fields), when the drive has one."""
    frames: pa.Table
    """The drive's frames.parquet rows."""
    messages: int
    """Messages read (the progress bar's unit)."""


_WORKER: dict[str, Any] = {}


def init(
    root: str,
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    frame: LocalFrame | None,
    extra_types: Any,
) -> None:
    """Set a worker up for the drives of one extract run."""
    _WORKER.update(
        ds=Dataset(root), rig=rig, gnss_rig=gnss_rig, options=options, frame=frame,
        extra_types=extra_types,
    )  # fmt: skip


def worker_state() -> dict[str, Any]:
    """Return what `init` set up in this worker: ds, rig, gnss_rig, options, frame, extra_types."""
    return _WORKER


def no_frame(lat: float, lon: float, alt: float) -> LocalFrame:
    """Make no local frame: the driver gives the workers (and a redone drive) the dataset's."""
    raise AssertionError("the driver gives the workers the local frame")


def run(task: DriveTask) -> DriveOutput:
    """Extract one drive on a worker; return its outputs (its frame files are written)."""
    w = _WORKER
    rows: list[dict[str, Any]] = []
    read = [0]

    def count(n: int = 1) -> None:
        read[0] += n

    rec = task.recording
    with RecordingReader(rec, w["extra_types"]) as reader:
        summary, track, _ = one_recording(
            reader, w["ds"], w["rig"], w["gnss_rig"], w["options"], w["frame"], no_frame,
            rows.append, count,
        )  # fmt: skip
    info = None
    if track.camera_info is not None:
        info = (summary["topics"]["camera_info"], plain_camera_info(track.camera_info))
    return DriveOutput(
        summary, gnss_columns(rec.name, track), list(track.notes), info, frame_table(rows),
        read[0],
    )  # fmt: skip


def local_frame(
    groups: Sequence[Recording],
    ds: Dataset,
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    make_frame: Callable[..., LocalFrame],
    extra_types: Any,
) -> LocalFrame | None:
    """Return the local frame a serial run would make: at the first drive with GNSS.

    Reads those drives' GNSS tracks (small) once more, in this process, before the workers
    start; None when no drive has GNSS.
    """
    for rec in groups:
        with RecordingReader(rec, extra_types) as reader:
            _, _, frame = one_recording(
                reader, ds, rig, gnss_rig, options, None, make_frame, lambda row: None, None,
                frames=False,
            )  # fmt: skip
        if frame is not None:
            return frame
    return None


def one_recording(
    reader: RecordingReader,
    ds: Dataset,
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    frame: LocalFrame | None,
    make_frame: Callable[..., LocalFrame],
    emit: Callable[[dict[str, Any]], None],
    advance: Callable[[int], None] | None,
    frames: bool = True,
    store: Store | None = None,
    receipts: list[int] | None = None,
) -> tuple[dict[str, Any], Track, LocalFrame | None]:
    """Read one drive's track, then (unless not `frames`) store its frames; `emit` their rows.

    Returns the drive's manifest summary, its track and the dataset's local frame (`frame`, or
    the one made at this drive's first fix). `store` and `receipts` go to `write_frames`.
    """
    rec = reader.recording
    topics = reader.topics
    want = {
        "image": options.image_topic or (rig.camera.image_topic if rig else None),
        "fix": options.fix_topic or gnss_rig.fix_topic,
        "heading": options.heading_topic or gnss_rig.heading_topic,
    }
    image = None if options.track_only else select_topic(rec, topics, "image", want["image"])
    if image is None and not options.track_only:
        listing = ", ".join(
            f"{t.name} ({spelled(t.msgtype, rec.container)})" for t in topics.values()
        )
        damage = "; ".join(d.describe() for d in reader.damage)
        if damage:  # the camera's messages may be what the damage took: not a GNSS-only bag
            raise BagError(
                f"{rec}: no image messages could be read: cut short or damaged ({damage}); "
                f"topics read: {listing or 'none'}; repair it ('rosbag reindex' for a ROS 1 "
                "bag, 'mcap recover' for MCAP) or re-copy it"
            )
        raise BagError(
            f"{rec}: no image topic (sensor_msgs/Image or CompressedImage); topics: "
            f"{listing or 'none'}; pass --track-only to extract the GNSS track alone"
        )
    fix = select_topic(rec, topics, "fix", want["fix"])
    no_gnss = fix is None and not any(t.kind == "fix" for t in topics.values())
    if fix is None and (image is None or not no_gnss):
        hint = "" if no_gnss else "; give one with --fix-topic"
        raise BagError(f"{rec}: no sensor_msgs/NavSatFix topic with messages{hint}")
    heading = None
    if no_gnss:
        want["heading"] = NO_HEADING
    elif want["heading"] is None:  # the best-ranked source, when it ranks first alone
        heading = best_heading(rank_headings(reader))
    if want["heading"] != NO_HEADING and heading is None:
        heading = select_topic(rec, topics, "heading", want["heading"])
    info = None if image is None else info_topic_for(rec, topics, image, rig)
    samples = image_header_samples(reader, image) if image else None
    if image:
        first = reader.topic(image)
        if first.msgtype == "sensor_msgs/msg/Image":
            enc = next(
                (m.msg.encoding for m in reader.messages([image]) if m.msg is not None), None
            )
            if enc is not None:
                check_encoding(enc, f"{rec}: {image}")
    limits = rig.checks if rig else Checks()
    if fix is None:  # a camera and no GNSS at all: frames without poses
        assert image is not None
        assert samples is not None
        track = camera_only_track(reader, info, image, samples, options.clock)
        track.notes.append(
            f"{rec.name}: no GNSS topic: frames are extracted without poses (no masks)"
        )
    else:
        track, frame = read_track(
            reader, fix, heading, info, gnss_rig, frame, make_frame,
            clock=options.clock, image_header_samples=samples, image_topic=image,
            min_status=options.min_status, max_std=options.max_std, max_gap=options.max_gap,
            max_heading_gap=options.max_heading_gap, mount=rig.mount_for(heading) if rig else None,
            limits=limits, advance=advance,
        )  # fmt: skip
        if heading is not None and track.headings is not None:
            enforce(
                track.checks, limits, where=str(rec), topic=heading,
                baseline=track.headings.kind in BASELINE_KINDS,
                heading_offset_deg=math.degrees(gnss_rig.heading_offset),
                accept_heading_offset=options.accept_heading_offset,
                accept_tilt=options.accept_tilt,
            )  # fmt: skip
    kept = 0
    dropped: Counter[str] = Counter()
    warned: dict[str, list[str]] = {}  # frame id -> libjpeg's warnings, never printed
    if not frames:
        return {}, track, frame
    if image is not None:
        if track.trajectory is None and fix is not None:
            raise SyncError(
                f"{rec}: no heading topic, and the robot never moved faster than "
                f"{COG_MIN_SPEED} m/s, so there is no course over ground to place frames; "
                "give --heading-topic"
            )
        selection = Selection(
            options.start, options.end, options.stride, options.every_time,
            options.every_distance, options.clock,
        )  # fmt: skip

        def emit_row(row: dict[str, Any]) -> None:
            if row.get("decode_warnings"):
                warned[row["frame_id"]] = list(row["decode_warnings"])
            emit(row)

        kept = write_frames(
            reader, ds, image, track, frame, selection, dropped, emit_row, advance, store, receipts
        )
    summary = {
        "name": rec.name,
        "container": rec.container,
        "paths": [ds.portable_path(p) for p in rec.paths],
        "topics": {"image": image, "fix": fix, "heading": heading, "camera_info": info},
        "clock": track.clock,
        "clock_reason": track.clock_reason,
        "heading_source": track.heading_source,
        "frames": kept,
        "frames_dropped": dict(sorted(dropped.items())),
        "frames_without_pose": kept if fix is None else 0,
        "damage": [d.to_dict() for d in reader.damage],
        "jpeg_warnings": {"frames": len(warned), "by_frame": warned},
        "gnss": track.counts,
        "checks": track.checks,
    }
    return summary, track, frame
