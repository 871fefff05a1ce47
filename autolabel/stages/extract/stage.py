"""The extract stage: recordings -> a dataset folder of frames with synchronised base poses.

`extract(recordings, out, rig, options)` reads each drive's GNSS topics first (small), builds
its `Trajectory`, then streams its frames: each one kept is written atomically to
`frames/<recording>/<frame_id>.<ext>` and gets a row in `frames.parquet`. Every fix and heading
sample goes to `gnss.parquet`. The tables and the manifest's `complete` flag are written last,
so an interrupted run never looks complete; re-running with the same parameters resumes
(frames already written are not decoded again), with other parameters it refuses unless
`overwrite`. There is no randomness: the same inputs and parameters give the same dataset.

Long because the stage's whole control flow (options, resume, one or many recordings, the
manifest) reads top to bottom; per-frame work and outputs are in frames.py and outputs.py.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from autolabel._version import __version__
from autolabel.dataset import (
    FRAMES,
    GNSS,
    Dataset,
    atomic_path,
    describe_changes,
    remove_temporaries,
)
from autolabel.errors import BagError, DatasetError, ExtractError, SyncError
from autolabel.geo import LocalFrame
from autolabel.recording.drive import group_drives
from autolabel.recording.frames import check_encoding
from autolabel.recording.gnss import BASELINE_KINDS
from autolabel.recording.msgdefs import types_from_dir
from autolabel.recording.ranking import best_heading, rank_headings
from autolabel.recording.reader import RecordingReader, group_recordings, select_topic
from autolabel.rig import Checks, GnssRig, Rig
from autolabel.stages.extract.frames import (
    Selection,
    TimeBound,
    bound_ns,
    parse_time_bound,
    write_frames,
)
from autolabel.stages.extract.outputs import (
    FrameSink,
    camera_entry,
    gnss_columns,
    gnss_table,
    info_topic_for,
    input_files,
    save_camera_info,
)
from autolabel.sync.checks import enforce
from autolabel.sync.track import Track, camera_only_track, image_header_samples, read_track
from autolabel.sync.trajectory import COG_MIN_SPEED

__all__ = ["NO_HEADING", "STAGE", "ExtractOptions", "ExtractResult", "extract"]

STAGE = "extract"
NO_HEADING = "none"
"""`heading_topic` value that forces the course-over-ground fallback."""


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
    start: TimeBound | None = None
    """Seconds from the start of each recording, or an absolute ISO 8601 time (UTC unless it
    names a zone; see `frames.parse_time_bound`)."""
    end: TimeBound | None = None
    min_status: int = 0
    max_std: float | None = None
    clock: str = "auto"
    max_gap: float = 0.3
    max_heading_gap: float = 1.0
    track_only: bool = False
    field: str | None = None
    crs: str | None = None
    accept_heading_offset: bool = False
    """Go on when the heading disagrees with the course over ground (see `sync.checks`)."""
    accept_tilt: bool = False
    """Go on when the median roll or pitch is implausibly large."""

    def __post_init__(self) -> None:
        if self.clock not in {"auto", "header", "receive"}:
            raise ExtractError(f"clock must be auto, header or receive, got {self.clock!r}")
        if self.stride < 1:
            raise ExtractError(f"stride must be >= 1, got {self.stride}")
        for name in ("every_distance", "every_time", "max_std", "max_gap", "max_heading_gap"):
            v = getattr(self, name)
            if v is not None and not (v > 0 and math.isfinite(v)):
                raise ExtractError(f"{name.replace('_', '-')} must be > 0, got {v}")
        for name in ("start", "end"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, parse_time_bound(v, name))
        lo, hi = self.start, self.end
        if lo is not None and hi is not None and isinstance(lo, str) == isinstance(hi, str):
            a, b = (bound_ns(v, 0, n) for v, n in ((lo, "start"), (hi, "end")))
            if a is not None and b is not None and b <= a:
                raise ExtractError(f"--end {hi} must be after --start {lo}")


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
        from autolabel.field.fieldmap import read_centrelines  # the field stage's own reader

        first = read_centrelines(options.field)[0]

        def at_survey(lat: float, lon: float, alt: float) -> LocalFrame:
            height = float(first.alt[0]) if first.has_alt else alt
            return LocalFrame.enu(float(first.lat[0]), float(first.lon[0]), height)

        return None, at_survey
    return None, LocalFrame.enu


def _only_temporaries(root: Path) -> bool:
    """True when a folder holds nothing but temporaries of autolabel's naming."""
    return all(
        p.is_file() and p.name.startswith(".") and p.name.endswith(".tmp") for p in root.iterdir()
    )


