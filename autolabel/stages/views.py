"""The views stage: virtual pinhole views of every frame, with masks and angle labels.

Which views a frame gets is a `Sampling`: fixed yaw (pitch, roll) lists, uniform draws from
ranges, or both, drawn from a numpy Generator seeded by the sampling seed and the frame, so a
frame's views are the same whatever the order, the number of workers or an interruption.
Each view writes `views/images/<recording>/<frame_id>_<k>.png` and, for a posed frame with a
field map, `views/masks/<recording>/<frame_id>_<k>.png`; `views.parquet` has one row per view.

Long because the task list, the worker and the views table of one stage share the frame
keys and output paths; sampling is in sampling.py and the schema in dataset/tables.py.
"""

from __future__ import annotations

import functools
import math
import shutil
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.dataset import (
    FRAMES,
    VIEW_COLUMNS,
    VIEW_TYPES,
    VIEWS,
    Dataset,
    FramePoses,
    read_png,
    remove_temporaries,
    write_png,
)
from autolabel.errors import ViewError
from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import Ground, planar_pose, tilted
from autolabel.field.terrain import Terrain
from autolabel.label.draw import to_bgr8
from autolabel.label.project import label_fractions
from autolabel.label.views import ViewCutter, angle_class, row_angle
from autolabel.stages.boundary import cut_mask
from autolabel.stages.executors import spreads
from autolabel.stages.refine_poses import refined_attitude, refined_poses
from autolabel.stages.resume import completed_counts, field_inputs
from autolabel.stages.runtime import (
    Pose,
    check_sizes,
    ground_for,
    run_tasks,
)
from autolabel.stages.sampling import Sampling
from autolabel.stages.scene import Scene, SceneOptions, followed, frame_canopy
from autolabel.stages.tables import cached_stereo_table
from autolabel.transform import Rigid

STAGE = "views"
CUT_FROM_PROJECT = ("boundary", "far_field")
"""Project parameters under which the view masks are cut from the project's masks."""


@dataclass(frozen=True)
class ViewsResult:
    """What a run of the views stage did."""

    frames: int
    views: int
    reused_frames: int
    """Frames whose views were all up to date."""
    frames_without_pose: int
    frames_without_labels: int
    """Frames whose views have no masks (no pose, or no field map)."""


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
    source: Path | None = None
    """The project mask the view masks are cut from (`--boundary image`, `--far-field
    ignore`: masks that are not the ground's projection); None: projected for each view."""


@dataclass
class _State:
    cutter: ViewCutter
    fmap: FieldMap | None
    params: dict[str, Any]
    sampling: Sampling
    T_base_camera: Rigid


_WORKER: dict[str, _State] = {}


def init_worker(
    root: Path,
    camera: CameraModel,
    T_base_camera: Rigid,
    sampling: Sampling,
    fmap: FieldMap | None,
    params: dict[str, Any],
) -> None:
    """Set a worker up for `view_frame`: the view cutter (on the cached table), the map."""
    cv2.setNumThreads(1)
    exact = bool(params.get("exact"))
    cutter = ViewCutter(
        camera,
        T_base_camera,
        sampling.width,
        sampling.height,
        math.radians(sampling.fov_deg),
        exact=exact,  # --exact: ray_to_pixel for every view pixel, no table
        table=None if exact else cached_stereo_table(root, camera),
    )
    _WORKER["state"] = _State(cutter, fmap, params, sampling, T_base_camera)


