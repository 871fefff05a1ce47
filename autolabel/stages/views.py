"""The views stage: virtual pinhole views of every frame, with masks and angle labels.

Which views a frame gets is a `Sampling`: fixed yaw (pitch, roll) lists, uniform draws from
ranges, or both, drawn from a numpy Generator seeded by the sampling seed and the frame, so a
frame's views are the same whatever the order, the number of workers or an interruption.
Each view writes `views/images/<recording>/<frame_id>_<k>.png` and, for a posed frame with a
field map, `views/masks/<recording>/<frame_id>_<k>.png`; `views.parquet` has one row per view.
"""

from __future__ import annotations

import math
import shutil
import zlib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import pyarrow as pa

from autolabel.camera.base import CameraModel
from autolabel.dataset.manifest import (
    FRAMES,
    VIEWS,
    Dataset,
    FramePoses,
    read_png,
    remove_temporaries,
    write_png,
)
from autolabel.errors import ViewError
from autolabel.field.fieldmap import DEFAULT_WINDOW, FieldMap
from autolabel.stages.fieldmap import dataset_field
from autolabel.field.ground import planar_pose
from autolabel.stages.preview import to_bgr8
from autolabel.label.project import label_fractions
from autolabel.stages.project import Pose, check_sizes, dataset_camera, ground_for, run_tasks
from autolabel.transform import Rigid
from autolabel.label.views import RELATIVE_TO, StereoTable, View, ViewCutter, angle_class, row_angle

STAGE = "views"


@dataclass(frozen=True)
class Sampling:
    """Which views each frame gets, in degrees. Lists combine: yaws x pitches x rolls."""

    fov_deg: float = 60.0
    width: int = 640
    height: int = 480
    yaw_deg: tuple[float, ...] = ()
    yaw_ranges: tuple[tuple[float, float], ...] = ()
    per_range: int = 1
    """Uniform draws from each yaw range, per frame."""
    pitch_deg: tuple[float, ...] = (0.0,)
    pitch_range: tuple[float, float] | None = None
    """When given, each view draws its pitch from it (instead of the list)."""
    roll_deg: tuple[float, ...] = (0.0,)
    roll_range: tuple[float, float] | None = None
    relative_to: str = "base"
    seed: int = 0
    class_bins: tuple[float, float] = (-5.0, 5.0)
    """Row angle (deg) below the first edge: 'right'; above the second: 'left'."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ViewError(f"view size {self.width}x{self.height}: give --size WxH with W, H > 0")
        if not 0 < self.fov_deg < 180:
            raise ViewError(
                f"--fov {self.fov_deg:g}: a pinhole view needs a field of view in (0, 180) deg"
            )
        ranges: list[tuple[str, tuple[float, float] | None]] = [
            ("--yaw-range", r) for r in self.yaw_ranges
        ]
        ranges += [("--pitch-range", self.pitch_range), ("--roll-range", self.roll_range)]
        for flag, r in ranges:
            if r is not None and not r[0] < r[1]:
                raise ViewError(f"{flag} {r[0]:g}:{r[1]:g} is empty: give LOW:HIGH with LOW < HIGH")
        if self.per_range < 1:
            raise ViewError(f"--per-range {self.per_range}: give 1 or more draws per range")
        if not self.pitch_deg or not self.roll_deg:
            raise ViewError("--pitch and --roll need at least one value")
        if self.relative_to not in RELATIVE_TO:
            raise ViewError(f"--relative-to {self.relative_to!r}: give 'base' or 'camera'")
        if not self.class_bins[0] <= self.class_bins[1]:
            raise ViewError(f"--class-bins {self.class_bins}: give LOW,HIGH with LOW <= HIGH")

    def draw(self, key: str) -> list[View]:
        """Return the views of the frame named `key` (e.g. 'recording/frame_id')."""
        rng = np.random.default_rng([self.seed, zlib.crc32(key.encode())])
        yaws = list(self.yaw_deg) or ([] if self.yaw_ranges else [0.0])
        for lo, hi in self.yaw_ranges:
            yaws += rng.uniform(lo, hi, self.per_range).tolist()
        out = []
        for yaw in yaws:
            for pitch in self.pitch_deg if self.pitch_range is None else [None]:
                for roll in self.roll_deg if self.roll_range is None else [None]:
                    p = rng.uniform(*self.pitch_range) if pitch is None else pitch  # type: ignore[misc]
                    r = rng.uniform(*self.roll_range) if roll is None else roll  # type: ignore[misc]
                    a, b, c = np.radians([yaw, p, r]).tolist()
                    out.append(View(a, b, c, self.relative_to))
        return out

    def to_dict(self) -> dict[str, Any]:
        """Return the sampling as JSON-able values (recorded in the manifest)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


