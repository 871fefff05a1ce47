"""Virtual pinhole views of a fisheye frame: image by remapping, mask by exact projection.

A view is an ideal pinhole (`PinholeCamera.from_fov`) at the fisheye's optical centre, turned
by yaw, pitch and roll (REP 103, positive pitch down) relative to the robot base, or to the
fisheye itself. Its image samples the fisheye frame bilinearly (`cv2.remap`); its mask is
computed from its own rays by `autolabel.label.project`, never by resampling class ids.

The map of a view (the fisheye pixel each view pixel sees) is the fisheye's `ray_to_pixel` of
the view's rays. `ray_to_pixel` of a real lens model costs ~40 ns a ray, so by default each
fisheye gets one dense table of `ray_to_pixel` over the stereographic plane of its optical
frame (`StereoTable`), and a view's map is that table sampled with `cv2.remap`: ~1 px table
cells and OpenCV's 1/32-cell weights keep it within ~0.02 px of the exact map. Table cells
that touch the edge of the image circle are recomputed exactly, so the valid region is exact.
`exact=True` evaluates `ray_to_pixel` for every view pixel instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.camera.pinhole import PinholeCamera
from autolabel.errors import CameraError, ViewError
from autolabel.field.ground import GroundLabeller
from autolabel.field.terrain import Terrain
from autolabel.label.canopy import Layer
from autolabel.label.project import Mask, Projector, RayGrid
from autolabel.transform import BODY_TO_OPTICAL, Rigid, rpy_to_matrix, wrap_angle

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

RELATIVE_TO = ("base", "camera")
_SENTINEL = -1.0e6
"""Map value of table nodes (and view pixels) the fisheye does not image."""
_TOUCHED = -1000.0
"""A sampled table value below this mixed in at least one sentinel node."""
_OUTSIDE = 0.9999 * _SENTINEL
"""A sampled table value below this came from sentinel nodes only."""
_MAX_TABLE = 2048
_TABLE_BLOCK = 1 << 17
"""Table nodes computed at a time."""


@dataclass(frozen=True, slots=True)
class View:
    """One view's orientation: radians, REP 103 (positive yaw left, positive pitch down)."""

    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    relative_to: str = "base"
    """`base`: yaw = pitch = roll = 0 looks straight ahead, level; `camera`: along the
    fisheye's optical axis."""

    def __post_init__(self) -> None:
        if self.relative_to not in RELATIVE_TO:
            raise ViewError(f"relative_to must be 'base' or 'camera', got {self.relative_to!r}")


@lru_cache(maxsize=8)
def view_camera(width: int, height: int, fov: float) -> PinholeCamera:
    """Return the ideal pinhole of a view: `width` x `height` px, horizontal `fov` radians."""
    if width <= 0 or height <= 0:
        raise ViewError(f"view size {width}x{height}: width and height must be > 0")
    if not 0 < fov < math.pi:
        raise ViewError(
            f"view field of view {math.degrees(fov):g} deg: a pinhole view needs 0 < fov < 180"
        )
    try:
        return PinholeCamera.from_fov(width, height, fov)
    except CameraError as err:  # pragma: no cover - the checks above cover its conditions
        raise ViewError(str(err)) from err