def frame_views(
    state: _State,
    task: FrameTask,
    ground: Ground | None = None,
    image: Callable[[], NDArray[Any]] | None = None,
) -> list[dict[str, Any]]:
    """Cut, write and describe one frame's views (a pure function of the frame).

    Args:
        state: The worker's cutter, field map and parameters.
        task: The frame.
        ground: Its ground (`ground_for` with the stage's parameters), if already known.
        image: Returns the frame's decoded image, if another step decodes it too.
    """
    cutter, s = state.cutter, state.sampling
    views = s.draw(task.key)
    frame = None
    if not task.reuse:
        frame = to_bgr8(image() if image is not None else read_png(task.image))
    T_row_base = None
    if task.pose is not None:
        # The base as its masks stand it: the measured attitude, else its terrain's slope.
        T_row_base = planar_pose(0.0, task.lateral_offset, task.heading_error)
        p = task.pose
        attitude = (p.roll, p.pitch) if state.params["attitude"] else None
        tilt = tilted(T_row_base, p.terrain, p.yaw, attitude)[1]
        if tilt is not None:
            T_row_base = T_row_base @ tilt
    if task.pose is None or state.fmap is None:
        ground = None
    elif ground is None:
        ground = ground_for(state.fmap, task.pose, state.params)
    rows = []
    for k, (view, (image_path, mask_path)) in enumerate(zip(views, task.outputs, strict=True)):
        maps, valid = cutter.map(view)
        seen = np.count_nonzero(valid)  # (mean() of a bool array sums it as float64)
        if not seen:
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
            elif task.source is not None:
                mask = cut_mask(_project_mask(task.source), maps, valid)
                write_png(mask_path, mask)
            else:
                assert task.pose is not None  # (a frame with a ground has a pose and a map)
                assert state.fmap is not None
                canopy = frame_canopy(state.fmap, task.pose, ground, state.params)
                mask = cutter.mask(
                    view, ground.T_ground_base, ground.labeller, valid, ground.terrain, canopy
                )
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
                "valid_fraction": seen / valid.size,
                "has_mask": fractions[0] is not None,
            }
        )
    return rows


def _project_mask(path: Path) -> NDArray[np.uint8]:
    """Return the project stage's mask of a frame, which the views' masks are cut from."""
    if not path.is_file():
        raise ViewError(
            f"{path}: no mask to cut the view masks from; run 'autolabel project' first"
        )
    return read_png(path)


def view_frame(
    task: FrameTask,
    ground: Ground | None = None,
    image: Callable[[], NDArray[Any]] | None = None,
) -> list[dict[str, Any]]:
    """Return `frame_views` in a worker set up by `init_worker`."""
    return frame_views(_WORKER["state"], task, ground, image)


def _run(task: FrameTask) -> list[dict[str, Any]]:
    return view_frame(task)


def views_dataset(
    dataset: str | Path,
    sampling: Sampling | None = None,
    scene: SceneOptions | None = None,
    *,
    exact: bool | None = None,
    jobs: int = 1,
    advance: Callable[[int], None] | None = None,
    overwrite: bool = False,
) -> ViewsResult:
    """Cut the views of every frame of a dataset and write views.parquet.

    Args:
        dataset: The dataset folder.
        sampling: Which views each frame gets; None: as the stage last ran, else `Sampling()`.
        scene: The field map (for the masks and row labels), geometry, look-ahead,
            attitude, ground and canopy height (`stages.scene`); what it leaves None: as the
            stage last ran, else as the project stage did, else the project stage's defaults;
            no field map at all: views without masks or row labels.
        exact: Evaluate the fisheye's `ray_to_pixel` for every view pixel (slower); None: as
            the stage last ran, else False.
        jobs: Worker processes.
        advance: Progress callback, one unit per frame.
        overwrite: Redo every view even when the stage ran with other parameters.

    Returns:
        The counts, also recorded in dataset.json.
    """
    plan = plan_views(
        dataset,
        sampling,
        scene,
        exact=exact,
        advance=advance,
        overwrite=overwrite,
    )
    if isinstance(plan, ViewsResult):
        return plan
    step = advance or (lambda n: None)
    rows: list[dict[str, Any]] = []
    prepare = functools.partial(plan.prepare, jobs)
    for result in run_tasks(
        plan.tasks, _run, init_worker, plan.initargs, jobs, plan.ds.root, prepare
    ):
        rows += result
        step(1)
    return plan.finish(rows)