def _prepare(root: Path, params: dict[str, Any], overwrite: bool) -> tuple[Dataset, bool, bool]:
    """Return (dataset, resuming, already complete); refuse or clear as the rules say."""
    ds = Dataset(root)
    if root.exists() and not root.is_dir():
        raise DatasetError(f"{root}: exists and is not a folder")
    if root.is_dir() and not ds.exists() and _only_temporaries(root):
        remove_temporaries(root)  # a run killed before its first manifest write
    if root.is_dir() and any(root.iterdir()) and not ds.exists():
        raise DatasetError(f"{root}: folder is not empty and not a dataset; choose a new folder")
    entry = ds.stage(STAGE)
    frames = root / "frames"
    nothing_yet = not frames.is_dir() or not any(frames.iterdir())
    if entry is not None and (overwrite or (not entry.get("complete") and nothing_yet)):
        # replacing a dataset, or one whose run stopped before writing any frame: what every
        # stage wrote goes (later stages' outputs would no longer match these frames)
        ds.clear_from(STAGE)
        ds.manifest_path.unlink(missing_ok=True)
        remove_temporaries(root)
        entry = None
    if entry is None:
        return ds, False, False
    remove_temporaries(root)  # writes a kill cut short: frames, tables, the manifest
    if entry.get("params") != params:
        changed = describe_changes(entry.get("params") or {}, params)
        raise DatasetError(
            f"{root}: extract ran here with other parameters ({', '.join(changed)}); "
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
            `group_recordings`), files whose time ranges overlap are one drive (see
            `group_drives`), different drives stay separate recordings.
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
    extra_types = types_from_dir(options.msg_dir) if options.msg_dir else None
    groups = group_drives(group_recordings(recordings), extra_types)
    if not groups:
        raise BagError("no recording given: name a .bag, .mcap or .db3 file or a ROS 2 bag folder")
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
    ds.set_stage(STAGE, {"complete": False, "command_line": command_line, "params": params})

    frame, make_frame = _local_frame_maker(options)
    gnss: list[dict[str, Any]] = []
    summaries: list[dict[str, Any]] = []
    camera_info: tuple[str, Any] | None = None
    dropped: Counter[str] = Counter()
    # frames.parquet is streamed in batches to a temporary file, renamed when all went well
    with atomic_path(ds.path(FRAMES)) as frames_tmp:
        with FrameSink(frames_tmp) as sink:
            for rec in groups:
                with RecordingReader(rec, extra_types) as reader:
                    summary, track, frame = _one_recording(
                        reader, ds, rig, gnss_rig, options, frame, make_frame, sink.add, advance
                    )
                gnss.append(gnss_columns(rec.name, track))
                summaries.append(summary)
                dropped.update(summary["frames_dropped"])
                result.notes.extend(track.notes)
                if camera_info is None and track.camera_info is not None:
                    camera_info = (summary["topics"]["camera_info"], track.camera_info)
        camera = None
        if not options.track_only:
            saved = save_camera_info(ds, camera_info, result.notes) if camera_info else None
            camera = camera_entry(ds, rig, saved, groups)
        ds.write(GNSS, gnss_table(gnss))
    counts = {
        "frames": sink.count,
        "frames_dropped": dict(sorted(dropped.items())),
        "fixes": sum(s["gnss"]["fixes"] for s in summaries),
        "fixes_used": sum(s["gnss"]["fixes_used"] for s in summaries),
    }
    manifest: dict[str, Any] = {"recordings": summaries}
    if frame is not None:  # (none when no recording has GNSS)
        manifest["local_frame"] = frame.to_dict()
    if camera is not None:
        manifest["camera"] = camera
    ds.update_manifest(**manifest)
    ds.set_stage(
        STAGE,
        {
            "complete": True,
            "command_line": command_line,
            "params": params,
            "counts": counts,
            "notes": result.notes,
            "deterministic": "no randomness: the same inputs and parameters give the same output",
        },
    )
    result.frames, result.dropped = counts["frames"], counts["frames_dropped"]
    result.fixes, result.recordings = counts["fixes_used"], summaries
    result.local_frame = frame.to_dict() if frame is not None else {}
    return result


def _one_recording(
    reader: RecordingReader,
    ds: Dataset,
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    frame: LocalFrame | None,
    make_frame: Callable[..., LocalFrame],
    emit: Callable[[dict[str, Any]], None],
    advance: Callable[[int], None] | None,
) -> tuple[dict[str, Any], Track, LocalFrame | None]:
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
        kept = write_frames(reader, ds, image, track, frame, selection, dropped, emit, advance)
    summary = {
        "name": rec.name,
        "container": rec.container,
        "paths": [str(p) for p in rec.paths],
        "topics": {"image": image, "fix": fix, "heading": heading, "camera_info": info},
        "clock": track.clock,
        "clock_reason": track.clock_reason,
        "heading_source": track.heading_source,
        "frames": kept,
        "frames_dropped": dict(sorted(dropped.items())),
        "frames_without_pose": kept if fix is None else 0,
        "gnss": track.counts,
        "checks": track.checks,
    }
    return summary, track, frame
