"""A long drive as several tasks: one per time window, the frames to keep decided first.

With more workers than drives, a drive longer than the window (`extract(..., window_s=)`) is
split. The driver reads the drive's GNSS track once and runs the frame pass without storing
anything (`plan`: the very loop of `frames.write_frames`, its `store` writing nothing), so
every choice that depends on the frames before (every-distance and every-time subsampling,
duplicate stamps, the stride's message index) is made as a serial run makes it, across window
borders too. Each `WindowTask` then reads only its window of the image topic (the reader
seeks through the container's index), writes the planned frames atomically and returns their
stored columns (`run_window`); `finish` puts them into the planned rows in time order.

What the plan cannot know is a frame whose image bytes are corrupt (found when it is stored):
a serial run drops it and judges the next frame against the one kept before. When a window
finds one, `finish` extracts that drive again in this process as a serial run does (frames
already written are kept) and removes the files the windows wrote for frames that run drops,
so the dataset is still the serial one. A killed window task leaves complete files only; the
rerun plans again, and its windows skip the frames already written.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from autolabel.dataset import Dataset
from autolabel.errors import CorruptFrame
from autolabel.geo import LocalFrame
from autolabel.recording.reader import Recording, RecordingReader
from autolabel.rig import GnssRig, Rig
from autolabel.stages.executors import spreads
from autolabel.stages.extract import drive
from autolabel.stages.extract.drive import DriveOutput, DriveTask, one_recording
from autolabel.stages.extract.frames import store_frame
from autolabel.stages.extract.options import ExtractOptions
from autolabel.stages.extract.outputs import frame_table, gnss_columns, plain_camera_info

__all__ = [
    "DEFAULT_WINDOW_S",
    "Plan",
    "WindowOutput",
    "WindowTask",
    "finish",
    "plan",
    "plan_drives",
    "work",
]

DEFAULT_WINDOW_S = 300.0
"""Seconds of recording per task: drives up to this long stay one task."""


class WindowTask(NamedTuple):
    """One time window of a drive's image topic, and the frames in it to store."""

    recording: Recording
    topic: str
    window: int
    start_ns: int
    """Receive times [start_ns, stop_ns) (stop None: to the end)."""
    stop_ns: int | None
    first_index: int
    """The topic's message index of the window's first message."""
    kept: tuple[tuple[int, int], ...]
    """(message index, receive time) of every frame to store, in order."""


class WindowOutput(NamedTuple):
    """What a worker returns for one window."""

    recording: str
    window: int
    stored: dict[int, dict[str, Any]]
    """Message index -> the frame's stored columns (`frames.store_frame`)."""
    corrupt: list[int]
    """Planned frames whose image bytes are corrupt (a serial run drops them)."""
    mismatched: bool
    """The window's messages were not the planned ones (then the drive is redone here)."""


@dataclass
class Plan:
    """A drive's planned frames (rows without their stored columns) and its window tasks."""

    recording: Recording
    summary: dict[str, Any]
    track: Any
    rows: list[dict[str, Any]]
    tasks: list[WindowTask]
    outputs: list[WindowOutput] = field(default_factory=list)


def _nothing_stored(ds: Dataset, rec: Recording, frame_id: str, msg: Any) -> dict[str, Any]:
    """Store nothing (the plan): the stored columns come from the window tasks."""
    return {}


def plan(
    rec: Recording,
    ds: Dataset,
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    frame: LocalFrame | None,
    make_frame: Callable[..., LocalFrame],
    extra_types: Any,
    window_s: float,
    advance: Callable[[int], None] | None = None,
) -> tuple[Plan | None, LocalFrame | None]:
    """Return a drive's plan (None: it stays one task) and the dataset's local frame.

    A drive no longer than `window_s`, one with a damaged file (read in file order) or whose
    image messages are not in receive-time order is one task.
    """
    with RecordingReader(rec, extra_types) as reader:
        if options.track_only or reader.end_ns - reader.start_ns <= window_s * 1e9:
            return None, frame
        rows: list[dict[str, Any]] = []
        receipts: list[int] = []
        summary, track, frame = one_recording(
            reader, ds, rig, gnss_rig, options, frame, make_frame, rows.append, advance,
            store=_nothing_stored, receipts=receipts,
        )  # fmt: skip
        damaged = bool(reader.damage)
    topic = summary["topics"]["image"]
    in_order = all(a <= b for a, b in itertools.pairwise(receipts))
    if topic is None or damaged or not in_order or not rows:
        return None, frame
    t0, t1 = receipts[0], receipts[-1]
    count = math.ceil((t1 - t0 + 1) / (window_s * 1e9))
    if count < 2:  # the camera's part of the drive is short: one task
        return None, frame
    starts = [t0 + round(k * (t1 - t0 + 1) / count) for k in range(count)]
    firsts = [bisect.bisect_left(receipts, s) for s in starts]
    tasks: list[WindowTask] = []
    for k in range(count):
        first = firsts[k]
        end = firsts[k + 1] if k + 1 < count else len(receipts)
        kept = tuple((r["index"], r["receive_ns"]) for r in rows if first <= r["index"] < end)
        if kept:
            stop = starts[k + 1] if k + 1 < count else None
            tasks.append(WindowTask(rec, topic, len(tasks), starts[k], stop, first, kept))
    return Plan(rec, summary, track, rows, tasks), frame