PRESETS: dict[str, dict[str, Any]] = {
    # Three classes from fixed yaws on a wide view (the first paper's left/straight/right).
    "classes-140": {"fov_deg": 140.0, "yaw_deg": (-27.0, 0.0, 27.0), "class_bins": (-13.5, 13.5)},
    # One random yaw in [-27, 27] per frame on the same wide view (its regression variant).
    "regression-140": {"fov_deg": 140.0, "yaw_ranges": ((-27.0, 27.0),)},
    # The later setting: 60 deg views, one yaw from each range, pitched 10 deg down.
    "ranges-60": {
        "fov_deg": 60.0,
        "yaw_ranges": ((-15.0, -5.0), (-5.0, 5.0), (5.0, 15.0)),
        "pitch_deg": (10.0,),
        "class_bins": (-5.0, 5.0),
    },
}


def preset(name: str, **overrides: Any) -> Sampling:
    """Return a preset sampling with `overrides` (None values are ignored).

    Yaws given in either form (a list or ranges) replace both of the preset's.
    """
    if name not in PRESETS:
        raise ViewError(f"unknown preset {name!r}: choose one of {', '.join(PRESETS)}")
    given = {k: v for k, v in overrides.items() if v is not None}
    base = dict(PRESETS[name])
    if "yaw_deg" in given or "yaw_ranges" in given:
        base.pop("yaw_deg", None)
        base.pop("yaw_ranges", None)
    return replace(Sampling(**base), **given)


class FrameTask(NamedTuple):
    """One frame's views: where its image is, its pose (None without one), its view files."""

    row: int
    """The frame's row in frames.parquet."""
    key: str
    image: Path
    pose: Pose | None
    heading_error: float
    """Robot yaw minus the row direction (rad); NaN without a pose."""
    lateral_offset: float
    """Base y in the row frame (m); NaN without a pose."""
    outputs: list[tuple[Path, Path | None]]
    reuse: bool


@dataclass
class _State:
    cutter: ViewCutter
    fmap: FieldMap | None
    params: dict[str, Any]
    sampling: Sampling
    T_base_camera: Rigid


_WORKER: dict[str, _State] = {}


def _init(
    camera: CameraModel,
    T_base_camera: Rigid,
    table: StereoTable,
    sampling: Sampling,
    fmap: FieldMap | None,
    params: dict[str, Any],
) -> None:
    cv2.setNumThreads(1)
    cutter = ViewCutter(
        camera,
        T_base_camera,
        sampling.width,
        sampling.height,
        math.radians(sampling.fov_deg),
        table=table,
    )
    _WORKER["state"] = _State(cutter, fmap, params, sampling, T_base_camera)


def frame_views(state: _State, task: FrameTask) -> list[dict[str, Any]]:
    """Cut, write and describe one frame's views (a pure function of the frame)."""
    cutter, s = state.cutter, state.sampling
    views = s.draw(task.key)
    frame = None if task.reuse else to_bgr8(read_png(task.image))
    ground = None
    T_row_base = None
    if task.pose is not None:
        tilt = Rigid.from_xyz_rpy([0, 0, 0], [task.pose.roll, task.pose.pitch, 0.0])
        T_row_base = planar_pose(0.0, task.lateral_offset, task.heading_error)
        if state.params["attitude"]:
            T_row_base = T_row_base @ tilt
        if state.fmap is not None:
            ground = ground_for(state.fmap, task.pose, state.params)
    rows = []
    for k, (view, (image_path, mask_path)) in enumerate(zip(views, task.outputs, strict=True)):
        maps, valid = cutter.map(view)
        if not valid.any():
            raise ViewError(
                f"view yaw {math.degrees(view.yaw):g}, pitch {math.degrees(view.pitch):g}, "
                f"roll {math.degrees(view.roll):g} deg sees nothing of the fisheye image; "
                "turn it towards the camera's field of view"
            )
        fractions: tuple[float | None, ...] = (None, None, None)
        if frame is not None:
            write_png(image_path, cutter.image(frame, maps))
        if ground is not None and mask_path is not None:
            if task.reuse:
                mask = read_png(mask_path)
            else:
                mask = cutter.mask(view, ground.T_ground_base, ground.labeller, valid)
                write_png(mask_path, mask)
            fractions = label_fractions(mask)
        angle = math.nan
        offset = math.nan
        if T_row_base is not None:
            T_row_view = T_row_base @ cutter.T_base_view(view)
            angle = math.degrees(row_angle(T_row_view))
            offset = float(T_row_view.translation[1])
        rows.append(
            {
                "row": task.row,
                "k": k,
                "yaw_deg": math.degrees(view.yaw),
                "pitch_deg": math.degrees(view.pitch),
                "roll_deg": math.degrees(view.roll),
                "row_angle_deg": angle,
                "lateral_offset_m": offset,
                "class": angle_class(angle, s.class_bins),
                "background_fraction": fractions[0],
                "crop_fraction": fractions[1],
                "lane_fraction": fractions[2],
                "valid_fraction": float(valid.mean()),
                "has_mask": fractions[0] is not None,
            }
        )
    return rows


