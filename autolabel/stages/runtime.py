"""What every stage shares: the worker pool and its Ctrl-C handling, and per-dataset helpers.

`run_tasks` runs one pure function per frame in worker processes (or in-process), with
Ctrl-C held back from the workers so that the parent stops them all; the helpers read a
dataset's camera, field map and poses the same way for every stage. Stages import this
module, never each other.

Long because the pool's start-up (workers started while the parent prepares their tables,
each set up on its first task), its Ctrl-C handling and the per-dataset readers every stage
shares belong in the one module the stages may all import.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import multiprocessing
import os
import pickle
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa

from autolabel import png
from autolabel.camera.base import CameraModel
from autolabel.camera.formats import load_camera
from autolabel.dataset import (
    FRAMES,
    Dataset,
    FramePoses,
    float_column,
    replace_columns,
    sha256_of,
)
from autolabel.errors import AutolabelError, ExecutorError, ProjectError
from autolabel.field.fieldmap import DEFAULT_WINDOW, FieldMap
from autolabel.field.geometry import Geometry
from autolabel.field.ground import Ground, placed
from autolabel.field.io import is_field_geojson, load_field
from autolabel.field.rowpose import RowPose
from autolabel.field.terrain import Terrain
from autolabel.geo import LocalFrame
from autolabel.rig import parse_field
from autolabel.stages.executors import Guarded, run_on_dask
from autolabel.stages.executors import current as current_executor
from autolabel.transform import Rigid, camera_mount


class Pose(NamedTuple):
    """A frame's base pose in the dataset's local frame: metres and radians (ENU yaw)."""

    x: float
    y: float
    yaw: float
    roll: float = 0.0
    pitch: float = 0.0
    terrain: Terrain | None = None
    """The ground ahead (local axes, origin at the base: `stages.grounds`); None: the plane."""


def dataset_camera(ds: Dataset) -> tuple[CameraModel, Rigid, dict[str, Any]]:
    """Return a dataset's camera model, `T_base_camera` and manifest camera entry."""
    entry: dict[str, Any] = ds.manifest().get("camera") or {}
    try:
        intrinsics = ds.path(entry["intrinsics"])
        xyz = [float(a) for a in entry["xyz"]]
        rpy = [math.radians(float(a)) for a in entry["rpy_deg"]]
    except (KeyError, TypeError, ValueError) as err:
        raise ProjectError(
            f"{ds.manifest_path}: no usable 'camera' entry (intrinsics, xyz, rpy_deg); "
            "re-run 'autolabel extract' with a rig file whose [camera] places the camera"
        ) from err
    if not xyz[2] > 0:
        raise ProjectError(
            f"{ds.manifest_path}: camera z {xyz[2]} m: the camera must be above the ground; "
            "fix [camera].xyz in the rig and re-run 'autolabel extract'"
        )
    camera = load_camera(intrinsics)
    if entry.get("max_incidence_deg") is not None:
        # The rig's image circle narrows the valid region the calibration itself allows.
        limit = math.radians(float(entry["max_incidence_deg"]))
        camera = dataclasses.replace(camera, max_incidence=limit)
    return camera, camera_mount(xyz, rpy), entry


def input_hashes(ds: Dataset, field: Path | None, camera: dict[str, Any]) -> dict[str, Any]:
    """Return the SHA-256 of the field map and the calibration a labelling stage reads.

    Part of its parameters, so a map or calibration changed in place (another `fieldmap`
    run, an edited file) makes the stage refuse or redo instead of keeping stale labels.
    """
    intrinsics = ds.path(camera["intrinsics"]) if camera.get("intrinsics") else None
    return {
        "field_sha256": sha256_of(field) if field is not None and field.is_file() else None,
        "camera_sha256": sha256_of(intrinsics) if intrinsics and intrinsics.is_file() else None,
    }


def default_geometry(ds: Dataset, field_given: bool) -> str:
    """Return the labelling stages' default geometry: `map` for a surveyed field, else `local`.

    A field map from a survey (or a field GeoJSON given to the stage) has the rows' real,
    possibly curved shape, which `map` labels exactly (IoU 0.957 against 0.908 for `local`
    on the demo's curved rows); a map made from the robot's own track keeps the paper's
    straight-row model, `local`.
    """
    if field_given:
        return "map"
    source = ds.stage_params("fieldmap").get("survey")
    if source is None:
        return "map"
    p = ds.stored_path(str(source)) or ds.root
    from_track = p.is_dir() or p.suffix == "" or p.resolve() == ds.root.resolve()
    return "local" if from_track else "map"


def ground_for(fmap: FieldMap, pose: Pose, params: dict[str, Any]) -> Ground:
    """Return the ground a frame's camera sees: the field map's, tilted by the attitude."""
    ground = fmap.ground(
        pose.x,
        pose.y,
        pose.yaw,
        geometry=params["geometry"],
        extent=params["extent_m"],
        window=params["window_m"],
    )
    attitude = (pose.roll, pose.pitch) if params["attitude"] else None
    return placed(ground, pose.terrain, pose.yaw, attitude)


