"""Refined poses for the project stage: every frame's search in workers, then the drive's fit.

`refine_poses` runs `autolabel.refine.drive.refine_frame` over the posed frames of a frames
table; `apply_refinement` fuses each correction with the recorded pose, smooths along the
drive and returns the poses the masks are made from and the columns frames.parquet keeps
(`refined_attitude` reads the smoothed roll and pitch back from those columns).
`refine_one_image` is single-image mode's: it writes MASK.json beside the mask.

Every frame's search result is kept in `cache/refine/<recording>/<frame_id>.json` (written
atomically as it arrives) under a key of everything it depends on: the image's bytes, the
recorded pose, the fix's uncertainty, the camera, the field map and the settings. A re-run,
after an interruption or with other mask settings, reuses the searches whose key is unchanged.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.dataset import Dataset, FramePoses, float_column, write_json
from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import StraightRows, planar_pose
from autolabel.field.terrain import Terrain
from autolabel.label.draw import to_bgr8
from autolabel.refine.cues import Cue
from autolabel.refine.drive import (
    DriveRefine,
    RefineTask,
    corrected,
    init_worker,
    run_worker,
    smoothed_attitude,
    smoothed_corrections,
)
from autolabel.refine.record import refine_record
from autolabel.refine.search import REFINED, PoseFit, SearchBox, refine_image
from autolabel.stages.runtime import dataset_camera, run_tasks
from autolabel.transform import Rigid

SEARCH_VERSION = 2
"""Bumped when the search itself changes (2: the coarse first grid), so no cached result of
another search is reused."""


def refine_drive(
    ds: Dataset,
    table: pa.Table,
    fmap: FieldMap,
    window: float,
    shared: tuple[Rigid, dict[str, Any], DriveRefine],
    jobs: int,
    terrains: Sequence[Terrain | None] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], dict[str, Any]]:
    """Return the refined x, y, yaw of every frame and the refine columns of frames.parquet.

    Args:
        ds: The dataset.
        table: Its frames table.
        fmap: The field map the masks are labelled on.
        window: The field map's row-pose window, m.
        shared: The camera mount, the project stage's parameters and the refine settings.
        jobs: Worker processes.
        terrains: Each frame's ground surface (`stages.grounds`; None: the plane).
    """
    camera = dataset_camera(ds)[0]
    mount, params, refine = shared
    poses = FramePoses.of(table)
    rp = fmap.row_pose(poses.x, poses.y, poses.yaw, window=window)
    initargs = (camera, mount, fmap, params, refine)
    fits = refine_poses(ds, table, poses, rp, initargs, jobs, terrains)
    return apply_refinement(table, poses, rp, fits, refine)


def refine_counts(columns: dict[str, Any]) -> dict[str, int]:
    """Return the refined and the left-as-recorded frames of `refine_drive`'s columns."""
    if not columns:
        return {}
    status = columns["refine_status"].to_pylist()
    weak = sum(s is not None and s != REFINED for s in status)
    return {"refined": status.count(REFINED), "refine_weak": weak}


def refine_poses(
    ds: Dataset,
    table: pa.Table,
    poses: FramePoses,
    rp: Any,
    initargs: tuple[Any, ...],
    jobs: int,
    terrains: Sequence[Terrain | None] | None = None,
) -> list[PoseFit | None]:
    """Search every posed frame on the field map for its pose correction (in workers)."""
    images = table.column("image_path").to_pylist()
    frame_ids = table.column("frame_id").to_pylist()
    std = float_column(table, "horizontal_std_m")
    ok = poses.posed & np.isfinite(rp.lateral_offset)
    ground: Sequence[Terrain | None] = terrains or [None] * table.num_rows
    tasks = [
        RefineTask(
            int(i),
            ds.path(images[i]),
            str(frame_ids[i]),
            (poses.x[i], poses.y[i], poses.yaw[i], poses.roll[i], poses.pitch[i]),
            float(std[i]),
            ground[int(i)],
        )
        for i in np.flatnonzero(ok)
    ]
    fits: list[PoseFit | None] = [None] * table.num_rows
    recordings = table.column("recording").to_pylist()
    settings = _settings_key(initargs, (ds.manifest().get("rig") or {}).get("field"))
    todo, keys = [], {}
    for task in tasks:
        cache = _cache_path(ds, recordings[task.row], task.frame_id)
        key = _task_key(settings, task)
        keys[task.row] = (cache, key)
        fits[task.row] = _cached(cache, key)
        if fits[task.row] is None:
            todo.append(task)
    for row, fit in run_tasks(todo, run_worker, init_worker, initargs, jobs):
        fits[row] = fit
        cache, key = keys[row]
        write_json(cache, {"key": key, "fit": asdict(fit)})
    return fits


def _cache_path(ds: Dataset, recording: str, frame_id: str) -> Path:
    return ds.path(f"cache/refine/{recording}/{frame_id}.json")


def _settings_key(initargs: tuple[Any, ...], rig_field: Any = None) -> str:
    """Return a digest of what every frame's search shares (camera, mount, map, settings).

    `rig_field` is the rig's `[field]` table, which a map built from a survey depends on.
    """
    _camera, mount, _fmap, params, refine = initargs
    shared = {
        "camera": params.get("camera"),
        "camera_sha256": params.get("camera_sha256"),
        "field_sha256": params.get("field_sha256"),
        "rig_field": rig_field,
        "mount": np.round(mount.matrix(), 12).tolist(),
        "ground": {
            k: params.get(k)
            for k in ("geometry", "extent_m", "attitude", "window_m", "ground")
            if k != "ground" or params.get(k) is not None  # records of the plane stay equal
        },
        "refine": refine.search_dict(),
        "search_version": SEARCH_VERSION,
    }
    return hashlib.sha256(json.dumps(shared, sort_keys=True, default=str).encode()).hexdigest()