def _run(task: FrameTask) -> list[dict[str, Any]]:
    return frame_views(_WORKER["state"], task)


def views_dataset(
    dataset: str | Path,
    sampling: Sampling,
    *,
    field: str | Path | None = None,
    geometry: str | None = None,
    extent: float | None = None,
    attitude: bool | None = None,
    exact: bool = False,
    jobs: int = 1,
    advance: Callable[[int], None] | None = None,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Cut the views of every frame of a dataset and write views.parquet.

    Args:
        dataset: The dataset folder.
        sampling: Which views each frame gets.
        field: Field map for the masks and row labels; None: the project stage's, else the
            fieldmap stage's, else none (views without masks or row labels).
        geometry: `local` or `map`; None: the project stage's, else `local`.
        extent: Look-ahead of the labels, m; None: the project stage's, else 5.
        attitude: Apply measured roll and pitch; None: as the project stage did.
        exact: Evaluate the fisheye's `ray_to_pixel` for every view pixel (slower).
        jobs: Worker processes.
        advance: Progress callback, one unit per frame.
        overwrite: Redo every view even when the stage ran with other parameters.

    Returns:
        Counts: frames, views, frames reused, frames without a pose.
    """
    ds = Dataset(dataset)
    manifest = ds.manifest()
    step = advance or (lambda n: None)
    projected = ds.stage_params("project")
    stored = projected.get("field") or ds.stage_params("fieldmap").get("field")
    field = Path(field).resolve() if field else ds.stored_path(stored)
    params: dict[str, Any] = {
        "sampling": sampling.to_dict(),
        "field": ds.store_path(field) if field else None,
        "geometry": geometry or projected.get("geometry", "local"),
        "extent_m": float(extent if extent is not None else projected.get("extent_m", 5.0)),
        "attitude": bool(attitude if attitude is not None else projected.get("attitude", False)),
        "window_m": float(projected.get("window_m", DEFAULT_WINDOW)),
        "exact": bool(exact),
    }
    if params["geometry"] not in ("local", "map"):
        raise ViewError(f"unknown geometry {params['geometry']!r}: give 'local' or 'map'")
    if not params["extent_m"] > 0:
        raise ViewError(f"extent {params['extent_m']} m: the look-ahead must be > 0 m")
    camera, mount, cam_entry = dataset_camera(ds)
    params["camera"] = cam_entry
    params, redo = ds.check_params(STAGE, params, overwrite, ViewError)
    fmap = dataset_field(manifest, field, str(ds.manifest_path)) if field else None
    table = ds.read(FRAMES)
    n = table.num_rows
    poses = FramePoses.of(table)
    x, y, yaw, roll, pitch = poses.x, poses.y, poses.yaw, poses.roll, poses.pitch
    posed = poses.posed
    lateral, heading = np.full(n, np.nan), np.full(n, np.nan)
    if fmap is not None and posed.any():
        rp = fmap.row_pose(x[posed], y[posed], yaw[posed], window=params["window_m"])
        lateral[posed], heading[posed] = rp.lateral_offset, rp.heading_error
    posed &= np.isfinite(lateral) | (fmap is None)
    check_sizes(table, camera, ViewError)
    recordings = table.column("recording").to_pylist()
    frame_ids = table.column("frame_id").to_pylist()
    images = table.column("image_path").to_pylist()
    stamps = (
        table.column("stamp_ns").to_pylist() if "stamp_ns" in table.column_names else [None] * n
    )
    tasks = []
    for i in range(n):
        key = f"{recordings[i]}/{frame_ids[i]}"
        outputs = []
        for k in range(len(sampling.draw(key))):
            image = ds.path(f"views/images/{key}_{k}.png")
            mask = ds.path(f"views/masks/{key}_{k}.png") if fmap and posed[i] else None
            outputs.append((image, mask))
        done = all(a.is_file() and (b is None or b.is_file()) for a, b in outputs)
        pose = Pose(x[i], y[i], yaw[i], roll[i], pitch[i]) if posed[i] else None
        tasks.append(
            FrameTask(
                i, key, ds.path(images[i]), pose, heading[i], lateral[i], outputs, done and not redo
            )
        )
    ds.set_stage(STAGE, {"params": params, "complete": False})
    if redo:  # views of other parameters (perhaps more per frame) must not linger beside these
        shutil.rmtree(ds.path("views"), ignore_errors=True)
    remove_temporaries(ds.path("views"))
    table_ = StereoTable(camera) if not exact else None
    initargs = (camera, mount, table_, sampling, fmap, params)
    rows: list[dict[str, Any]] = []
    for result in run_tasks(tasks, _run, _init, initargs, jobs):
        rows += result
        step(1)
    id_type = table.schema.field("frame_id").type
    views = _views_table(rows, tasks, sampling, recordings, frame_ids, id_type, stamps, heading, ds)
    ds.write(VIEWS, views)
    counts = {
        "frames": n,
        "views": len(rows),
        "reused_frames": sum(t.reuse for t in tasks),
        "frames_without_pose": int((~posed).sum()),
        "frames_without_labels": sum(t.pose is None or fmap is None for t in tasks),
    }
    ds.set_stage(STAGE, {"params": params, "complete": True, "counts": counts})
    return counts


_COLUMNS = (
    "view_id",
    "recording",
    "frame_id",
    "stamp_ns",
    "image_path",
    "mask_path",
    "fov_deg",
    "width",
    "height",
    "relative_to",
    "yaw_deg",
    "pitch_deg",
    "roll_deg",
    "row_angle_deg",
    "heading_error_deg",
    "lateral_offset_m",
    "class",
    "background_fraction",
    "crop_fraction",
    "lane_fraction",
    "valid_fraction",
    "seed",
)
"""The columns of views.parquet, in order (an empty table has them too)."""
_TYPES = {
    "view_id": pa.string(),
    "recording": pa.string(),
    "stamp_ns": pa.int64(),
    "image_path": pa.string(),
    "mask_path": pa.string(),
    "width": pa.int32(),
    "height": pa.int32(),
    "relative_to": pa.string(),
    "class": pa.string(),
    "seed": pa.int64(),
}
"""Column types other than float64 (frame_id keeps the type it has in frames.parquet)."""


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else value


def _views_table(
    rows: list[dict[str, Any]],
    tasks: Sequence[FrameTask],
    s: Sampling,
    recordings: list[Any],
    frame_ids: list[Any],
    id_type: pa.DataType,
    stamps: list[Any],
    heading: np.ndarray,
    ds: Dataset,
) -> pa.Table:
    def rel(p: Path | None) -> str | None:
        return None if p is None else p.relative_to(ds.root).as_posix()

    by_index = {t.row: t for t in tasks}
    types = _TYPES | {"frame_id": id_type}
    cols: dict[str, list[Any]] = {name: [] for name in _COLUMNS}
    for r in rows:
        i, k = r["row"], r["k"]
        image, mask = by_index[i].outputs[k]
        values = {
            "view_id": f"{recordings[i]}/{frame_ids[i]}/{k}",
            "recording": recordings[i],
            "frame_id": frame_ids[i],
            "stamp_ns": stamps[i],
            "image_path": rel(image),
            "mask_path": rel(mask) if r["has_mask"] else None,
            "fov_deg": s.fov_deg,
            "width": s.width,
            "height": s.height,
            "relative_to": s.relative_to,
            "yaw_deg": r["yaw_deg"],
            "pitch_deg": r["pitch_deg"],
            "roll_deg": r["roll_deg"],
            "row_angle_deg": _finite(r["row_angle_deg"]),
            "heading_error_deg": _finite(math.degrees(heading[i])),
            "lateral_offset_m": _finite(r["lateral_offset_m"]),
            "class": r["class"],
            "background_fraction": r["background_fraction"],
            "crop_fraction": r["crop_fraction"],
            "lane_fraction": r["lane_fraction"],
            "valid_fraction": r["valid_fraction"],
            "seed": s.seed,
        }
        for key, v in values.items():
            cols[key].append(v)
    return pa.table({k: pa.array(v, types.get(k, pa.float64())) for k, v in cols.items()})
