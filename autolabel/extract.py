"""The extract stage: recordings -> a dataset folder of frames with synchronised base poses.

`extract(recordings, out, rig, options)` reads each drive's GNSS topics first (small), builds
its `Trajectory`, then streams its frames: each one kept is written atomically to
`frames/<recording>/<frame_id>.<ext>` and gets a row in `frames.parquet`. Every fix and heading
sample goes to `gnss.parquet`. The tables and the manifest's `complete` flag are written last,
so an interrupted run never looks complete; re-running with the same parameters resumes
(frames already written are not decoded again), with other parameters it refuses unless
`overwrite`. There is no randomness: the same inputs and parameters give the same dataset.
"""

from __future__ import annotations

import json
import math
import shutil
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from autolabel import __version__
from autolabel.bag import Recording, RecordingReader, group_recordings, select_topic
from autolabel.dataset import Dataset, write_bytes
from autolabel.errors import BagError, DatasetError
from autolabel.extract_io import (
    camera_entry,
    frame_table,
    gnss_columns,
    gnss_table,
    info_topic_for,
    input_files,
    save_camera_info,
)
from autolabel.frames import (
    CorruptFrame,
    check_encoding,
    compressed_frame,
    raw_frame,
    raw_stored_as,
)
from autolabel.geo import LocalFrame
from autolabel.gnss import header_stamp_ns
from autolabel.msgdefs import types_from_dir
from autolabel.rig import GnssRig, Rig
from autolabel.track import PLAUSIBLE_OFFSET_S, Track, image_header_samples, read_track

__all__ = ["STAGE", "ExtractOptions", "ExtractResult", "extract"]

STAGE = "extract"
NO_HEADING = "none"
"""`heading_topic` value that forces the course-over-ground fallback."""
_OWNED = ("frames", "camera", "masks", "views", "frames.parquet", "gnss.parquet", "views.parquet")


@dataclass(frozen=True)
class ExtractOptions:
    """Parameters of the extract stage (SI units; seconds, metres)."""

    image_topic: str | None = None
    fix_topic: str | None = None
    heading_topic: str | None = None
    """A heading/attitude topic, or 'none' for course over ground."""
    msg_dir: str | None = None
    every_distance: float | None = None
    every_time: float | None = None
    stride: int = 1
    start: float | None = None
    """Seconds from the start of each recording."""
    end: float | None = None
    min_status: int = 0
    max_std: float | None = None
    clock: str = "auto"
    max_gap: float = 0.3
    max_heading_gap: float = 1.0
    track_only: bool = False
    field: str | None = None
    crs: str | None = None

    def __post_init__(self) -> None:
        if self.clock not in {"auto", "header", "receive"}:
            raise BagError(f"clock must be auto, header or receive, got {self.clock!r}")
        if self.stride < 1:
            raise BagError(f"stride must be >= 1, got {self.stride}")
        for name in ("every_distance", "every_time", "max_std", "max_gap", "max_heading_gap"):
            v = getattr(self, name)
            if v is not None and not (v > 0 and math.isfinite(v)):
                raise BagError(f"{name.replace('_', '-')} must be > 0, got {v}")
        if self.start is not None and self.end is not None and self.end <= self.start:
            raise BagError(f"end ({self.end} s) must be after start ({self.start} s)")


@dataclass
class ExtractResult:
    """What a run of the stage did."""

    root: Path
    frames: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    fixes: int = 0
    recordings: list[dict[str, Any]] = field(default_factory=list)
    local_frame: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    resumed: bool = False
    already_complete: bool = False


def _local_frame_maker(
    options: ExtractOptions,
) -> tuple[LocalFrame | None, Callable[..., LocalFrame]]:
    if options.crs:
        return LocalFrame.projected(options.crs), LocalFrame.enu
    if options.field:
        from autolabel.fieldmap import read_centrelines  # the field stage's own reader

        first = read_centrelines(options.field)[0]

        def at_survey(lat: float, lon: float, alt: float) -> LocalFrame:
            height = float(first.alt[0]) if first.has_alt else alt
            return LocalFrame.enu(float(first.lat[0]), float(first.lon[0]), height)

        return None, at_survey
    return None, LocalFrame.enu