class StereoTable:
    """`ray_to_pixel` of a camera tabulated over the stereographic plane of its optical frame.

    Node (i, j) holds the pixel of the ray with stereographic coordinates (p, q) = (x, y) /
    (1 + z) at p = -extent + j * step, q = -extent + i * step; nodes the camera does not
    image hold a sentinel. About one node per pixel where the lens is sharpest.
    """

    def __init__(self, camera: CameraModel, grid: RayGrid | None = None) -> None:
        self.camera = camera
        grid = grid if grid is not None else RayGrid.of(camera)
        valid = grid.valid
        if not valid.any():
            raise ViewError("the camera images no pixel at all; check its calibration")
        # Stereographic (p, q) of every pixel's ray, NaN where it has none, column by column
        # in float64 (a third of the time of the (N, 3) arrays' broadcasts; the same bits).
        r = grid.rays
        d = r[:, 2].astype(np.float64)
        d += 1.0
        pq = [np.divide(r[:, i], d, dtype=np.float64) for i in (0, 1)]
        for a in pq:
            a[~valid] = np.nan
        self.extent = max(float(np.nanmax(np.abs(a))) for a in pq) * 1.02 + 1e-9
        # Stereographic distance between neighbouring pixels: at most one table cell per pixel.
        p_, q_ = (a.reshape(grid.height, grid.width) for a in pq)
        step = np.hypot(np.diff(p_, axis=1), np.diff(q_, axis=1))
        finest = float(np.nanmin(step)) if np.isfinite(step).any() else self.extent
        n = int(min(_MAX_TABLE, max(64, math.ceil(2 * self.extent / finest) + 1)))
        self.size = n
        self.scale = (n - 1) / (2 * self.extent)
        t = np.linspace(-self.extent, self.extent, n)
        self.table: F32 = np.empty((n, n, 2), np.float32)
        # In blocks of rows: the nodes' temporaries stay small (fresh memory is costly).
        rows = max(1, _TABLE_BLOCK // n)
        for top in range(0, n, rows):
            p, q = np.meshgrid(t, t[top : top + rows])
            s2 = p * p + q * q
            d2 = (1 + s2).reshape(-1)
            nodes = np.empty((d2.size, 3))
            for i, a in enumerate((2 * p, 2 * q, 1 - s2)):
                np.divide(a.reshape(-1), d2, out=nodes[:, i])
            uv = camera.ray_to_pixel(nodes)
            uv[~np.isfinite(uv).all(axis=1)] = _SENTINEL
            self.table[top : top + rows] = uv.reshape(-1, n, 2)

    @classmethod
    def from_table(cls, camera: CameraModel, table: F32, extent: float) -> StereoTable:
        """Return the table of `camera` whose `table` array (N, N, 2) and `extent` these are."""
        self = cls.__new__(cls)
        self.camera = camera
        self.table, self.extent, self.size = table, float(extent), int(table.shape[0])
        self.scale = (self.size - 1) / (2 * self.extent)
        return self


class ViewCutter:
    """Cut views of one size and field of view from the frames of one fisheye on one mount.

    Args:
        fisheye: The frames' camera model.
        T_base_camera: The fisheye's optical frame in the robot base frame.
        width: View width, px.
        height: View height, px.
        fov: Horizontal field of view of the views, radians, in (0, pi).
        exact: Evaluate `fisheye.ray_to_pixel` for every view pixel instead of the table.
        table: A prepared `StereoTable` of `fisheye` to share between cutters.
    """

    def __init__(
        self,
        fisheye: CameraModel,
        T_base_camera: Rigid,
        width: int,
        height: int,
        fov: float,
        *,
        exact: bool = False,
        table: StereoTable | None = None,
    ) -> None:
        self.fisheye, self.T_base_camera = fisheye, T_base_camera
        self.camera = view_camera(int(width), int(height), float(fov))
        self.exact = exact
        if table is not None and table.camera != fisheye:
            raise ViewError("the StereoTable was built for another camera than this fisheye")
        self.table = None if exact else (table or StereoTable(fisheye))
        self.projector = Projector(self.camera)
        linear = self.camera.linear_intrinsics()
        assert linear is not None  # view_camera is an ideal pinhole
        self._linear = linear
        shape = (self.camera.height, self.camera.width)
        self._work: tuple[NDArray[np.float32], ...] = tuple(
            np.empty(shape, np.float32) for _ in range(3)
        )

    def T_base_view(self, view: View) -> Rigid:
        """Return the view's optical frame in the base frame (at the fisheye's optical centre)."""
        r = rpy_to_matrix(view.roll, view.pitch, view.yaw)
        if view.relative_to == "camera":
            r = self.T_base_camera.rotation @ BODY_TO_OPTICAL @ r
        return Rigid(r @ BODY_TO_OPTICAL.T, self.T_base_camera.translation)

    def map(self, view: View) -> tuple[F32, NDArray[np.bool_]]:
        """Return the fisheye pixel of every view pixel, (H, W, 2) float32, and where it is valid.

        Pixels the fisheye does not image map far outside the frame (and are not valid).
        """
        R = self.T_base_camera.rotation.T @ self.T_base_view(view).rotation
        x, y, z = self._rays(R, self._work)
        if self.table is None:
            exact = self._exact(x, y, z)
            return exact, exact[..., 0] > _TOUCHED
        t = self.table
        d = np.add(
            self._linear.ray_norm(self.camera.width, self.camera.height), z, out=z
        )  # |r| + z: (x, y) / d is stereographic
        np.divide(np.float32(t.scale), d, out=d)
        half = np.float32(0.5 * (t.size - 1))
        for a in (x, y):
            a *= d
            a += half
        maps: F32 = cv2.remap(  # type: ignore[assignment]
            t.table,
            x,
            y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(_SENTINEL, _SENTINEL, 0.0, 0.0),
        )
        if float(maps.min()) >= _TOUCHED:  # the common case: every pixel inside the circle
            return maps, np.ones(maps.shape[:2], dtype=np.bool_)
        touched = maps[..., 0] < _TOUCHED
        if touched.any():
            edge = touched & (maps[..., 0] >= _OUTSIDE)
            if edge.any():
                # Nodes outside the image circle are in the mix: evaluate these exactly.
                x, y, z = self._rays(R)
                maps[edge] = self._exact(x[edge], y[edge], z[edge])
                touched[edge] = maps[edge][:, 0] < _TOUCHED
        return maps, np.logical_not(touched, out=touched)

    def _rays(
        self, R: F64, out: tuple[NDArray[np.float32], ...] | None = None
    ) -> tuple[NDArray[np.float32], ...]:
        """Return the view's unnormalised pixel rays R K^-1 (u, v, 1), three (H, W) arrays."""
        return self._linear.rays(R, self.camera.width, self.camera.height, out)

    def _exact(self, x: F32, y: F32, z: F32) -> F32:
        rays = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1).astype(np.float64)
        uv = self.fisheye.ray_to_pixel(rays)
        uv[~np.isfinite(uv).all(axis=1)] = _SENTINEL
        return uv.astype(np.float32).reshape(*x.shape, 2)

    def image(self, frame: NDArray[np.uint8], maps: F32) -> NDArray[np.uint8]:
        """Return the view image sampled bilinearly from a fisheye frame (black outside)."""
        fh, fw = frame.shape[:2]
        if (fw, fh) != (self.fisheye.width, self.fisheye.height):
            raise ViewError(
                f"frame is {fw}x{fh} px but the camera model is "
                f"{self.fisheye.width}x{self.fisheye.height}; use this camera's calibration"
            )
        # OpenCV's fixed-point maps: the same 1/32 px weights remap uses for float maps.
        m1, m2 = cv2.convertMaps(maps, None, cv2.CV_16SC2)  # type: ignore[call-overload]
        view: NDArray[np.uint8] = cv2.remap(  # type: ignore[assignment]
            frame, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        return view

    def mask(
        self,
        view: View,
        T_ground_base: Rigid,
        labeller: GroundLabeller,
        valid: NDArray[np.bool_] | None = None,
        terrain: Terrain | None = None,
        canopy: float | Layer = 0.0,
    ) -> Mask:
        """Return the view's own (H, W) label mask; 0 where `valid` (the fisheye sees) is False.

        `terrain` and `canopy`: the ground surface and the crop's height (`Projector.label`).
        """
        T = T_ground_base @ self.T_base_view(view)
        mask = self.projector.label(T, labeller, terrain=terrain, canopy=canopy)
        if valid is not None:
            mask *= valid
        return mask


def row_angle(T_row_view: Rigid) -> float:
    """Return the row's direction seen from a view (rad), positive when it runs to the left.

    The angle from the view's optical axis projected on the ground to the row frame's x axis
    (the row's direction of travel), counter-clockwise; NaN for a view looking straight down.
    """
    axis = T_row_view.rotation[:, 2]
    if math.hypot(axis[0], axis[1]) < 1e-9:
        return math.nan
    return float(wrap_angle(-math.atan2(axis[1], axis[0])))


def angle_class(angle_deg: float, bins: tuple[float, float]) -> str | None:
    """Return 'right', 'straight' or 'left' for a row angle (deg) and bin edges (lo, hi).

    None for a NaN angle (no pose, or a view looking straight down).
    """
    if not math.isfinite(angle_deg):
        return None
    if angle_deg < bins[0]:
        return "right"
    return "left" if angle_deg > bins[1] else "straight"