def run_tasks(
    tasks: Sequence[Any],
    work: Callable[[Any], Any],
    init: Callable[..., None],
    initargs: tuple[Any, ...],
    jobs: int,
    shared: Path | None = None,
    prepare: Callable[[], None] | None = None,
) -> Iterator[Any]:
    """Yield `work(task)` for every task, in task order, on the current executor.

    `process` (the default) uses `jobs` worker processes (in-process for one job), `serial`
    this process, `dask` Dask workers (see `stages.executors`), which must see `shared`,
    the dataset folder. `prepare` runs here before any task (and any `init`) does: with a
    process pool, while the workers start (spawn, imports), which then set themselves up
    with `init` on their first task, so what it builds for them (the camera tables) and
    their start-up overlap.
    """
    chosen = current_executor()
    if chosen.kind == "dask" and tasks:
        if prepare is not None:
            prepare()
        yield from run_on_dask(tasks, work, init, initargs, jobs, chosen.scheduler, shared)
        return
    if chosen.kind == "serial" or jobs <= 1 or len(tasks) <= 1:
        if prepare is not None:
            prepare()
        init(*initargs)
        yield from map(work, tasks)
        return
    ctx = multiprocessing.get_context("spawn")
    with _start_data(init, initargs) as (initializer, start):
        yield from _on_pool(tasks, work, jobs, ctx, initializer, start, prepare)


