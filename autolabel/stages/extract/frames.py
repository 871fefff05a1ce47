"""The extract stage's frame pass: stream image messages, place them, store the kept ones."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from autolabel.dataset import Dataset, write_bytes
from autolabel.errors import CorruptFrame
from autolabel.geo import LocalFrame
from autolabel.recording.frames import compressed_frame, raw_frame, raw_stored_as
from autolabel.recording.gnss import header_stamp_ns
from autolabel.recording.reader import Message, Recording, RecordingReader
from autolabel.stages.extract.bounds import TimeBound, bound_ns, parse_time_bound
from autolabel.sync.track import PLAUSIBLE_OFFSET_S, Track
from autolabel.sync.trajectory import Poses, Trajectory

__all__ = [
    "Selection",
    "Store",
    "TimeBound",
    "bound_ns",
    "parse_time_bound",
    "place",
    "store_frame",
    "write_frames",
]


@dataclass(frozen=True)
class Selection:
    """Which frames to keep (see `ExtractOptions`)."""

    start: TimeBound | None = None
    end: TimeBound | None = None
    stride: int = 1
    every_time: float | None = None
    every_distance: float | None = None
    clock: str = "auto"


BLOCK_FRAMES = 256
"""Candidate frames placed in one `pose_at` and one `to_wgs84` call."""
BLOCK_BYTES = 64 << 20
"""A block also ends at this many bytes of image payload (its messages are held meanwhile)."""


class _Candidate(NamedTuple):
    """A message that passed the checks needing nothing before it, and its stamp (ns)."""

    message_index: int
    message: Message
    stamp: int


def _candidates(
    reader: RecordingReader,
    topic: str,
    clock: str,
    options: Selection,
    dropped: Counter[str],
    read: list[int],
    receipts: list[int] | None,
) -> Iterator[_Candidate]:
    """Yield the messages of `topic` inside the time window, by stride, decoded, plausible.

    `read[0]` counts the messages read so far (this runs up to a block ahead of the stores).
    """
    lo = bound_ns(options.start, reader.start_ns, "start")
    hi = bound_ns(options.end, reader.start_ns, "end")
    for index, m in enumerate(reader.messages([topic])):
        read[0] = index + 1
        if receipts is not None:
            receipts.append(m.receive_ns)
        if (lo is not None and m.receive_ns < lo) or (hi is not None and m.receive_ns > hi):
            dropped["outside_time_window"] += 1
            continue
        if index % options.stride:
            dropped["stride"] += 1
            continue
        if m.msg is None:
            dropped["corrupt_message"] += 1
            continue
        stamp = m.receive_ns
        if clock == "header":
            stamp = header_stamp_ns(m.msg) or 0
            if options.clock == "auto" and abs(stamp - m.receive_ns) > PLAUSIBLE_OFFSET_S * 1e9:
                dropped["implausible_stamp"] += 1
                continue
        yield _Candidate(index, m, stamp)


def _blocks(candidates: Iterator[_Candidate]) -> Iterator[list[_Candidate]]:
    """Group candidates into blocks of up to `BLOCK_FRAMES` frames or `BLOCK_BYTES` bytes."""
    block: list[_Candidate] = []
    size = 0
    for c in candidates:
        block.append(c)
        size += len(getattr(c.message.msg, "data", b""))
        if len(block) >= BLOCK_FRAMES or size >= BLOCK_BYTES:
            yield block
            block, size = [], 0
    if block:
        yield block


def place(
    trajectory: Trajectory | None, frame: LocalFrame | None, stamps_ns: Sequence[int]
) -> tuple[Poses, NDArray[np.float64]]:
    """Return the poses at `stamps_ns` and their (N, 3) lat, lon, alt (NaN without a frame).

    One `pose_at` and one `to_wgs84` call for the batch; each row is bit for bit the one a
    call with that stamp alone gives (tested), so batching never changes a dataset. Without a
    trajectory (a recording without GNSS) there are no poses, and no reasons.
    """
    n = len(stamps_ns)
    t = np.asarray(stamps_ns, np.int64)
    poses = trajectory.pose_at(t) if trajectory is not None else no_pose(n)
    wgs = frame.to_wgs84(poses.xyz) if frame is not None and n else np.full((n, 3), np.nan)
    return poses, wgs


def write_frames(
    reader: RecordingReader,
    ds: Dataset,
    topic: str,
    track: Track,
    frame: LocalFrame | None,
    options: Selection,
    dropped: Counter[str],
    emit: Callable[[dict[str, Any]], None],
    advance: Callable[[int], None] | None = None,
    store: Store | None = None,
    receipts: list[int] | None = None,
) -> int:
    """Stream the frames of `topic`, store each one kept, `emit` its frames.parquet row.

    Returns the number of frames kept. `store` writes a kept frame (`store_frame`; the
    extract's planning pass gives one that writes nothing, see `windows.py`); `receipts`, when
    given, gets the receive time of every message of `topic`, in stream order.

    Frames are dropped (counted in `dropped` by reason) outside the time window, by stride,
    when the message does not decode, for an implausible or repeated stamp, without a pose,
    by the time/distance subsampling, and when the image itself is corrupt, in that order.
    The candidates' poses are computed a block at a time (`place`); the choices that depend
    on the frame kept before are made one frame after another. A frame file that exists
    already (a resumed run) is not decoded or written again.
    """
    rec = reader.recording
    posed = track.trajectory is not None  # else a recording without GNSS: frames without poses
    kept = 0
    seen: set[int] = set()
    last_t: int | None = None
    last_xy: tuple[float, float] | None = None
    prev_stamp = -1
    out_of_order = 0
    store = store or store_frame
    read, reported = [0], 0  # progress goes as the frames are handled, not as read ahead
    candidates = _candidates(reader, topic, track.clock, options, dropped, read, receipts)
    for block in _blocks(candidates):
        poses, wgs = place(track.trajectory, frame, [c.stamp for c in block])
        reasons, xyz, geo = poses.reason.tolist(), poses.xyz.tolist(), wgs.tolist()
        roll, pitch, yaw = poses.roll.tolist(), poses.pitch.tolist(), poses.yaw.tolist()
        status, std = poses.fix_status.tolist(), poses.horizontal_std.tolist()
        gap, heading_gap = poses.gap_s.tolist(), poses.heading_gap_s.tolist()
        for i, (index, m, stamp) in enumerate(block):
            if advance:
                advance(index + 1 - reported)
            reported = index + 1
            if stamp < prev_stamp:
                out_of_order += 1
            prev_stamp = max(prev_stamp, stamp)
            if stamp in seen:
                dropped["duplicate_stamp"] += 1
                continue
            if reasons[i]:
                dropped[reasons[i]] += 1
                continue
            x, y, z = xyz[i]
            if (
                options.every_time
                and last_t is not None
                and stamp - last_t < options.every_time * 1e9
            ):
                dropped["every_time"] += 1
                continue
            if (
                options.every_distance
                and last_xy is not None
                and math.hypot(x - last_xy[0], y - last_xy[1]) < options.every_distance
            ):
                dropped["every_distance"] += 1
                continue
            frame_id = f"{rec.name}-{index:06d}"
            try:
                stored = store(ds, rec, frame_id, m.msg)
            except CorruptFrame:
                dropped["corrupt_image"] += 1
                continue
            seen.add(stamp)
            last_t, last_xy = stamp, (x, y)
            lat, lon, alt = geo[i]
            measured = [n for n, v in (("roll", roll[i]), ("pitch", pitch[i])) if math.isfinite(v)]
            kept += 1
            emit(
                {
                    "frame_id": frame_id,
                    "recording": rec.name,
                    "topic": topic,
                    "index": index,
                    "stamp_ns": stamp,
                    "receive_ns": m.receive_ns,
                    "clock": track.clock,
                    **stored,
                    "lat_deg": lat,
                    "lon_deg": lon,
                    "alt_m": alt,
                    "x_m": x,
                    "y_m": y,
                    "z_m": z,
                    "roll_deg": _deg(roll[i], posed),
                    "pitch_deg": _deg(pitch[i], posed),
                    "yaw_deg": math.degrees(yaw[i]),
                    "attitude": ",".join([*measured, "yaw"]) if posed else "",
                    "fix_status": status[i],
                    "horizontal_std_m": std[i],
                    "gap_s": gap[i],
                    "heading_gap_s": heading_gap[i],
                    "heading_source": track.heading_source,
                }
            )
    if advance and read[0] > reported:
        advance(read[0] - reported)
    if out_of_order:
        track.notes.append(f"{rec.name}: {out_of_order} frames arrived out of stamp order (kept)")
    return kept


def _deg(angle: float, posed: bool) -> float:
    """Return degrees of a measured angle; 0 where a pose does not measure it, NaN without one."""
    if math.isfinite(angle):
        return math.degrees(angle)
    return 0.0 if posed else math.nan


def no_pose(n: int = 1) -> Poses:
    """Return the poses of `n` frames in a recording without GNSS: none (NaN), and no reason."""
    nan = np.full(n, np.nan)
    return Poses(
        np.full((n, 3), np.nan), nan, nan.copy(), nan.copy(), nan.copy(), nan.copy(),
        np.full(n, -1, np.int64), nan.copy(), np.full(n, "", dtype="<U16"),
    )  # fmt: skip


Store = Callable[[Dataset, Recording, str, Any], dict[str, Any]]
"""Writes one kept frame (dataset, recording, frame id, message); returns its table columns."""


def store_frame(ds: Dataset, rec: Recording, frame_id: str, msg: Any) -> dict[str, Any]:
    """Write a frame's file unless it exists (a resumed run); return its table columns."""
    if hasattr(msg, "format"):
        frame = compressed_frame(str(msg.format), bytes(memoryview(msg.data)))
    else:
        relative = f"frames/{rec.name}/{frame_id}.png"
        encoding = str(msg.encoding)
        if ds.path(relative).is_file():
            return {
                "image_path": relative, "width": int(msg.width), "height": int(msg.height),
                "encoding": encoding, "stored_as": raw_stored_as(encoding),
            }  # fmt: skip
        frame = raw_frame(
            int(msg.width), int(msg.height), encoding, int(msg.step), msg.data,
            bool(msg.is_bigendian),
        )  # fmt: skip
    relative = f"frames/{rec.name}/{frame_id}{frame.ext}"
    if not ds.path(relative).is_file():
        write_bytes(ds.path(relative), frame.data)
    return {
        "image_path": relative, "width": frame.width, "height": frame.height,
        "encoding": frame.encoding, "stored_as": frame.stored_as,
        "decode_warnings": frame.warnings,  # counted in the manifest, not a table column
    }  # fmt: skip