def _prepare(root: Path, params: dict[str, Any], overwrite: bool) -> tuple[Dataset, bool, bool]:
    """Return (dataset, resuming, already complete); refuse or clear as the rules say."""
    ds = Dataset(root)
    if root.exists() and not root.is_dir():
        raise DatasetError(f"{root}: exists and is not a folder")
    if root.is_dir() and any(root.iterdir()) and not ds.exists():
        raise DatasetError(f"{root}: folder is not empty and not a dataset; choose a new folder")
    entry = ds.stage(STAGE)
    frames = root / "frames"
    nothing_yet = not frames.is_dir() or not any(frames.iterdir())
    if entry is not None and (overwrite or (not entry.get("complete") and nothing_yet)):
        # replacing a dataset, or one whose run stopped before writing any frame
        for name in (*_OWNED, "dataset.json"):
            p = root / name
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink(missing_ok=True)
        entry = None
    if entry is None:
        return ds, False, False
    if entry.get("parameters") != params:
        old = entry.get("parameters") or {}
        changed = sorted(k for k in set(old) | set(params) if old.get(k) != params.get(k))
        raise DatasetError(
            f"{root}: extract ran here with other parameters (changed: {', '.join(changed)}); "
            "pass --overwrite to replace the dataset"
        )
    return ds, True, bool(entry.get("complete"))


def extract(
    recordings: Sequence[str | Path],
    out: str | Path,
    rig: Rig | None = None,
    options: ExtractOptions | None = None,
    *,
    overwrite: bool = False,
    command_line: str | None = None,
    advance: Callable[[int], None] | None = None,
) -> ExtractResult:
    """Extract frames with synchronised poses from `recordings` into the dataset `out`.

    Args:
        recordings: Recording paths; split files of one drive are grouped (see
            `group_recordings`), different drives stay separate recordings.
        out: The dataset folder (created).
        rig: The robot; None means no lever arm and topics chosen automatically.
        options: Stage parameters.
        overwrite: Replace a dataset extracted with other parameters.
        command_line: Recorded in the manifest.
        advance: Progress callback, called with the number of messages read.

    Raises:
        BagError, SyncError, DatasetError, CameraError, FieldMapError: one line naming the
            file, topic or key and what to do.
    """
    options = options or ExtractOptions()
    root = Path(out)
    groups = group_recordings(recordings)
    extra_types = types_from_dir(options.msg_dir) if options.msg_dir else None
    gnss_rig = rig.gnss if rig else GnssRig(None, None, (0.0, 0.0, 0.0), None, 0.0)
    inputs = input_files(groups)
    params = {
        "recordings": [
            {"name": g.name, "paths": [str(p.resolve()) for p in g.paths]} for g in groups
        ],
        "inputs": [{k: v for k, v in i.items() if k != "recording"} for i in inputs],
        "options": asdict(options),
        "rig": rig.raw if rig else None,
    }
    params = json.loads(json.dumps(params, default=str))
    ds, resumed, complete = _prepare(root, params, overwrite)
    result = ExtractResult(root, resumed=resumed, already_complete=complete)
    if complete:
        stage = ds.stage(STAGE) or {}
        result.frames = int(stage.get("counts", {}).get("frames", 0))
        result.notes.append(f"{root}: extract is already complete with these parameters")
        return result
    ds.update_manifest(
        tool={"name": "autolabel", "version": __version__},
        rig=rig.raw if rig else None,
        rig_path=str(rig.path) if rig and rig.path else None,
        inputs=inputs,
    )
    ds.set_stage(STAGE, {"complete": False, "command_line": command_line, "parameters": params})

    frame, make_frame = _local_frame_maker(options)
    frame_rows: list[dict[str, Any]] = []
    gnss: list[dict[str, Any]] = []
    summaries: list[dict[str, Any]] = []
    camera_info: tuple[str, Any] | None = None
    dropped: Counter[str] = Counter()
    for rec in groups:
        with RecordingReader(rec, extra_types) as reader:
            summary, track, frame, rows = _one_recording(
                reader, ds, rig, gnss_rig, options, frame, make_frame, advance
            )
        frame_rows.extend(rows)
        gnss.append(gnss_columns(rec.name, track))
        summaries.append(summary)
        dropped.update(summary["frames_dropped"])
        result.notes.extend(track.notes)
        if camera_info is None and track.camera_info is not None:
            camera_info = (summary["topics"]["camera_info"], track.camera_info)
    assert frame is not None
    camera = None
    if not options.track_only:
        saved = save_camera_info(ds, camera_info, result.notes) if camera_info else None
        camera = camera_entry(ds, rig, saved, groups)
    ds.write("gnss.parquet", gnss_table(gnss))
    ds.write("frames.parquet", frame_table(frame_rows))
    counts = {
        "frames": len(frame_rows),
        "frames_dropped": dict(sorted(dropped.items())),
        "fixes": sum(s["gnss"]["fixes"] for s in summaries),
        "fixes_used": sum(s["gnss"]["fixes_used"] for s in summaries),
    }
    manifest = {"local_frame": frame.to_dict(), "recordings": summaries}
    if camera is not None:
        manifest["camera"] = camera
    ds.update_manifest(**manifest)
    ds.set_stage(
        STAGE,
        {
            "complete": True,
            "command_line": command_line,
            "parameters": params,
            "counts": counts,
            "notes": result.notes,
            "deterministic": "no randomness: the same inputs and parameters give the same output",
        },
    )
    result.frames, result.dropped = counts["frames"], counts["frames_dropped"]
    result.fixes, result.recordings = counts["fixes_used"], summaries
    result.local_frame = frame.to_dict()
    return result


