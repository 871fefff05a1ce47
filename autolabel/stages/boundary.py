"""The project stage's image-drawn boundaries and far field, frame by frame (docs/project.md).

`--boundary image` redraws each frame's crop/lane edges from its own image
(`autolabel.refine.redraw`); what it did is recorded per frame in
`cache/boundary/<recording>/<frame_id>.json`, written before the mask (a mask that exists
has its record, so a resumed run reads the record back; a frame whose record is gone is
redone). Before the frames, the drive's appearance model is learned from the projected
interiors of `DRIVE_FRAMES` frames spread over the drive (`drive_counts`), for frames with
too little evidence of their own. `--far-field ignore` marks 255 the pixels beyond the
extent inside the labelled rows' corridor (the rows continued straight ahead from the row
under the robot). View masks are cut from these masks (`cut_mask`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.dataset import read_png, write_json
from autolabel.errors import ProjectError
from autolabel.field.ground import IGNORE, Ground, GroundLabeller, Labels, StraightRows
from autolabel.label.draw import to_bgr8
from autolabel.label.project import Mask, Projector
from autolabel.refine import edges
from autolabel.refine.agreement import SampleGrid
from autolabel.refine.boundary import FAR_FIELD, Boundary, frame_band, work_grid
from autolabel.refine.cues import Cue, lab_counts
from autolabel.refine.redraw import interiors, redraw
from autolabel.transform import Rigid

FAR_M = 1000.0
"""How far the corridor of `--far-field ignore` runs, m (to the horizon, in practice)."""
COLUMNS = (
    "boundary_separation",
    "boundary_fallback",
    "boundary_moved_fraction",
    "crop_width_fit_m",
    "boundary_drive_model",
)
"""frames.parquet columns of `--boundary image`."""


def check_far_field(value: str | None) -> str | None:
    """Return `value` checked (None: not given)."""
    if value is not None and value not in FAR_FIELD:
        raise ProjectError(f"--far-field {value!r}: give one of {', '.join(FAR_FIELD)}")
    return value


@dataclass(frozen=True, slots=True)
class Beyond:
    """Straight rows labelled only beyond `start` m ahead: the far field's corridor."""

    rows: StraightRows
    start: float

    def label(self, xy: NDArray[np.float64]) -> Labels:
        """Return the rows' ids of the points beyond `start`, 0 elsewhere."""
        out = self.rows.label(xy)
        with np.errstate(invalid="ignore"):
            out[~(xy[:, 0] > self.start)] = 0
        return out


def corridor(rows: StraightRows) -> Beyond:
    """Return the labeller of `rows`' corridor beyond their extent."""
    far = StraightRows(rows.lane_spacing, rows.crop_width, rows.rows_each_side, FAR_M)
    return Beyond(far, rows.extent)


def mark_far_field(mask: Mask, projector: Projector, T_row_camera: Rigid, far: Beyond) -> Mask:
    """Return `mask` with the background pixels of the corridor beyond the extent set 255.

    `T_row_camera` places the camera in the row frame of `far` (the local geometry's).
    """
    beyond = projector.label(T_row_camera, far)
    out = mask.copy()
    out[(beyond != 0) & (mask == 0)] = IGNORE
    return out


@dataclass(frozen=True, eq=False)
class Redrawer:
    """What a worker needs to redraw boundaries: the options and the camera's working grid."""

    options: Boundary
    grid: SampleGrid
    drive: NDArray[np.float64] | None = None
    """The drive's Lab bin counts (`drive_counts`), for frames with too little evidence."""

    @classmethod
    def of(
        cls, camera: CameraModel, options: Boundary, drive: NDArray[np.float64] | None = None
    ) -> Redrawer:
        """Return the redrawer of a camera (its grid is built here, once per worker)."""
        return cls(options, work_grid(camera), drive)

    def redraw(
        self,
        mask: Mask,
        picture: NDArray[Any],
        T_ground_camera: Rigid,
        T_ground_base: Rigid,
        labeller: GroundLabeller,
        widths: tuple[float, float],
        plant_key: str | None = None,
    ) -> tuple[Mask, dict[str, Any]]:
        """Return the frame's redrawn mask and its record (the frames.parquet columns).

        Args:
            mask: The strips' mask.
            picture: The frame (any of the decoders' layouts; made 8-bit BGR here).
            T_ground_camera: The camera in the ground frame.
            T_ground_base: The base in the ground frame.
            labeller: The frame's ground labeller.
            widths: The map's (crop width, lane width), m.
            plant_key: The plant mask's file stem, for cue `masks:DIR`.
        """
        image = to_bgr8(picture)
        opts = self.options
        band = frame_band(self.grid, T_ground_camera, T_ground_base, labeller, opts.fitted(*widths))
        plant = None
        cue = Cue.parse(opts.cue)
        if cue.masks is not None and plant_key is not None:
            full = cue.mask_image(plant_key, (image.shape[1], image.shape[0]))
            plant = self.grid.coarse_float(full)
        coarse = self.grid.coarse(image)
        result = redraw(mask, coarse, band, opts, widths[0], plant, self.drive)
        record = {
            "boundary_separation": round(float(result.separation), 4),
            "boundary_fallback": bool(result.fallback),
            "boundary_moved_fraction": round(float(result.moved), 5),
            "crop_width_fit_m": result.widths,
            "boundary_drive_model": bool(result.drive_model),
        }
        return result.mask, record


