"""The extract stage: recordings -> a dataset folder of frames with synchronised base poses.

`extract(recordings, out, rig, options)` reads each drive's GNSS topics first (small), builds
its `Trajectory`, then streams its frames: each one kept is written atomically to
`frames/<recording>/<frame_id>.<ext>` and gets a row in `frames.parquet`. Every fix and heading
sample goes to `gnss.parquet`. The tables and the manifest's `complete` flag are written last,
so an interrupted run never looks complete; re-running with the same parameters resumes
(frames already written are not decoded again), with other parameters it refuses unless
`overwrite`. There is no randomness: the same inputs and parameters give the same dataset.

Several drives run one task per drive on the current executor (`stages.executors`: process
workers or Dask) when it has more than one worker; each task writes its drive's frame files
and returns its rows, and this process merges the tables and the manifest in drive order, so
the dataset is the one a serial run writes. With fewer drives than workers, a long drive is
one task per time window instead (windows.py: its frames planned here first, so sampling
across window borders is a serial run's). One drive's work is in drive.py, per-frame work in
frames.py, the tables in outputs.py.

Long because the control flow, the merge of the drives and the clean-up of a failed first run
(nothing left behind before the first frame) belong together.
"""

from __future__ import annotations

import json
import shutil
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
    sha256_of,
)
from autolabel.errors import BagError, DatasetError
from autolabel.geo import LocalFrame
from autolabel.recording.drive import group_drives
from autolabel.recording.msgdefs import types_from_dir
from autolabel.recording.reader import RecordingReader, group_recordings
from autolabel.rig import GnssRig, Rig
from autolabel.stages.executors import current as current_executor
from autolabel.stages.executors import spreads
from autolabel.stages.extract import drive, windows
from autolabel.stages.extract.drive import DriveTask, one_recording
from autolabel.stages.extract.options import NO_HEADING, ExtractOptions
from autolabel.stages.extract.outputs import (
    FrameSink,
    camera_entry,
    gnss_columns,
    gnss_table,
    input_files,
    save_camera_info,
)
from autolabel.stages.runtime import run_tasks

__all__ = ["NO_HEADING", "STAGE", "ExtractOptions", "ExtractResult", "extract"]

STAGE = "extract"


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
        cleared = (ds.manifest().get("cleared") or {}) if ds.exists() else {}
        cleared = {k: v for k, v in cleared.items() if k != STAGE}
        ds.manifest_path.unlink(missing_ok=True)
        remove_temporaries(root)
        if cleared:  # what later stages ran with: their re-runs keep it (Dataset.last_params)
            ds.update_manifest(cleared=cleared)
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
    jobs: int = 1,
    window_s: float | None = windows.DEFAULT_WINDOW_S,
) -> ExtractResult:
    """Extract frames with synchronised poses from `recordings` into the dataset `out`.

    Args:
        recordings: Recording paths (none: a dataset whose extract is complete resumes without
            them); split files of one drive are grouped (see
            `group_recordings`), files whose time ranges overlap are one drive (see
            `group_drives`), different drives stay separate recordings.
        out: The dataset folder (created).
        rig: The robot; None means no lever arm and topics chosen automatically.
        options: Stage parameters.
        overwrite: Replace a dataset extracted with other parameters.
        command_line: Recorded in the manifest.
        advance: Progress callback, called with the number of messages read.
        jobs: Workers for several drives (process executor; Dask: its local cluster's size).
        window_s: With fewer drives than `jobs`, a drive longer than this many seconds is
            split into tasks of this length (see `windows.py`); None: one task per drive.
            The dataset is the same either way.

    Raises:
        BagError, SyncError, DatasetError, CameraError, FieldMapError: one line naming the
            file, topic or key and what to do.
    """
    options = options or ExtractOptions()
    root = Path(out)
    if not recordings and (Dataset(root).stage(STAGE) or {}).get("complete"):
        # a finished dataset resumes without its recordings (moved, or on another machine)
        result = ExtractResult(root, resumed=True, already_complete=True)
        result.frames = int(Dataset(root).stage(STAGE)["counts"]["frames"])  # type: ignore[index]
        result.notes.append(f"{root}: extract is complete; its recordings are not needed")
        return result
    extra_types = types_from_dir(options.msg_dir) if options.msg_dir else None
    groups = group_drives(group_recordings(recordings), extra_types)
    if not groups:
        raise BagError("no recording given: name a .bag, .mcap or .db3 file or a ROS 2 bag folder")
    gnss_rig = rig.gnss if rig else GnssRig(None, None, (0.0, 0.0, 0.0), None, 0.0)
    inputs = input_files(groups)
    named = Dataset(root).portable_path
    params: dict[str, Any] = {
        "recordings": [{"name": g.name, "paths": [named(p) for p in g.paths]} for g in groups],
        "inputs": [
            {k: named(v) if k == "path" else v for k, v in i.items() if k != "recording"}
            for i in inputs
        ],
        "options": asdict(options),
        "rig": rig.raw if rig else None,
    }
    if options.field:  # the survey places the local frame: known by its name and bytes
        params["options"] = {**params["options"], "field": named(options.field)}
        params["field_sha256"] = sha256_of(options.field)
    params = json.loads(json.dumps(params, default=str))
    fresh = not root.exists()
    ds, resumed, complete = _prepare(root, params, overwrite)
    try:
        return _extract(ds, groups, inputs, params, rig, gnss_rig, options, extra_types,
                        resumed, complete, command_line, advance, jobs, window_s)  # fmt: skip
    except BaseException:
        if fresh and current_executor().kind != "dask":
            _discard_if_empty(root)
        raise