def plan_drives(
    groups: Sequence[Recording],
    ds: Dataset,
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    frames: tuple[LocalFrame | None, Callable[..., LocalFrame]],
    extra_types: Any,
    jobs: int,
    window_s: float | None,
    advance: Callable[[int], None] | None,
) -> tuple[dict[int, Plan], LocalFrame | None]:
    """Plan the drives to split into time windows (by index); return them and the local frame.

    Only with fewer drives than workers: else one task per drive keeps every worker busy. A
    drive planned here makes the local frame when every drive before it was read here too.
    """
    frame, make_frame = frames
    plans: dict[int, Plan] = {}
    if window_s is None or not spreads(jobs, 2) or len(groups) >= jobs:
        return plans, frame
    looked = False
    for i, rec in enumerate(groups):
        if frame is None and not looked and any(j not in plans for j in range(i)):
            frame = drive.local_frame(groups, ds, rig, gnss_rig, options, make_frame, extra_types)
            looked = True
        p, frame = plan(
            rec, ds, rig, gnss_rig, options, frame, make_frame, extra_types, window_s, advance,
        )  # fmt: skip
        if p is not None:
            plans[i] = p
    return plans, frame


def run_window(task: WindowTask) -> WindowOutput:
    """Store a window's planned frames on a worker; return their stored columns."""
    w = drive.worker_state()
    ds: Dataset = w["ds"]
    rec = task.recording
    wanted = dict(task.kept)
    last = task.kept[-1][0]
    stored: dict[int, dict[str, Any]] = {}
    corrupt: list[int] = []
    mismatched = False
    with RecordingReader(rec, w["extra_types"]) as reader:
        stream = reader.messages([task.topic], task.start_ns, task.stop_ns)
        for index, m in enumerate(stream, start=task.first_index):
            if index > last:
                break
            if index not in wanted:
                continue
            if m.receive_ns != wanted[index] or m.msg is None:
                mismatched = True
                break
            try:
                stored[index] = store_frame(ds, rec, f"{rec.name}-{index:06d}", m.msg)
            except CorruptFrame:
                corrupt.append(index)
    mismatched = mismatched or len(stored) + len(corrupt) != len(wanted)
    return WindowOutput(rec.name, task.window, stored, corrupt, mismatched)


def work(task: DriveTask | WindowTask) -> DriveOutput | WindowOutput:
    """Run a drive's task or a window's on a worker."""
    if isinstance(task, WindowTask):
        return run_window(task)
    return drive.run(task)


def finish(
    p: Plan,
    ds: Dataset,
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    frame: LocalFrame | None,
    extra_types: Any,
) -> DriveOutput:
    """Return a windowed drive's outputs, as its one task would have returned them."""
    rec = p.recording
    stored: dict[int, dict[str, Any]] = {}
    redo = False
    for out in p.outputs:
        stored.update(out.stored)
        redo = redo or out.mismatched or bool(out.corrupt)
    summary, track, rows = p.summary, p.track, p.rows
    if redo:
        rows = []
        with RecordingReader(rec, extra_types) as reader:
            summary, track, _ = one_recording(
                reader, ds, rig, gnss_rig, options, frame, drive.no_frame, rows.append, None
            )
        keep = {r["image_path"] for r in rows}
        for path in stored.values():  # what the windows wrote for frames a serial run drops
            if path["image_path"] not in keep:
                ds.path(path["image_path"]).unlink(missing_ok=True)
    else:
        warned: dict[str, list[str]] = {}
        for row in rows:
            row.update(stored[row["index"]])
            if row.get("decode_warnings"):
                warned[row["frame_id"]] = list(row["decode_warnings"])
        summary["jpeg_warnings"] = {"frames": len(warned), "by_frame": warned}
    info = None
    if track.camera_info is not None:
        info = (summary["topics"]["camera_info"], plain_camera_info(track.camera_info))
    return DriveOutput(
        summary, gnss_columns(rec.name, track), list(track.notes), info, frame_table(rows), 0
    )
