"""Synthetic field scenes: curved crop rows rendered through any camera, with exact labels.

The scene lives in a local field frame (x east, y north, z up; the ground is z = 0). Its crop
rows are concentric circular arcs (straight lines for an infinite radius), so every row is an
exact offset of the surveyed one, as the field-map stage builds its neighbours. Row
coordinates `(s, lat)` measure arc length along the surveyed row's centreline from its start
and the signed distance from it, positive to the left of the direction of travel.

Rendering casts every pixel's ray (cached per camera) onto the ground and evaluates a
procedural texture at the hits; the true label mask of a frame is computed from the same
exact geometry, independently of the texture. `autolabel.synth.record` turns a drive through
a scene into a real ROS recording.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import CROP, LANE
from autolabel.synth.raycast import terrain_of
from autolabel.synth.world import World
from autolabel.transform import Rigid

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FieldScene:
    """A field of parallel curved crop rows; the middle one is surveyed and driven."""

    lane_spacing: float = 1.25
    """Crop-row centre to the next crop-row centre, metres."""
    crop_width: float = 0.6125
    """Width of a crop row, metres."""
    radius: float = 80.0
    """Curvature radius of the surveyed centreline, metres; > 0 curves left, inf is straight."""
    row_length: float = 30.0
    """Length of the surveyed row, metres; every row spans the same arc of angle."""
    rows: int = 10
    """Rows rendered on each side of the surveyed one (the field beyond is grass)."""
    origin: tuple[float, float] = (0.0, 0.0)
    """Start of the surveyed centreline in the field frame, metres."""
    heading: float = math.radians(35.0)
    """Direction of the surveyed row at its start (ENU yaw, radians)."""
    seed: int = 0
    """Seed of the procedural texture."""
    plant_bgr: tuple[float, float, float] = (40.0, 150.0, 70.0)
    """Mean colour of the plants, BGR (a red-leaved crop: e.g. (60, 40, 150))."""
    world: World = field(default_factory=World)
    """How the field departs from flat strips (`World()`: not at all, the `ideal` scene)."""

    def __post_init__(self) -> None:
        if not 0 < self.crop_width < self.lane_spacing:
            raise ValueError(
                f"crop width {self.crop_width} m must be > 0 and less than the lane spacing "
                f"{self.lane_spacing} m"
            )
        if abs(self.radius) <= (self.rows + 1) * self.lane_spacing:
            raise ValueError(f"radius {self.radius} m is too tight for {self.rows} rows a side")

    @property
    def curvature(self) -> float:
        """Signed curvature (1/m) of the surveyed centreline."""
        return 0.0 if math.isinf(self.radius) else 1.0 / self.radius

    def to_row(self, x: F64, y: F64) -> tuple[F64, F64]:
        """Return row coordinates (s, lat) of field points, arrays of any shape."""
        c, s_ = math.cos(self.heading), math.sin(self.heading)
        dx, dy = x - self.origin[0], y - self.origin[1]
        a, b = c * dx + s_ * dy, -s_ * dx + c * dy  # along and left of the start direction
        if self.curvature == 0.0:
            return a, b
        r = self.radius
        # The centre of curvature is at (0, r) in the start frame; the centreline point of arc
        # length s sits at r * (sin(s/r), 1 - cos(s/r)).
        theta = np.arctan2(a / r, (r - b) / r)
        return r * theta, r - np.sign(r) * np.hypot(a, b - r)

    def to_field(self, s: F64, lat: F64) -> tuple[F64, F64]:
        """Return field (x, y) of row coordinates (s, lat)."""
        s, lat = np.asarray(s, dtype=np.float64), np.asarray(lat, dtype=np.float64)
        k = self.curvature
        if k == 0.0:
            a, b = s, lat
        else:
            th = s * k
            a = np.sin(th) / k - lat * np.sin(th)
            b = (1.0 - np.cos(th)) / k + lat * np.cos(th)
        c, s_ = math.cos(self.heading), math.sin(self.heading)
        return self.origin[0] + c * a - s_ * b, self.origin[1] + s_ * a + c * b

    def direction(self, s: F64) -> F64:
        """Return the ENU yaw (radians) of the rows at arc length `s`."""
        return self.heading + np.asarray(s, dtype=np.float64) * self.curvature

    def labels(
        self, s: F64, lat: F64, rows_each_side: int, keep: NDArray[np.bool_] | None = None
    ) -> NDArray[np.uint8]:
        """Return the true label ids of ground points given in row coordinates.

        The labelled ground is the surveyed row and `rows_each_side` offset rows on each side,
        with the lanes between neighbouring rows (the field-map stage's semantics), between
        the surveyed row's flat ends, and where `keep` (a look-ahead clip) is True.
        """
        half, sp = 0.5 * self.crop_width, self.lane_spacing
        with np.errstate(invalid="ignore"):
            inside = (s >= 0.0) & (s <= self.row_length)
            if keep is not None:
                inside &= keep
            k = np.rint(lat / sp)
            crop = inside & (np.abs(lat - k * sp) <= half) & (np.abs(k) <= rows_each_side)
            lane = inside & ~crop & (np.abs(lat) < rows_each_side * sp)
        out = np.zeros(np.shape(s), dtype=np.uint8)
        out[lane] = LANE
        out[crop] = CROP
        return out


class Poses(NamedTuple):
    """Robot base poses at a series of times; arrays of one length, SI units and radians."""

    t: F64
    """Seconds since the start of the drive."""
    x: F64
    y: F64
    z: F64
    roll: F64
    pitch: F64
    yaw: F64
    """ENU yaw of the base, radians."""
    along: F64
    """Arc length of the base along the surveyed centreline, metres."""
    lateral: F64
    """Base offset from the centreline, metres, positive left."""
    heading_error: F64
    """Base yaw minus the row direction, radians, positive left."""

    def rigid(self, i: int) -> Rigid:
        """Return `T_field_base` of sample `i`."""
        return Rigid.from_xyz_rpy(
            [self.x[i], self.y[i], self.z[i]], [self.roll[i], self.pitch[i], self.yaw[i]]
        )


@dataclass(frozen=True, slots=True)
class Slalom:
    """A drive along the surveyed row, weaving sinusoidally about its centreline."""

    speed: float = 0.5
    """Speed along the row, m/s."""
    start: float = 1.0
    """Arc length at t = 0, metres."""
    amplitude: float = 0.12
    """Lateral amplitude of the slalom, metres."""
    wavelength: float = 6.0
    """Along-row length of one slalom period, metres."""
    roll_amplitude: float = math.radians(1.5)
    pitch_amplitude: float = math.radians(1.0)

    def poses(self, scene: FieldScene, t: F64) -> Poses:
        """Return the exact base poses at times `t` (seconds)."""
        t = np.asarray(t, dtype=np.float64)
        s = self.start + self.speed * t
        w = 2 * np.pi / self.wavelength
        lat = self.amplitude * np.sin(w * s)
        dlat = self.amplitude * w * np.cos(w * s)
        # The path P(s) = C(s) + lat(s) N(s) has tangent T (1 - k lat) + lat' N.
        heading_error = np.arctan2(dlat, 1.0 - scene.curvature * lat)
        x, y = scene.to_field(s, lat)
        yaw = scene.direction(s) + heading_error
        roll = self.roll_amplitude * np.sin(2 * np.pi * t / 7.0)
        pitch = self.pitch_amplitude * np.sin(2 * np.pi * t / 5.3 + 1.0)
        z = np.zeros_like(t)
        if not (scene.world.flat and scene.world.rut_depth_m == 0):
            z, on_roll, on_pitch = rest_on(scene, x, y, yaw)
            roll, pitch = roll + on_roll, pitch + on_pitch
        return Poses(t, x, y, z, roll, pitch, yaw, s, lat, heading_error)


def rest_on(scene: FieldScene, x: F64, y: F64, yaw: F64) -> tuple[F64, F64, F64]:
    """Return the height, roll and pitch of a base at (x, y, yaw) resting on its four wheels.

    The wheels stand `track_m` apart across and `wheelbase_m` along the base, each on the
    ground less its wheel track's depth; the base's origin is on the plane of its wheels,
    under its centre (REP 103: positive roll lifts the left side, positive pitch the tail).
    """
    terrain = terrain_of(scene)
    w = scene.world
    c, s_ = np.cos(yaw), np.sin(yaw)
    heights = {}
    for fx in (0.5, -0.5):
        for fy in (0.5, -0.5):
            ax, ay = fx * w.wheelbase_m, fy * w.track_m
            s, lat = scene.to_row(x + c * ax - s_ * ay, y + s_ * ax + c * ay)
            left, right = terrain.rut_depths(s)
            heights[fx, fy] = terrain.height(s, lat) - (left if fy > 0 else right)
    front = 0.5 * (heights[0.5, 0.5] + heights[0.5, -0.5])
    rear = 0.5 * (heights[-0.5, 0.5] + heights[-0.5, -0.5])
    left_side = 0.5 * (heights[0.5, 0.5] + heights[-0.5, 0.5])
    right_side = 0.5 * (heights[0.5, -0.5] + heights[-0.5, -0.5])
    pitch = -np.arctan2(front - rear, w.wheelbase_m)
    roll = np.arctan2(left_side - right_side, w.track_m)
    return 0.5 * (front + rear), roll, pitch