def _discard_if_empty(root: Path) -> None:
    """Remove a dataset folder this run made when it failed before writing any frame.

    So a failed command leaves nothing behind (no folder holding only dataset.json); once a
    frame exists the folder stays, and a re-run resumes it. Not on Dask: its workers are
    stopped only when the command's cluster closes, after this, and a task still running
    would write its frames into a folder whose dataset.json was gone (a folder a re-run
    refuses as not a dataset); the folder stays, and a re-run starts it afresh.
    """
    frames = root / "frames"
    if frames.is_dir() and any(p.is_file() for p in frames.rglob("*")):
        return
    shutil.rmtree(root, ignore_errors=True)


def _extract(
    ds: Dataset,
    groups: list[Any],
    inputs: list[dict[str, Any]],
    params: dict[str, Any],
    rig: Rig | None,
    gnss_rig: GnssRig,
    options: ExtractOptions,
    extra_types: Any,
    resumed: bool,
    complete: bool,
    command_line: str | None,
    advance: Callable[[int], None] | None,
    jobs: int,
    window_s: float | None,
) -> ExtractResult:
    """Extract into a prepared dataset (see `extract`)."""
    root = ds.root
    result = ExtractResult(root, resumed=resumed, already_complete=complete)
    if complete:
        stage = ds.stage(STAGE) or {}
        result.frames = int(stage.get("counts", {}).get("frames", 0))
        result.notes.append(f"{root}: extract is already complete with these parameters")
        return result
    ds.update_manifest(
        tool={"name": "autolabel", "version": __version__},
        rig=rig.raw if rig else None,
        rig_path=Path(rig.path).name if rig and rig.path else None,
        inputs=inputs,
    )
    ds.set_stage(STAGE, {"complete": False, "command_line": command_line, "params": params})

    frame, make_frame = _local_frame_maker(options)
    gnss: list[dict[str, Any]] = []
    summaries: list[dict[str, Any]] = []
    camera_info: tuple[str, Any] | None = None
    dropped: Counter[str] = Counter()
    plans, frame = windows.plan_drives(
        groups, ds, rig, gnss_rig, options, (frame, make_frame), extra_types, jobs, window_s,
        advance,
    )  # fmt: skip
    tasks = [
        task
        for i, rec in enumerate(groups)
        for task in (plans[i].tasks if i in plans else [DriveTask(rec)])
    ]
    spread = spreads(jobs, len(tasks))
    if spread and frame is None:
        frame = drive.local_frame(groups, ds, rig, gnss_rig, options, make_frame, extra_types)
    windowed = {p.recording.name: p for p in plans.values()}
    # frames.parquet is streamed in batches to a temporary file, renamed when all went well
    with atomic_path(ds.path(FRAMES)) as frames_tmp:
        with FrameSink(frames_tmp) as sink:
            if spread:
                initargs = (str(root), rig, gnss_rig, options, frame, extra_types)
                for part in run_tasks(tasks, windows.work, drive.init, initargs, jobs, root):
                    if isinstance(part, windows.WindowOutput):
                        p = windowed[part.recording]
                        p.outputs.append(part)
                        if len(p.outputs) < len(p.tasks):
                            continue
                        part = windows.finish(p, ds, rig, gnss_rig, options, frame, extra_types)
                    sink.add_table(part.frames)
                    _note_damage(inputs, part.summary["damage"])
                    gnss.append(part.gnss)
                    summaries.append(part.summary)
                    dropped.update(part.summary["frames_dropped"])
                    result.notes.extend(part.notes)
                    camera_info = camera_info or part.camera_info
                    if advance:
                        advance(part.messages)
            for rec in [] if spread else groups:
                with RecordingReader(rec, extra_types) as reader:
                    summary, track, frame = one_recording(
                        reader, ds, rig, gnss_rig, options, frame, make_frame, sink.add, advance
                    )
                _note_damage(inputs, summary["damage"])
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
    counts: dict[str, Any] = {
        "frames": sink.count,
        "frames_dropped": dict(sorted(dropped.items())),
        "fixes": sum(s["gnss"]["fixes"] for s in summaries),
        "fixes_used": sum(s["gnss"]["fixes_used"] for s in summaries),
    }
    recorded = [
        {**r, "damage": [{**d, "path": ds.portable_path(d["path"])} for d in r["damage"]]}
        for r in summaries
    ]
    manifest: dict[str, Any] = {"recordings": recorded, "inputs": _portable(ds, inputs)}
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


def _portable(ds: Dataset, inputs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return the input entries with their files (and damage reports) named portably."""
    out = []
    for i in inputs:
        entry = {**i, "path": ds.portable_path(i["path"])}
        if isinstance(i.get("damage"), dict) and "path" in i["damage"]:
            entry["damage"] = {**i["damage"], "path": ds.portable_path(i["damage"]["path"])}
        out.append(entry)
    return out


def _note_damage(inputs: list[dict[str, Any]], damage: list[dict[str, Any]]) -> None:
    """Mark the input files a drive found cut short (it was read up to the cut)."""
    for d in damage:
        for entry in inputs:
            if entry["path"] == str(Path(d["path"]).resolve()):
                entry["damage"] = d