@dataclass
class ViewsPlan:
    """The views stage's work, planned: its tasks, and what it writes when they are done."""

    ds: Dataset
    table: pa.Table
    params: dict[str, Any]
    inputs: dict[str, Any]
    tasks: list[FrameTask]
    sampling: Sampling
    heading: NDArray[np.float64]
    posed: NDArray[np.bool_]
    has_field: bool
    initargs: tuple[Any, ...]
    """`init_worker`'s arguments."""

    def prepare(self, jobs: int) -> None:
        """Build the stereographic table once, here, for every worker (when there are any)."""
        if not self.params["exact"] and spreads(jobs, sum(not t.reuse for t in self.tasks)):
            cached_stereo_table(self.ds.root, self.initargs[1])

    def finish(self, rows: list[dict[str, Any]]) -> ViewsResult:
        """Write views.parquet from the tasks' rows (in task order); mark the stage complete."""
        table, ds, tasks = self.table, self.ds, self.tasks
        recordings = table.column("recording").to_pylist()
        frame_ids = table.column("frame_id").to_pylist()
        n = table.num_rows
        stamps = (
            table.column("stamp_ns").to_pylist() if "stamp_ns" in table.column_names else [None] * n
        )
        id_type = table.schema.field("frame_id").type
        views = _views_table(
            rows, tasks, self.sampling, recordings, frame_ids, id_type, stamps, self.heading, ds
        )
        ds.write(VIEWS, views)
        result = ViewsResult(
            frames=n,
            views=len(rows),
            reused_frames=sum(t.reuse for t in tasks),
            frames_without_pose=int((~self.posed).sum()),
            frames_without_labels=sum(t.pose is None or not self.has_field for t in tasks),
        )
        entry = {
            "params": self.params,
            "complete": True,
            "counts": asdict(result),
            "inputs": self.inputs,
        }
        ds.set_stage(STAGE, entry)
        return result


OPTIONS = ("sampling",)
"""The parameters a re-run after an upstream --overwrite takes from the stage's last run when
not given; the ones it shares with the project stage (geometry, extent, attitude) follow that
stage's new run, as they do on a first run."""