def _on_pool(
    tasks: Sequence[Any],
    work: Callable[[Any], Any],
    jobs: int,
    ctx: Any,
    initializer: Callable[..., None],
    start: tuple[Any, ...],
    prepare: Callable[[], None] | None,
) -> Iterator[Any]:
    chunksize = max(1, min(16, len(tasks) // (4 * jobs)))
    before = set(multiprocessing.active_children())
    pool = ProcessPoolExecutor(jobs, mp_context=ctx, initializer=initializer, initargs=start)
    try:
        # Each submit starts a worker while none is idle: these start them all now. Workers
        # started with SIGINT blocked leave Ctrl-C to this process, which stops them below.
        with _sigint_deferred():
            for _ in range(jobs):
                pool.submit(_started)
        if prepare is not None:
            prepare()
        with _sigint_deferred():
            results = pool.map(Guarded(_SetUp(work)), tasks, chunksize=chunksize)
        yield from results
    except BrokenProcessPool:
        _stop(pool, before)
        raise ExecutorError(
            "a worker process died (killed, or out of memory); finished work is kept: "
            "run the command again to resume"
        ) from None
    except BaseException:
        # Ctrl-C, an error or an abandoned generator: drop the queued work and stop every
        # worker this pool started (registered with the pool or not yet), so none outlives
        # this process. Files they finished are complete (written atomically); the stage
        # resumes from those and sweeps away the temporary file of a write cut short.
        _stop(pool, before)
        raise
    pool.shutdown()


def _stop(pool: ProcessPoolExecutor, before: set[Any]) -> None:
    """Drop a pool's queued work and stop every worker it started."""
    processes = set(multiprocessing.active_children()) - before
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=10)
    # The pool's manager thread sees its workers gone and ends: wait for it here. Left to
    # interpreter exit, Python 3.11's concurrent.futures may wake it through the pipe it is
    # closing and print "Exception ignored ... Bad file descriptor" after our last line.
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:
        manager.join(timeout=10)


_PIPE_BYTES = 32 * 1024
"""Start-up data of a worker that spawn may write into its pipe without waiting (of 64 kB)."""


@contextlib.contextmanager
def _start_data(
    init: Callable[..., None], initargs: tuple[Any, ...]
) -> Iterator[tuple[Callable[..., None], tuple[Any, ...]]]:
    """Yield the pool's initializer and its arguments: the set-up itself, or a file of it.

    Workers start from scratch (spawn), so they get this process's PNG level too. spawn
    writes each worker's start-up data into a pipe that the worker reads only once it has
    imported the main module: data larger than the pipe (a camera and a field map, ~200 kB)
    held this process there worker after worker (0.7 s each on bench_e2e), before it could
    prepare the tables. Such data goes to a temporary file, written once and read by each
    worker as it starts, and removed when the pool is done (through the pipe after all when
    no temporary file can be written).
    """
    start = (png.current_level(), init, initargs)
    payload = pickle.dumps(start, protocol=pickle.HIGHEST_PROTOCOL)
    if len(payload) <= _PIPE_BYTES:
        yield _start_worker, start
        return
    try:
        fd, name = tempfile.mkstemp(prefix="autolabel-workers-", suffix=".pickle")
    except OSError:  # no writable temporary folder: the pipe, slower, still works
        yield _start_worker, start
        return
    try:
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(payload)
            written = True
        except OSError:  # a full temporary folder
            written = False
        yield (_start_worker_from, (name,)) if written else (_start_worker, start)
    finally:
        Path(name).unlink(missing_ok=True)


def _start_worker_from(path: str) -> None:
    _start_worker(*pickle.loads(Path(path).read_bytes()))


_PENDING: list[tuple[Callable[..., None], tuple[Any, ...]]] = []
"""A pool worker's set-up, done on its first task (`run_tasks`'s `prepare` is done by then)."""


def _start_worker(level: int, init: Callable[..., None], initargs: tuple[Any, ...]) -> None:
    png.set_level(level)
    _PENDING[:] = [(init, initargs)]


def _started() -> None:
    """Do nothing: a task that makes the pool start a worker."""


@dataclasses.dataclass(frozen=True)
class _SetUp:
    """A task function that sets its worker up first (`init`, once per worker)."""

    work: Callable[[Any], Any]

    def __call__(self, task: Any) -> Any:
        while _PENDING:
            init, initargs = _PENDING.pop()
            init(*initargs)
        return self.work(task)


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold Ctrl-C back until the block ends; processes started in it never see it.

    Processes inherit the blocked signal mask of the thread that starts them. In this process
    SIGINT may still reach another thread (numpy's BLAS threads do not block it), so a Python
    handler records it, and KeyboardInterrupt is raised once the block is over.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    handler = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
        signal.signal(signal.SIGINT, handler)
    if caught:
        raise KeyboardInterrupt


def check_sizes(table: pa.Table, camera: CameraModel, error: type[AutolabelError]) -> None:
    """Check that every frame of a frames table is the camera model's size.

    Raises:
        error: naming the first frame that differs, and how many do.
    """
    w, h = float_column(table, "width"), float_column(table, "height")
    bad = np.flatnonzero((w != camera.width) | (h != camera.height))
    if bad.size:
        i = int(bad[0])
        rec, fid = table.column("recording")[i].as_py(), table.column("frame_id")[i].as_py()
        raise error(
            f"frame {rec}/{fid} is {w[i]:.0f}x{h[i]:.0f} px but the camera model is "
            f"{camera.width}x{camera.height}: give the calibration of this camera at this "
            f"resolution ({bad.size} frames differ)"
        )


def dataset_field(manifest: dict[str, Any], field: str | Path, where: str) -> FieldMap:
    """Load the field map a dataset's later stages label against.

    The map is built in the dataset's local frame. A field GeoJSON brings its own geometry; a
    raw survey takes lane spacing, crop width and rows each side from the rig the dataset was
    extracted with (its copy in dataset.json), else the defaults.
    """
    frame = LocalFrame.from_dict(manifest["local_frame"]) if "local_frame" in manifest else None
    if is_field_geojson(Path(field)):
        return load_field(field, frame)
    rig = manifest.get("rig")
    defaults = parse_field(rig, f"{where} (its copy of the rig)") if rig else None
    return load_field(field, frame, **Geometry().resolved(defaults))


def row_pose_columns(
    table: pa.Table, fieldmap: FieldMap, window: float = DEFAULT_WINDOW
) -> tuple[dict[str, pa.Array], dict[str, int]]:
    """Return the row-relative pose columns of a frames table, and their counts.

    Columns: `row` (int64), `lateral_offset_m`, `heading_error_deg`, `along_row_m` (float64)
    and `on_row` (bool); all null where a frame has no pose. Counts: frames, frames with a
    pose, and frames over a surveyed row.
    """
    n = table.num_rows
    if n:
        poses = FramePoses.of(table)
        pose = fieldmap.row_pose(poses.x, poses.y, poses.yaw, window=window)
    else:
        empty = np.zeros(0)
        pose = RowPose(empty.astype(np.int64), empty, empty, empty, empty, empty.astype(bool))
    missing = pose.row < 0
    columns = {
        "row": pa.array(pose.row, pa.int64(), mask=missing),
        "lateral_offset_m": pa.array(pose.lateral_offset, pa.float64(), mask=missing),
        "heading_error_deg": pa.array(
            np.degrees(pose.heading_error), pa.float64(), mask=~np.isfinite(pose.heading_error)
        ),
        "along_row_m": pa.array(pose.along_row, pa.float64(), mask=missing),
        "on_row": pa.array(pose.on_row, pa.bool_(), mask=missing),
    }
    counts = {"frames": n, "posed": int((~missing).sum()), "on_row": int(pose.on_row.sum())}
    return columns, counts


def add_row_pose(
    root: str | Path, fieldmap: FieldMap, window: float = DEFAULT_WINDOW
) -> dict[str, int]:
    """Add `row_pose_columns` to a dataset's frames.parquet (atomically); return the counts.

    Raises:
        DatasetError: when the dataset or its frames table is missing.
    """
    ds = Dataset(root)
    table = ds.read(FRAMES)
    columns, counts = row_pose_columns(table, fieldmap, window)
    ds.write(FRAMES, replace_columns(table, columns))
    return counts
