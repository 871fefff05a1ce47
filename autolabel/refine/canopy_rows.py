"""A drive's frames in their row frames, for the canopy fit: rays, row ids and the rows' bend.

`drive_canopy` places every calibration frame's camera (the calibrated mount, the measured
attitude when the labels use it) in the row frame at the frame's recorded pose (the field
map's `local` ground: origin on the nearest centreline abeam of the base, x along travel),
puts the frame's terrain there when it has one (the rows then stand on it), names the field
rows beside it (the map's row nearest each row position) and measures the
rows' curvature over the look-ahead from the map's row direction, then fits the canopy
(`refine.canopy_fit`) as a mound (the physical height) and as a box (what the labeller's
`canopy_height_m` draws, `label.canopy`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from autolabel.field.fieldmap import FieldMap
from autolabel.field.terrain import Terrain
from autolabel.refine.agreement import SampleGrid
from autolabel.refine.calibrate import CalibrationFrame
from autolabel.refine.canopy_fit import CanopyFit, CanopyFrame, fit_canopy, row_rays
from autolabel.refine.cues import Cue
from autolabel.transform import Rigid, wrap_angle

BEND_M = 3.0
"""Distance along the row over which its curvature is measured, m."""


def frame_rows(
    fmap: FieldMap, x: float, y: float, yaw: float, extent: float, window: float
) -> tuple[Rigid, tuple[int, ...], float]:
    """Return a base's pose in its row frame, the row ids of rows -n .. n and their curvature.

    A relative row whose position is more than a quarter spacing from a map row gets -1.
    """
    ground = fmap.ground(x, y, yaw, geometry="local", extent=extent, window=window)
    pose = fmap.row_pose([x], [y], [yaw], window=window)
    lat = float(pose.lateral_offset[0])
    d = float(pose.direction[0])
    # The centreline point abeam of the base, then the rows' positions beside and ahead of it.
    cx, cy = x + lat * math.sin(d), y - lat * math.cos(d)
    n, s = fmap.rows_each_side, fmap.lane_spacing
    ks = np.arange(-n, n + 1)
    px, py = cx - ks * s * math.sin(d), cy + ks * s * math.cos(d)
    beside = fmap.row_pose(px, py, np.full(len(ks), d), window=window)
    ok = (beside.row >= 0) & (np.abs(beside.lateral_offset) < 0.25 * s)
    ids = tuple(int(r) if g else -1 for r, g in zip(beside.row, ok, strict=True))
    ahead = fmap.row_pose([cx + BEND_M * math.cos(d)], [cy + BEND_M * math.sin(d)], [d], window)
    bend = float(wrap_angle(float(ahead.direction[0]) - d)) / BEND_M
    if not math.isfinite(bend) or int(ahead.row[0]) != int(pose.row[0]):
        bend = 0.0
    return ground.T_ground_base, ids, bend


RowFrame = tuple[Rigid, tuple[int, ...], float]
"""A base's pose in its row frame, the row ids of rows -n .. n and their bend (`frame_rows`)."""


def drive_rows(
    fmap: FieldMap, bases: Sequence[tuple[float, float, float]], extent: float, window: float
) -> list[RowFrame]:
    """Return `frame_rows` of bases (x, y, yaw)."""
    return [frame_rows(fmap, x, y, yaw, extent, window) for x, y, yaw in bases]


def row_terrain(
    terrain: Terrain | None, T_ground_level: Rigid, T_row_base: Rigid
) -> Terrain | None:
    """Return a frame's terrain (in the labeller's ground frame) in its row frame.

    Both frames are level with z = 0 at the base's ground point: the surface keeps its
    heights, its origin and heading move as the base does from one frame to the other.
    """
    if terrain is None:
        return None
    T_row_ground = T_row_base @ T_ground_level.inverse()
    o = T_row_ground.apply([terrain.origin[0], terrain.origin[1], 0.0])
    turn = _heading(T_row_base) - _heading(T_ground_level)
    return replace(terrain, origin=(float(o[0]), float(o[1])), heading=terrain.heading + turn)


def _heading(T: Rigid) -> float:
    return math.atan2(float(T.rotation[1, 0]), float(T.rotation[0, 0]))


def canopy_frames(
    grid: SampleGrid,
    fmap: FieldMap,
    frames: Sequence[CalibrationFrame],
    rows: Sequence[RowFrame],
    mount: Rigid,
    extent: float,
) -> list[CanopyFrame]:
    """Return calibration frames, their rays at `mount`, as the canopy fit takes them.

    A frame with a terrain (`--ground track` or `survey`) has its rows stand on it.
    """
    items = []
    for f, (T_row_base, ids, bend) in zip(frames, rows, strict=True):
        rays, pixels = row_rays(
            grid,
            T_row_base @ f.tilt @ mount,
            fmap.lane_spacing,
            fmap.rows_each_side,
            extent,
            bend,
            row_terrain(f.terrain, f.T_ground_level, T_row_base),
        )
        items.append(CanopyFrame(f.image, rays, pixels, ids, f.plant_mask))
    return items


def drive_canopy(
    grid: SampleGrid,
    fmap: FieldMap,
    frames: Sequence[CalibrationFrame],
    bases: Sequence[tuple[float, float, float]],
    mount: Rigid,
    cue: Cue,
    *,
    extent: float,
    window: float,
    advance: Callable[[int], None] | None = None,
    rows: Sequence[RowFrame] | None = None,
) -> dict[str, CanopyFit]:
    """Return the canopy fits (`mound`, `box`) of calibration frames at bases (x, y, yaw).

    `rows`: the bases' `drive_rows`, when the caller has them.

    Raises:
        RefineError: when too few frames show the crop and lane apart.
    """
    rows = rows if rows is not None else drive_rows(fmap, bases, extent, window)
    items = canopy_frames(grid, fmap, frames, rows, mount, extent)
    step = advance or (lambda n: None)
    half = lambda n: step(n // 2)  # noqa: E731
    return {
        shape: fit_canopy(grid, items, cue, fmap.crop_width, shape=shape, advance=half)
        for shape in ("mound", "box")
    }