def plan_views(
    dataset: str | Path,
    sampling: Sampling | None = None,
    scene: SceneOptions | None = None,
    *,
    exact: bool | None = None,
    advance: Callable[[int], None] | None = None,
    overwrite: bool = False,
    frames: pa.Table | None = None,
) -> ViewsPlan | ViewsResult:
    """Check `views_dataset`'s parameters and list its tasks (its arguments, its errors).

    `frames`: the frames table to read poses from instead of frames.parquet (the project
    stage's, before it is written, in a fused pass). Returns the recorded result of a stage
    complete with these parameters (nothing to do), else the plan; the stage is then marked
    incomplete and views of other parameters or cut short are removed.
    """
    ds = Dataset(dataset)
    manifest = ds.manifest()
    step = advance or (lambda n: None)
    # Options left None: as this stage last ran, else as the project stage did.
    own = ds.stage_params(STAGE) or {  # cleared by an upstream --overwrite: its options stay
        k: v for k, v in ds.last_params(STAGE).items() if k in OPTIONS
    }
    if not ds.stage_params("project") and ds.last_params("project"):
        raise ViewError(
            f"{ds.root}: re-running an earlier stage cleared the project stage, whose field "
            "map, geometry and attitude the views follow; run 'autolabel project' first"
        )
    follows = followed(ds)
    world = Scene.resolve(ds, scene, follows=follows, own=own, error=ViewError, need_field=False)
    field = world.field
    if sampling is None:
        sampling = Sampling.from_dict(own["sampling"]) if own.get("sampling") else Sampling()
    exact = bool(exact if exact is not None else own.get("exact", False))
    params: dict[str, Any] = {"sampling": sampling.to_dict(), **world.params(), "exact": exact}
    camera, mount = world.camera, world.mount
    if ds.stage_params("project").get("refine"):  # the masks' refined poses (docs/refine.md)
        params["refined_poses"] = ds.stage_params("project")["refine"]
    cut = {k: v for k, v in ds.stage_params("project").items() if k in CUT_FROM_PROJECT}
    if cut:  # masks the ground does not give: cut from the project stage's (docs/project.md)
        params["masks_from_project"] = cut
    params, redo = ds.check_params(STAGE, params, overwrite, ViewError)
    inputs = field_inputs(manifest, field, str(ds.manifest_path)) if field else {}
    finished = completed_counts(ds, STAGE, params, redo, inputs, lambda: _outputs(ds))
    if finished is not None:
        step(int(finished["frames"]))
        return ViewsResult(**{**finished, "reused_frames": int(finished["frames"])})
    fmap = world.fmap if field else None
    table = ds.read(FRAMES) if frames is None else frames
    n = table.num_rows
    poses = FramePoses.of(table)
    x, y, yaw, roll, pitch = poses.x, poses.y, poses.yaw, poses.roll, poses.pitch
    if "refined_poses" in params:  # the poses and attitude the masks were made from
        x, y, yaw = refined_poses(table, x, y, yaw)
        columns = {name: table.column(name) for name in table.column_names}
        roll, pitch = refined_attitude(columns, roll, pitch)
    posed = poses.posed
    lateral, heading = np.full(n, np.nan), np.full(n, np.nan)
    if fmap is not None and posed.any():
        rp = fmap.row_pose(x[posed], y[posed], yaw[posed], window=params["window_m"])
        lateral[posed], heading[posed] = rp.lateral_offset, rp.heading_error
    posed &= np.isfinite(lateral) | (fmap is None)
    check_sizes(table, camera, ViewError)
    terrains: list[Terrain | None] = [None] * n
    if fmap is not None:
        terrains = world.grounds(table, poses).terrains
    recordings = table.column("recording").to_pylist()
    frame_ids = table.column("frame_id").to_pylist()
    images = table.column("image_path").to_pylist()
    tasks = []
    for i in range(n):
        key = f"{recordings[i]}/{frame_ids[i]}"
        outputs = []
        for k in range(len(sampling.draw(key))):
            image = ds.path(f"views/images/{key}_{k}.png")
            mask = ds.path(f"views/masks/{key}_{k}.png") if fmap and posed[i] else None
            outputs.append((image, mask))
        done = all(a.is_file() and (b is None or b.is_file()) for a, b in outputs)
        pose = Pose(x[i], y[i], yaw[i], roll[i], pitch[i], terrains[i]) if posed[i] else None
        source = ds.path(f"masks/{key}.png") if cut and fmap and posed[i] else None
        tasks.append(
            FrameTask(
                i,
                key,
                ds.path(images[i]),
                pose,
                heading[i],
                lateral[i],
                outputs,
                done and not redo,
                source,
            )
        )
    ds.set_stage(STAGE, {"params": params, "complete": False})
    if redo:  # views of other parameters (perhaps more per frame) must not linger beside these
        shutil.rmtree(ds.path("views"), ignore_errors=True)
    for folder in ("views", "cache"):  # a cut-short write of the stereo table's cache too
        remove_temporaries(ds.path(folder))
    initargs = (ds.root, camera, mount, sampling, fmap, params)
    return ViewsPlan(
        ds, table, params, inputs, tasks, sampling, heading, posed, fmap is not None, initargs
    )


def _outputs(ds: Dataset) -> list[str] | None:
    """Return the view files a complete run wrote (from views.parquet), None if unknown."""
    if not ds.path(VIEWS).is_file():
        return None
    views = ds.read(VIEWS)
    paths = views.column("image_path").to_pylist() + views.column("mask_path").to_pylist()
    return [p for p in paths if p is not None]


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
    types = VIEW_TYPES | {"frame_id": id_type}
    cols: dict[str, list[Any]] = {name: [] for name in VIEW_COLUMNS}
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