DRIVE_FRAMES = 8
"""Frames, spread evenly over the drive, whose interiors make the drive's appearance model."""


def drive_counts(
    frames: Sequence[tuple[Path, Any]],
    ground_of: Callable[[Any], Ground],
    camera: CameraModel,
    mount: Rigid,
    options: Boundary,
    widths: tuple[float, float],
) -> NDArray[np.float64] | None:
    """Return the drive's Lab bin counts: the projected interiors of `DRIVE_FRAMES` frames.

    Args:
        frames: Every posed frame's image file and pose, in drive order.
        ground_of: The ground of a pose (only the chosen frames' are computed).
        camera: The camera (its working grid).
        mount: T_base_camera.
        options: The boundary options (band).
        widths: The map's (crop width, lane width), m.
    """
    if Cue.parse(options.cue).name != "learned" or not frames:
        return None
    grid = work_grid(camera)
    pick = np.unique(np.linspace(0, len(frames) - 1, min(DRIVE_FRAMES, len(frames))).round())
    total = None
    for k in pick.astype(int):
        path, pose = frames[k]
        ground = ground_of(pose)
        T = ground.T_ground_base @ mount
        band = edges.whole_cores(
            frame_band(grid, T, ground.T_ground_base, ground.labeller, options.fitted(*widths))
        )
        counts = lab_counts(grid.coarse(to_bgr8(read_png(path))), *interiors(band))
        total = counts if total is None else total + counts
    return total


def write_record(path: Path, record: dict[str, Any]) -> None:
    """Write a frame's boundary record."""
    write_json(path, _jsonable(record))


def _jsonable(record: dict[str, Any]) -> dict[str, Any]:
    """Return a boundary record with its NaN widths as None (JSON null)."""
    widths = [[None if math.isnan(v) else v for v in row] for row in record["crop_width_fit_m"]]
    return {**record, "crop_width_fit_m": widths}


def add_record(path: Path, record: dict[str, Any], fresh: bool) -> None:
    """Write one image's boundary record into its `MASK.json`, under "boundary".

    A refinement's record there is kept unless `fresh`.
    """
    data: dict[str, Any] = {}
    if not fresh and path.is_file():
        data = json.loads(path.read_text(encoding="utf-8"))
    write_json(path, {**data, "boundary": _jsonable(record)})


def boundary_summary(path: str | Path) -> str:
    """Return a one-line summary of the boundary record in a `MASK.json`."""
    r = json.loads(Path(path).read_text(encoding="utf-8"))["boundary"]
    what = "kept the strips" if r["boundary_fallback"] else "redrawn by the image"
    rows = ", ".join(
        "/".join("-" if v is None else f"{v:.2f}" for v in row) for row in r["crop_width_fit_m"]
    )
    return (
        f"{what} (separation {r['boundary_separation']:.2f}), "
        f"{r['boundary_moved_fraction']:.1%} of crop and lane moved; crop width per row and "
        f"metre ahead: {rows or '-'} m -> {path}"
    )


def boundary_counts(records: list[dict[str, Any] | None]) -> dict[str, int]:
    """Return the stage's counts of redrawn masks and masks that kept the strips."""
    done = [r for r in records if r is not None]
    fallback = sum(bool(r["boundary_fallback"]) for r in done)
    return {"redrawn": len(done) - fallback, "boundary_fallback": fallback}


def read_record(path: Path) -> dict[str, Any] | None:
    """Return a frame's boundary record, None when it is missing or unreadable."""
    try:
        data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if set(COLUMNS) <= data.keys() else None


def record_columns(records: list[dict[str, Any] | None]) -> dict[str, pa.Array]:
    """Return the frames.parquet columns of the frames' records (null where a frame has none)."""

    def widths(r: dict[str, Any]) -> list[list[float | None]]:
        return [[None if v is None or v != v else float(v) for v in row] for row in r[name]]

    out: dict[str, pa.Array] = {}
    kinds = {"boundary_fallback": pa.bool_(), "boundary_drive_model": pa.bool_()}
    for name in COLUMNS:
        if name != "crop_width_fit_m":
            values = [None if r is None else r[name] for r in records]
            out[name] = pa.array(values, kinds.get(name, pa.float64()))
    name = "crop_width_fit_m"
    out[name] = pa.array(
        [None if r is None else widths(r) for r in records], pa.list_(pa.list_(pa.float64()))
    )
    return out


def decode_once(read: Callable[[], NDArray[Any]]) -> Callable[[], NDArray[Any]]:
    """Return `read`, called at most once (the overlay and the redraw share one decode)."""
    held: list[NDArray[Any]] = []

    def image() -> NDArray[Any]:
        if not held:
            held.append(read())
        return held[0]

    return image


def cut_mask(mask: Mask, maps: NDArray[np.float32], valid: NDArray[np.bool_]) -> Mask:
    """Return a view's mask cut from a frame's mask (nearest pixel; 0 where not `valid`)."""
    view: Mask = cv2.remap(  # type: ignore[assignment]
        mask, maps[..., 0], maps[..., 1], cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT
    )
    return np.where(valid, view, np.uint8(0)).astype(np.uint8)