def _one_recording(
    reader: RecordingReader,
    ds: Dataset,
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    frame: LocalFrame | None,
    make_frame: Callable[..., LocalFrame],
    advance: Callable[[int], None] | None,
) -> tuple[dict[str, Any], Track, LocalFrame, list[dict[str, Any]]]:
    rec = reader.recording
    topics = reader.topics
    want = {
        "image": options.image_topic or (rig.camera.image_topic if rig else None),
        "fix": options.fix_topic or gnss_rig.fix_topic,
        "heading": options.heading_topic or gnss_rig.heading_topic,
    }
    image = None if options.track_only else select_topic(rec, topics, "image", want["image"])
    if image is None and not options.track_only:
        listing = ", ".join(f"{t.name} ({t.msgtype})" for t in topics.values())
        raise BagError(
            f"{rec}: no image topic (sensor_msgs/Image or CompressedImage); topics: "
            f"{listing or 'none'}; pass --track-only to extract the GNSS track alone"
        )
    fix = select_topic(rec, topics, "fix", want["fix"])
    if fix is None:
        raise BagError(f"{rec}: no sensor_msgs/NavSatFix topic; give one with --fix-topic")
    heading = None
    if want["heading"] != NO_HEADING:
        heading = select_topic(rec, topics, "heading", want["heading"])
    info = None if image is None else info_topic_for(rec, topics, image, rig)
    for t in (fix, heading, image, info):
        if t:
            reader.check_decodable(t)
    samples = image_header_samples(reader, image) if image else None
    if image:
        first = reader.topic(image)
        if first.msgtype == "sensor_msgs/msg/Image":
            enc = next(
                (m.msg.encoding for m in reader.messages([image]) if m.msg is not None), None
            )
            if enc is not None:
                check_encoding(enc, f"{rec}: {image}")
    track, frame = read_track(
        reader, fix, heading, info, gnss_rig, frame, make_frame,
        clock=options.clock, image_header_samples=samples, image_topic=image,
        min_status=options.min_status, max_std=options.max_std, max_gap=options.max_gap,
        max_heading_gap=options.max_heading_gap, advance=advance,
    )  # fmt: skip
    rows: list[dict[str, Any]] = []
    dropped: Counter[str] = Counter()
    if image is not None:
        if track.trajectory is None:
            raise BagError(f"{rec}: no heading samples to place frames; see the notes above")
        rows = _frames(reader, ds, image, track, frame, options, dropped, advance)
    summary = {
        "name": rec.name,
        "container": rec.container,
        "paths": [str(p) for p in rec.paths],
        "topics": {"image": image, "fix": fix, "heading": heading, "camera_info": info},
        "clock": track.clock,
        "clock_reason": track.clock_reason,
        "heading_source": track.heading_source,
        "frames": len(rows),
        "frames_dropped": dict(sorted(dropped.items())),
        "gnss": track.counts,
    }
    return summary, track, frame, rows