def _task_key(settings: str, task: RefineTask) -> str:
    """Return the cache key of one frame's search: the shared settings, its image and pose."""
    h = hashlib.sha256(settings.encode())
    h.update(task.image.read_bytes() if task.image.is_file() else b"")
    h.update(np.asarray([*task.pose, task.horizontal_std], dtype=np.float64).tobytes())
    if task.terrain is not None:
        h.update(repr(task.terrain).encode())
    return h.hexdigest()


def _cached(path: Path, key: str) -> PoseFit | None:
    """Return the search result cached at `path` under `key`, None if absent or stale."""
    try:
        entry = json.loads(path.read_text(encoding="utf-8"))
        if entry.get("key") != key:
            return None
        return PoseFit(**entry["fit"])
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def apply_refinement(
    table: pa.Table, poses: FramePoses, rp: Any, fits: list[PoseFit | None], refine: DriveRefine
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], dict[str, Any]]:
    """Return the refined x, y, yaw of every frame and the refine columns of frames.parquet."""
    stamps = np.asarray(table.column("stamp_ns").fill_null(0).to_numpy(), dtype=np.int64)
    t = (stamps - (stamps.min() if len(stamps) else 0)) * 1e-9
    group = [str(r) for r in table.column("recording").to_pylist()]
    std = float_column(table, "horizontal_std_m")
    dy, dh = smoothed_corrections(t, group, rp.lateral_offset, rp.heading_error, fits, refine, std)
    roll = np.radians(float_column(table, "roll_deg"))
    pitch = np.radians(float_column(table, "pitch_deg"))
    dr, dp = smoothed_attitude(t, group, roll, pitch, fits, refine)
    x, y, yaw = poses.x.copy(), poses.y.copy(), poses.yaw.copy()
    for i in np.flatnonzero(poses.posed):
        x[i], y[i], yaw[i] = corrected(x[i], y[i], yaw[i], dy[i], dh[i])
    has = np.array([f is not None for f in fits], dtype=bool)
    columns = {
        "refined_lateral_offset_m": pa.array(rp.lateral_offset + dy, pa.float64(), mask=~has),
        "refined_heading_error_deg": pa.array(
            np.degrees(rp.heading_error + dh), pa.float64(), mask=~has
        ),
        "refined_roll_deg": pa.array(np.degrees(roll + dr), pa.float64(), mask=~has),
        "refined_pitch_deg": pa.array(np.degrees(pitch + dp), pa.float64(), mask=~has),
        "refine_score": pa.array([f.score_after if f else None for f in fits], pa.float64()),
        "refine_score_before": pa.array(
            [f.score_before if f else None for f in fits], pa.float64()
        ),
        "refine_separation": pa.array([f.separation if f else None for f in fits], pa.float64()),
        "refine_status": pa.array([f.status if f else None for f in fits], pa.string()),
    }
    return x, y, yaw, columns


def refine_one_image(
    picture: NDArray[Any],
    image: str | Path,
    model: CameraModel,
    mount: Rigid,
    rows: StraightRows,
    cue: Cue,
    box: SearchBox | None,
    output: str | Path,
    pose: tuple[float, float],
) -> tuple[float, float]:
    """Refine one image's (lateral offset, yaw) and write MASK.json; return the refined pose."""
    plant = None
    if cue.masks is not None:
        plant = cue.mask_image(Path(image).stem, (model.width, model.height))
    fit = refine_image(
        to_bgr8(picture),
        model,
        mount,
        planar_pose(0.0, *pose),
        rows,
        cue,
        box or SearchBox(),
        plant,
    )
    refined = (pose[0] + fit.lateral, pose[1] + fit.heading)
    write_json(Path(output).with_suffix(".json"), refine_record(pose, refined, fit, cue))
    return refined


def refined_attitude(
    columns: dict[str, Any], roll: NDArray[np.float64], pitch: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the roll and pitch (rad) the masks are made from.

    `refine_drive`'s columns `refined_roll_deg` and `refined_pitch_deg` where they have a
    value, else the recorded `roll` and `pitch`.
    """
    if "refined_roll_deg" not in columns:
        return roll, pitch
    out = []
    for name, recorded in (("refined_roll_deg", roll), ("refined_pitch_deg", pitch)):
        v = np.radians(np.asarray(columns[name].to_numpy(zero_copy_only=False), dtype=np.float64))
        out.append(np.where(np.isfinite(v), v, recorded))
    return out[0], out[1]


def refined_poses(
    table: pa.Table, x: NDArray[np.float64], y: NDArray[np.float64], yaw: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Return the poses `project --refine` made the masks from (the recorded ones elsewhere)."""
    if "refined_lateral_offset_m" not in table.column_names:
        return x, y, yaw
    dy = float_column(table, "refined_lateral_offset_m") - float_column(table, "lateral_offset_m")
    dh = np.radians(
        float_column(table, "refined_heading_error_deg") - float_column(table, "heading_error_deg")
    )
    dy, dh = np.nan_to_num(dy), np.nan_to_num(dh)
    return x - dy * np.sin(yaw), y + dy * np.cos(yaw), yaw + dh
