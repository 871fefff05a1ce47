"""Ground labellers: label ids of points on the ground plane, whole arrays at a time.

A labeller works in a *ground frame* whose z = 0 plane is the (flat) ground. The projection
stage intersects camera rays with that plane and asks the labeller for the ids of the hits.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from autolabel.field.terrain import Terrain
from autolabel.field.terrain_fit import base_tilt
from autolabel.transform import Rigid

BACKGROUND, CROP, LANE = 0, 1, 2
LABELS = {BACKGROUND: "background", CROP: "crop", LANE: "lane"}
IGNORE = 255
"""The id segmentation trainers skip (pixels whose label is uncertain); not a class."""

Labels = NDArray[np.uint8]


class GroundLabeller(Protocol):
    """Anything that labels ground points given in its own ground frame."""

    def label(self, xy: NDArray[np.float64]) -> Labels:
        """Return uint8 ids (N,) of ground points (N, 2); NaN points are background."""
        ...


@dataclass(frozen=True, slots=True)
class StraightRows:
    """The paper's local model: straight parallel crop rows and lanes in the row frame.

    The row frame has its origin on the centreline of the row under the robot, x along the
    row in the direction of travel, y left. Crop rows are centred at y = k * lane_spacing for
    |k| <= rows_each_side, each `crop_width` wide; lanes fill the gaps between neighbouring
    crop rows. Everything runs from x = 0 (under the robot base) to x = extent.
    """

    lane_spacing: float
    crop_width: float
    rows_each_side: int = 1
    extent: float = 5.0

    def __post_init__(self) -> None:
        if not 0 < self.crop_width < self.lane_spacing:
            raise ValueError(
                f"crop width {self.crop_width} m must be > 0 and less than the lane spacing "
                f"{self.lane_spacing} m"
            )
        if self.extent <= 0:
            raise ValueError(f"extent must be > 0 m, got {self.extent}")
        if self.rows_each_side < 0:
            raise ValueError(f"rows_each_side must be >= 0, got {self.rows_each_side}")

    def label(self, xy: NDArray[np.float64]) -> Labels:
        """Return uint8 ids (N,) of row-frame ground points (N, 2)."""
        x, y = np.array(xy[:, 0], dtype=np.float64), np.array(xy[:, 1], dtype=np.float64)
        bools = [np.empty(len(x), dtype=np.bool_) for _ in range(5)]
        return label_rows(self, x, y, np.empty_like(x), bools)


@dataclass(frozen=True, slots=True)
class Shifted:
    """A labeller asked about points moved by (dx, dy) in its ground frame (the ignore band's).

    A standing canopy over it is the labeller's seen from a camera moved by (dx, dy) over the
    same ground (`autolabel.label.canopy`).
    """

    labeller: GroundLabeller
    dx: float
    dy: float

    def label(self, xy: NDArray[np.float64]) -> Labels:
        """Return the labels of the shifted points."""
        return self.labeller.label(xy + np.array([self.dx, self.dy]))


def label_rows(
    rows: StraightRows,
    x: NDArray[np.floating],
    y: NDArray[np.floating],
    tmp: NDArray[np.floating],
    bools: list[NDArray[np.bool_]],
) -> Labels:
    """`StraightRows.label` of points (x, y), in place over work buffers (x, y are overwritten).

    Crop: |y| within half the crop width of a multiple k * spacing with |k| <= rows_each_side;
    lane: |y| < rows_each_side * spacing and not crop; both only for 0 <= x <= extent. The
    projector calls it on float32 buffers it reuses per frame; any float dtype works.
    """
    n = len(x)
    f = x.dtype.type
    s, half, k = rows.lane_spacing, 0.5 * rows.crop_width, rows.rows_each_side
    inside, lanes, crop, ahead, far = (b[:n] for b in bools)
    with np.errstate(invalid="ignore"):
        np.abs(y, out=y)
        np.less_equal(y, f(k * s + half), out=inside)
        np.less(y, f(k * s), out=lanes)
        y *= f(1.0 / s)
        np.rint(y, out=tmp)
        y -= tmp
        np.abs(y, out=y)
        np.less_equal(y, f(half / s), out=crop)
        np.greater_equal(x, f(0.0), out=ahead)
        np.less_equal(x, f(rows.extent), out=far)
    ahead &= far
    inside &= crop
    inside &= ahead
    np.logical_not(crop, out=crop)
    lanes &= crop
    lanes &= ahead
    labels = lanes.view(np.uint8) * np.uint8(LANE)
    labels |= inside.view(np.uint8) * np.uint8(CROP)
    return labels


@dataclass(frozen=True, slots=True)
class Ground:
    """What a frame's camera sees the ground against: a frame on the ground and its labeller.

    `T_ground_base` places the robot base in the ground frame, whose z = 0 plane is the
    ground; it is planar (x, y, yaw) unless the measured roll and pitch are applied.
    `terrain`, when set, is the ground surface in that frame instead of the plane (z = 0 at
    the base); the labeller labels the (x, y) of each ray's hit on it.
    """

    T_ground_base: Rigid
    labeller: GroundLabeller
    terrain: Terrain | None = None


def planar_pose(x: float, y: float, yaw: float) -> Rigid:
    """Return the ground-frame pose of a base at (x, y) with heading `yaw` (rad), z = 0."""
    return Rigid.from_xyz_rpy([x, y, 0.0], [0.0, 0.0, yaw])


def placed(
    ground: Ground, terrain: Terrain | None, yaw: float, attitude: tuple[float, float] | None
) -> Ground:
    """Return a level ground with a frame's terrain in its frame, the base tilted on it.

    `ground.T_ground_base` places the level base (heading `yaw` in the frame the terrain was
    built in, the dataset's local frame) in a ground frame: the local frame, or the row frame,
    turned and moved to the base's ground point, so the terrain turns and moves with it. The
    tilt is `attitude` (the measured roll, pitch) when given, else the terrain's own slope at
    the base; on the plane without an attitude the base stays level.
    """
    terrain, tilt = tilted(ground.T_ground_base, terrain, yaw, attitude)
    if tilt is None:
        return ground
    return Ground(ground.T_ground_base @ tilt, ground.labeller, terrain)


def tilted(
    T_ground_level: Rigid, terrain: Terrain | None, yaw: float, attitude: tuple[float, float] | None
) -> tuple[Terrain | None, Rigid | None]:
    """Return `placed`'s parts: the terrain in the ground frame and the base's tilt (or None)."""
    heading = math.atan2(T_ground_level.rotation[1, 0], T_ground_level.rotation[0, 0])
    if terrain is not None:
        terrain = dataclasses.replace(
            terrain,
            origin=(float(T_ground_level.translation[0]), float(T_ground_level.translation[1])),
            heading=terrain.heading + heading - yaw,
        )
    if attitude is not None:
        roll, pitch = attitude
    elif terrain is not None:
        roll, pitch = base_tilt(terrain, heading)
    else:
        return None, None
    return terrain, Rigid.from_xyz_rpy([0.0, 0.0, 0.0], [roll, pitch, 0.0])


def level_terrain(terrain: Terrain | None, T_ground_base: Rigid) -> Terrain | None:
    """Return a ground-frame terrain in the planar base frame (origin at the base's foot, x ahead).

    The frame the refinement and the pose fit cast rays in; candidate poses move the hits.
    `T_ground_base` places the base in the terrain's ground frame (its heading is what counts).
    """
    if terrain is None:
        return None
    R = T_ground_base.rotation
    heading = math.atan2(R[1, 0], R[0, 0])
    return dataclasses.replace(terrain, origin=(0.0, 0.0), heading=terrain.heading - heading)