def _frames(
    reader: RecordingReader,
    ds: Dataset,
    topic: str,
    track: Track,
    frame: LocalFrame,
    options: ExtractOptions,
    dropped: Counter[str],
    advance: Callable[[int], None] | None,
) -> list[dict[str, Any]]:
    rec = reader.recording
    traj = track.trajectory
    assert traj is not None
    start0 = reader.start_ns
    lo = None if options.start is None else start0 + round(options.start * 1e9)
    hi = None if options.end is None else start0 + round(options.end * 1e9)
    rows: list[dict[str, Any]] = []
    seen: set[int] = set()
    last_t: int | None = None
    last_xy: tuple[float, float] | None = None
    prev_stamp = -1
    out_of_order = 0
    for index, m in enumerate(reader.messages([topic])):
        if advance:
            advance(1)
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
        if track.clock == "header":
            stamp = header_stamp_ns(m.msg) or 0
            if options.clock == "auto" and abs(stamp - m.receive_ns) > PLAUSIBLE_OFFSET_S * 1e9:
                dropped["implausible_stamp"] += 1
                continue
        if stamp < prev_stamp:
            out_of_order += 1
        prev_stamp = max(prev_stamp, stamp)
        if stamp in seen:
            dropped["duplicate_stamp"] += 1
            continue
        pose = traj.pose_at([stamp])
        if pose.reason[0]:
            dropped[str(pose.reason[0])] += 1
            continue
        x, y, z = (float(v) for v in pose.xyz[0])
        if options.every_time and last_t is not None and stamp - last_t < options.every_time * 1e9:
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
            stored = _store(ds, rec, frame_id, m.msg)
        except CorruptFrame:
            dropped["corrupt_image"] += 1
            continue
        seen.add(stamp)
        last_t, last_xy = stamp, (x, y)
        lat, lon, alt = (float(v) for v in frame.to_wgs84(pose.xyz)[0])
        roll, pitch = float(pose.roll[0]), float(pose.pitch[0])
        measured = [n for n, v in (("roll", roll), ("pitch", pitch)) if math.isfinite(v)]
        rows.append(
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
                "roll_deg": math.degrees(roll) if math.isfinite(roll) else 0.0,
                "pitch_deg": math.degrees(pitch) if math.isfinite(pitch) else 0.0,
                "yaw_deg": math.degrees(float(pose.yaw[0])),
                "attitude": ",".join([*measured, "yaw"]),
                "fix_status": int(pose.fix_status[0]),
                "horizontal_std_m": float(pose.horizontal_std[0]),
                "gap_s": float(pose.gap_s[0]),
                "heading_gap_s": float(pose.heading_gap_s[0]),
                "heading_source": track.heading_source,
            }
        )
    if out_of_order:
        track.notes.append(f"{rec.name}: {out_of_order} frames arrived out of stamp order (kept)")
    return rows


def _store(ds: Dataset, rec: Recording, frame_id: str, msg: Any) -> dict[str, Any]:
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
    }  # fmt: skip
