"""The project stage: a label mask for every posed frame of a dataset, in parallel, resumably.

Per frame the work is one pure function of the frame's pose (`frame_mask`); worker processes
each hold the camera's `Projector` and the field map, built once. Masks are written as PNG
(uint8 ids, the frame's size) to `masks/<recording>/<frame_id>.png` atomically, so a mask
that exists is complete. frames.parquet gains `mask_path`, the label fractions and the
row-relative pose columns of the field map; the stage's parameters go into dataset.json.
With `refine`, poses are first fitted to the images (`autolabel.stages.refine_poses`).
Long because single-image mode lives here too: it checks the same parameters.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import cv2
import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.camera.formats import load_camera
from autolabel.dataset import (
    FRAMES,
    Dataset,
    FramePoses,
    read_png,
    remove_temporaries,
    replace_columns,
    write_bytes,
    write_png,
)
from autolabel.errors import ProjectError
from autolabel.field.fieldmap import FieldMap
from autolabel.field.geometry import DEFAULT_CROP_FRACTION
from autolabel.field.ground import Ground, StraightRows, planar_pose
from autolabel.field.io import check_track
from autolabel.label.band import Band, apply_band
from autolabel.label.draw import outline, to_bgr8
from autolabel.label.project import Mask, Projector, label_fractions, label_image
from autolabel.refine.boundary import Boundary
from autolabel.refine.cues import Cue
from autolabel.refine.drive import DriveRefine
from autolabel.refine.search import SearchBox
from autolabel.stages.boundary import (
    Redrawer,
    add_record,
    boundary_counts,
    check_far_field,
    corridor,
    decode_once,
    drive_counts,
    mark_far_field,
    read_record,
    record_columns,
    write_record,
)
from autolabel.stages.executors import spreads
from autolabel.stages.refine_poses import (
    refine_counts,
    refine_drive,
    refine_one_image,
    refined_attitude,
)
from autolabel.stages.resume import completed_counts, field_inputs, mask_outputs
from autolabel.stages.runtime import (
    Pose,
    check_sizes,
    ground_for,
    row_pose_columns,
    run_tasks,
)
from autolabel.stages.scene import Scene, SceneOptions, followed, frame_canopy
from autolabel.stages.tables import cached_projector
from autolabel.transform import Rigid, camera_mount

STAGE = "project"
FRACTION_COLUMNS = ("background_fraction", "crop_fraction", "lane_fraction")


@dataclass(frozen=True)
class ProjectResult:
    """What a run of the project stage did, in frames."""

    frames: int
    projected: int
    """Masks written by this run."""
    reused: int
    """Masks that were up to date (read back only for their label fractions)."""
    skipped_no_pose: int
    refined: int = 0
    """Poses refined from their images; `refine_weak`: left as recorded (weak evidence)."""
    refine_weak: int = 0
    ground_fallback: int = 0
    """Frames whose `--ground` surface could not be built (the plane instead: `ground_note`)."""
    redrawn: int = 0
    """`--boundary image`: masks whose boundaries the image drew; `boundary_fallback`: masks
    that kept the strips (the frame's classes did not separate)."""
    boundary_fallback: int = 0


class Task(NamedTuple):
    """One frame's work: where its files are and its pose."""

    row: int
    """The frame's row in frames.parquet."""
    pose: Pose
    image: Path
    mask: Path
    overlay: Path | None
    reuse: bool
    """The mask exists and is up to date: only read it back for its fractions."""
    record: Path | None = None
    """`--boundary image`: the frame's record (`autolabel.stages.boundary`)."""


def frame_mask(
    projector: Projector,
    T_base_camera: Rigid,
    fmap: FieldMap,
    pose: Pose,
    params: dict[str, Any],
    ground: Ground | None = None,
) -> Mask:
    """Return one frame's (H, W) uint8 mask: a pure function of its pose.

    `ground`, when given, is `ground_for(fmap, pose, params)` computed already.
    """
    ground = ground or ground_for(fmap, pose, params)
    T = ground.T_ground_base @ T_base_camera
    canopy = frame_canopy(fmap, pose, ground, params)
    mask = projector.label(T, ground.labeller, terrain=ground.terrain, canopy=canopy)
    if params.get("ignore_band"):
        band = Band(**params["ignore_band"])
        mask = apply_band(mask, band, projector, T, ground.labeller, ground.terrain, canopy)
    if params.get("far_field") == "ignore":
        local = ground if params["geometry"] == "local" else None
        local = local or ground_for(fmap, pose, {**params, "geometry": "local"})
        assert isinstance(local.labeller, StraightRows)
        far = corridor(local.labeller)
        mask = mark_far_field(mask, projector, local.T_ground_base @ T_base_camera, far)
    return mask


_WORKER: dict[str, Any] = {}


def init_worker(
    root: Path,
    camera: CameraModel,
    T_base_camera: Rigid,
    fmap: FieldMap,
    params: dict[str, Any],
    drive: NDArray[np.float64] | None = None,
) -> None:
    """Set a worker up for `project_frame`: the cached projector, the field map, the params.

    `drive`: the drive's appearance model for `--boundary image` (`drive_counts`).
    """
    cv2.setNumThreads(1)
    projector = cached_projector(root, camera, T_base_camera.rotation)
    _WORKER.update(projector=projector, mount=T_base_camera, field=fmap, params=params)
    if params.get("boundary"):
        _WORKER["redrawer"] = Redrawer.of(camera, Boundary(**params["boundary"]), drive)


Done = tuple[int, tuple[float, float, float], dict[str, Any] | None]
"""A frame's row, its mask's label fractions and its boundary record (`--boundary image`)."""


def project_frame(
    task: Task, ground: Ground | None = None, image: Callable[[], NDArray[Any]] | None = None
) -> Done:
    """Write one frame's mask (and overlay) in a worker set up by `init_worker`.

    Args:
        task: The frame.
        ground: Its ground (`ground_for` with the stage's parameters), if already known.
        image: Returns the frame's decoded image, if another step decodes it too.

    Returns:
        The frame's row, its mask's label fractions and its boundary record.
    """
    if task.reuse:
        record = read_record(task.record) if task.record is not None else None
        return task.row, label_fractions(read_png(task.mask)), record
    w = _WORKER
    fmap, params = w["field"], w["params"]
    ground = ground or ground_for(fmap, task.pose, params)
    mask = frame_mask(w["projector"], w["mount"], fmap, task.pose, params, ground)
    picture = decode_once(image or (lambda: read_png(task.image)))
    record = None
    if task.record is not None:
        T = ground.T_ground_base @ w["mount"]
        widths = (fmap.crop_width, fmap.lane_spacing - fmap.crop_width)
        key = task.mask.stem
        mask, record = w["redrawer"].redraw(
            mask, picture(), T, ground.T_ground_base, ground.labeller, widths, key
        )
        write_record(task.record, record)
    write_png(task.mask, mask)
    if task.overlay is not None:
        over = outline(to_bgr8(picture()), mask)
        _, jpg = cv2.imencode(".jpg", over, [cv2.IMWRITE_JPEG_QUALITY, 90])
        write_bytes(task.overlay, jpg.tobytes())
    return task.row, label_fractions(mask), record


def project_dataset(
    dataset: str | Path,
    scene: SceneOptions | None = None,
    *,
    overlay: bool = False,
    jobs: int = 1,
    advance: Callable[[int], None] | None = None,
    overwrite: bool = False,
    refine: DriveRefine | Literal[False] | None = None,
    ignore_band: Band | Literal[False] | None = None,
    boundary: Boundary | None = None,
    far_field: str | None = None,
) -> ProjectResult:
    """Write the mask of every posed frame of a dataset and widen its frames.parquet.

    Args:
        dataset: The dataset folder (from `autolabel extract`).
        scene: The field map, geometry, look-ahead, attitude, ground and canopy height
            (`stages.scene`; docs/project.md); what it leaves None: as the stage last ran,
            else the field map of the fieldmap stage, `map` geometry for a surveyed map and
            `local` for one from the robot's track, the rig's extent (else 5 m) and canopy
            height (else 0), no attitude, the `plane` ground. Each frame's ground goes into
            frames.parquet (`ground`, `ground_note`: why it fell back).
        overlay: Also write colour overlays to `overlays/<recording>/<frame_id>.jpg`.
        jobs: Worker processes.
        advance: Progress callback, one unit per frame.
        overwrite: Redo every mask even when the stage ran with other parameters.
        refine: Fit each pose's lateral offset and heading to its image first (docs/refine.md);
            masks are made from the refined poses, both poses go into frames.parquet. None:
            as the stage last ran (else no refinement); False: none.
        ignore_band: Mark pixels near a crop/lane boundary 255 (docs/refine.md). None: as
            the stage last ran (else none); False: none.
        boundary: How crop/lane boundaries are drawn: the projected strips or, with mode
            `image`, redrawn from each frame's image (docs/project.md). None: as the stage
            last ran, else strips.
        far_field: `ignore` marks the rows' corridor beyond the extent 255; `background`
            (the paper's) leaves it 0. None: as the stage last ran, else background.

    Options left None take the values the stage last ran with, so a plain re-run resumes;
    a value that differs from the recorded one needs `overwrite`.

    Returns:
        The counts, also recorded in dataset.json.

    Raises:
        ProjectError: for a missing field map, bad parameters, a camera model whose size is
            not the frames', or parameters that differ from the recorded run's.
    """
    plan = plan_project(
        dataset,
        scene,
        overlay=overlay,
        jobs=jobs,
        advance=advance,
        overwrite=overwrite,
        refine=refine,
        ignore_band=ignore_band,
        boundary=boundary,
        far_field=far_field,
    )
    if isinstance(plan, ProjectResult):
        return plan
    step = advance or (lambda n: None)
    fractions = np.full((plan.table.num_rows, 3), np.nan)
    records: list[dict[str, Any] | None] = [None] * plan.table.num_rows
    prepare = functools.partial(plan.prepare, jobs)
    for index, fr, record in run_tasks(
        plan.tasks, _run, init_worker, plan.initargs, jobs, plan.ds.root, prepare
    ):
        fractions[index] = fr
        records[index] = record
        step(1)
    return plan.finish(fractions, records)


def _run(task: Task) -> Done:
    return project_frame(task)


@dataclass
class ProjectPlan:
    """The project stage's work, planned: its tasks, and what it writes when they are done."""

    ds: Dataset
    table: pa.Table
    """frames.parquet as the stage found it."""
    params: dict[str, Any]
    inputs: dict[str, Any]
    tasks: list[Task]
    columns: dict[str, Any]
    """The columns the stage adds to frames.parquet but the label fractions."""
    posed: NDArray[np.bool_]
    refined: dict[str, Any]
    initargs: tuple[Any, ...]
    """`init_worker`'s arguments."""
    fallbacks: int = 0
    """Frames whose ground fell back to the plane."""

    def prepare(self, jobs: int) -> None:
        """Build the camera tables once, here, for every worker (when there are workers)."""
        if spreads(jobs, sum(not t.reuse for t in self.tasks)):
            root, camera, mount = self.initargs[:3]
            cached_projector(root, camera, mount.rotation)

    def planned_table(self) -> pa.Table:
        """Return frames.parquet as the stage leaves it, but without the label fractions."""
        return replace_columns(self.table, self.columns)

    def finish(
        self, fractions: NDArray[np.float64], records: list[dict[str, Any] | None] | None = None
    ) -> ProjectResult:
        """Write frames.parquet with the (N, 3) label fractions; mark the stage complete.

        `records`: the frames' boundary records (`--boundary image`), by row.
        """
        columns = dict(self.columns)
        for k, name in enumerate(FRACTION_COLUMNS):
            columns[name] = pa.array(fractions[:, k], pa.float64(), mask=~self.posed)
        if self.params.get("boundary"):
            columns |= record_columns(records or [None] * self.table.num_rows)
        self.ds.write(FRAMES, replace_columns(self.table, columns))
        result = ProjectResult(
            frames=self.table.num_rows,
            projected=sum(not t.reuse for t in self.tasks),
            reused=sum(t.reuse for t in self.tasks),
            skipped_no_pose=int((~self.posed).sum()),
            **refine_counts(self.refined),
            ground_fallback=self.fallbacks,
            **boundary_counts(records or []),
        )
        entry = {
            "params": self.params,
            "complete": True,
            "counts": asdict(result),
            "inputs": self.inputs,
        }
        self.ds.set_stage(STAGE, entry)
        return result


def plan_project(
    dataset: str | Path,
    scene: SceneOptions | None = None,
    *,
    overlay: bool = False,
    jobs: int = 1,
    advance: Callable[[int], None] | None = None,
    overwrite: bool = False,
    refine: DriveRefine | Literal[False] | None = None,
    ignore_band: Band | Literal[False] | None = None,
    boundary: Boundary | None = None,
    far_field: str | None = None,
) -> ProjectPlan | ProjectResult:
    """Check `project_dataset`'s parameters and list its tasks (its arguments, its errors).

    Returns the recorded result of a stage complete with these parameters (nothing to do),
    else the plan: the stage is then marked incomplete, its temporaries swept, the poses
    refined (with `refine`) and frames without a pose counted on `advance`.
    """
    ds = Dataset(dataset)
    manifest = ds.manifest()
    step = advance or (lambda n: None)
    last = ds.last_params(STAGE)  # also after an upstream --overwrite cleared the stage
    # The field map: the fieldmap stage's, else the one this stage last used.
    follows = followed(ds, project=False)
    world = Scene.resolve(ds, scene, follows=follows, own=last, error=ProjectError)
    if refine is None and last.get("refine"):
        refine = DriveRefine(**last["refine"])
    if ignore_band is None and last.get("ignore_band"):
        ignore_band = Band(**last["ignore_band"])
    refine, ignore_band = refine or None, ignore_band or None
    if boundary is None:
        boundary = Boundary(**last["boundary"]) if last.get("boundary") else Boundary()
    far_field = check_far_field(far_field) or last.get("far_field") or "background"
    if boundary.image and ignore_band is not None:
        raise ProjectError(
            "--ignore-band marks the strips' boundaries; with --boundary image give "
            "--boundary-uncertain ignore instead (or --ignore-band none)"
        )
    camera, mount = world.camera, world.mount
    field, window = world.field, world.window
    assert field is not None  # resolved with need_field
    params = world.params()
    if refine is not None:
        params["refine"] = refine.to_dict()
    if ignore_band is not None:
        params["ignore_band"] = ignore_band.to_dict()
    if boundary.image:
        params["boundary"] = boundary.to_dict()
    if far_field != "background":
        params["far_field"] = far_field
    params, redo = ds.check_params(STAGE, params, overwrite, ProjectError)
    inputs = field_inputs(manifest, field, str(ds.manifest_path))
    finished = completed_counts(ds, STAGE, params, redo, inputs, lambda: mask_outputs(ds, overlay))
    if finished is not None:
        step(int(finished["frames"]))
        reused = int(finished["projected"]) + int(finished["reused"])
        n, skipped = int(finished["frames"]), int(finished["skipped_no_pose"])
        fell = int(finished.get("ground_fallback", 0))
        return ProjectResult(n, 0, reused, skipped, ground_fallback=fell)
    fmap = world.fmap
    table = ds.read(FRAMES)
    poses = FramePoses.of(table)
    check_track(fmap, poses.x, poses.y, f"the track of {ds.root}")
    check_sizes(table, camera, ProjectError)
    unknown = sorted({row for row, _ in world.canopy_rows} - set(fmap.row_ids))
    if unknown:
        raise ProjectError(
            f"canopy heights per row: row {unknown[0]} is not a row of {world.field} (its rows: "
            f"{min(fmap.row_ids)}..{max(fmap.row_ids)}); fix --canopy-heights or [field] "
            "canopy_heights"
        )
    grounds = world.grounds(table, poses)
    ds.set_stage(STAGE, {"params": params, "complete": False})
    for folder in ("masks", "overlays", "cache"):  # the camera tables' cache too
        remove_temporaries(ds.path(folder))
    x, y, yaw, roll, pitch = poses.x, poses.y, poses.yaw, poses.roll, poses.pitch
    posed = poses.posed
    recordings = table.column("recording").to_pylist()
    frame_ids = table.column("frame_id").to_pylist()
    images = table.column("image_path").to_pylist()
    refined: dict[str, Any] = {}
    if refine is not None:
        shared = (mount, params, refine)
        x, y, yaw, refined = refine_drive(ds, table, fmap, window, shared, jobs, grounds.terrains)
        roll, pitch = refined_attitude(refined, roll, pitch)
    tasks: list[Task] = []
    mask_paths: list[str | None] = [None] * table.num_rows
    for i in np.flatnonzero(posed):
        rel = f"masks/{recordings[i]}/{frame_ids[i]}.png"
        mask_paths[i] = rel
        over = ds.path(f"overlays/{recordings[i]}/{frame_ids[i]}.jpg") if overlay else None
        record = None
        if boundary.image:
            record = ds.path(f"cache/boundary/{recordings[i]}/{frame_ids[i]}.json")
        reuse = not redo and ds.path(rel).is_file() and (over is None or over.is_file())
        reuse = reuse and (record is None or read_record(record) is not None)
        pose = Pose(
            float(x[i]),
            float(y[i]),
            float(yaw[i]),
            float(roll[i]),
            float(pitch[i]),
            grounds.terrains[i],
        )
        tasks.append(Task(int(i), pose, ds.path(images[i]), ds.path(rel), over, reuse, record))
    step(int((~posed).sum()))
    columns: dict[str, Any] = row_pose_columns(table, fmap, window)[0] | refined
    columns["mask_path"] = pa.array(mask_paths, pa.string())
    if world.ground != "plane":
        columns |= grounds.columns()
    drive = None
    if boundary.image and any(not t.reuse for t in tasks):
        widths = (fmap.crop_width, fmap.lane_spacing - fmap.crop_width)
        drive = drive_counts(
            [(t.image, t.pose) for t in tasks],
            world.ground_for,
            camera,
            mount,
            boundary,
            widths,
        )
    initargs = (ds.root, camera, mount, fmap, params, drive)
    return ProjectPlan(
        ds, table, params, inputs, tasks, columns, posed, refined, initargs, grounds.fallbacks
    )


def project_image(
    image: str | Path,
    camera: str | Path,
    output: str | Path,
    *,
    camera_xyz: Sequence[float],
    camera_rpy: Sequence[float],
    lateral_offset: float = 0.0,
    yaw: float = 0.0,
    lane_spacing: float = 1.25,
    crop_width: float | None = None,
    rows_each_side: int = 1,
    extent: float = 5.0,
    overlay: str | Path | None = None,
    refine: Cue | None = None,
    refine_box: SearchBox | None = None,
    ignore_band: Band | None = None,
    boundary: Boundary | None = None,
    far_field: str | None = None,
) -> tuple[float, float, float]:
    """Label one image from a calibrated camera at a known pose over straight rows.

    The row frame has its origin on the centreline, x along the row, y left, z up; the robot
    base stands at y = `lateral_offset` (m) with heading `yaw` (rad, positive left) relative
    to the row. `camera_xyz` (m) and `camera_rpy` (rad, REP 103, positive pitch down) place
    the camera in the base frame. The labelled rows run from the base to `extent` m ahead.
    With `refine`, the lateral offset and yaw that best fit the image's evidence within
    `refine_box` label it, and `MASK.json` beside the mask records the given and refined pose.
    With `boundary` mode `image` the crop/lane edges are redrawn from the image, recorded in
    `MASK.json` under "boundary"; `far_field` `ignore` marks the corridor beyond the extent.

    Returns:
        The background, crop and lane fractions of the mask written to `output`.
    """
    width = DEFAULT_CROP_FRACTION * lane_spacing if crop_width is None else crop_width
    if not 0 < width < lane_spacing:
        raise ProjectError(
            f"crop width {width:g} m must be > 0 and less than the lane spacing "
            f"{lane_spacing:g} m (give --crop-width and --lane-spacing)"
        )
    if not extent > 0:
        raise ProjectError(f"extent {extent} m: the look-ahead must be > 0 m (give --extent)")
    if rows_each_side < 0:
        raise ProjectError(f"rows each side {rows_each_side}: give 0 or more")
    if not camera_xyz[2] > 0:
        raise ProjectError(
            f"camera height {camera_xyz[2]} m: the camera must be above the ground "
            "(give a positive z in --camera-xyz)"
        )
    model = load_camera(camera)
    picture = cv2.imread(str(image), cv2.IMREAD_UNCHANGED)
    if picture is None:
        raise ProjectError(f"{image}: not an image OpenCV can read (give a PNG or JPEG file)")
    h, w = picture.shape[:2]
    if (w, h) != (model.width, model.height):
        raise ProjectError(
            f"{image} is {w}x{h} px but the camera model {camera} is "
            f"{model.width}x{model.height}; give the calibration of this camera"
        )
    rows = StraightRows(lane_spacing, width, rows_each_side, extent)
    mount = camera_mount(camera_xyz, camera_rpy)
    if refine is not None:
        lateral_offset, yaw = refine_one_image(
            picture, image, model, mount, rows, refine, refine_box, output, (lateral_offset, yaw)
        )
    T = planar_pose(0.0, lateral_offset, yaw) @ mount
    mask = label_image(model, T, rows)
    boundary = boundary or Boundary()
    if boundary.image and ignore_band is not None:
        raise ProjectError(
            "--ignore-band marks the strips' boundaries; with --boundary image give "
            "--boundary-uncertain ignore instead"
        )
    if ignore_band is not None:
        mask = apply_band(mask, ignore_band, Projector(model, T), T, rows)
    if check_far_field(far_field) == "ignore":
        mask = mark_far_field(mask, Projector(model, T), T, corridor(rows))
    if boundary.image:
        redrawer = Redrawer.of(model, boundary)
        ground_base = planar_pose(0.0, lateral_offset, yaw)
        widths = (rows.crop_width, rows.lane_spacing - rows.crop_width)
        mask, record = redrawer.redraw(
            mask, picture, T, ground_base, rows, widths, Path(image).stem
        )
        add_record(Path(output).with_suffix(".json"), record, fresh=refine is None)
    write_png(output, mask)
    if overlay is not None:
        write_png(overlay, outline(to_bgr8(picture), mask))
    return label_fractions(mask)
