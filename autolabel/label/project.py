"""Ground projection: the label id of every pixel, from its ray, the ground plane and a labeller.

Per camera, once: the unit ray of every pixel (`RayGrid`). Per mount, once: those rays in a
reference frame whose z is (usually) up, sorted into bands by how steeply they look down, and
for the rays that look down, their ground footprint per metre of camera height (`Projector`).
Per frame: one rotation, one plane intersection, one label lookup, over only the rays that
can reach the ground. A level pose (the paper's assumption) costs a 2-D rotation of the stored
footprint; a tilted one (measured roll and pitch) rotates the candidate rays in full.

Rays are stored as float32 (a unit ray to ~6e-8 rad, sub-micrometre on the ground at 5 m);
ground coordinates are formed relative to the camera and shifted in float64 when the frame's
origin is far away, so a projected CRS keeps millimetres.

Long because RayGrid, Projector and its straight-row fast path share the work buffers and
the level-frame shortcut; apart they would have to expose those internals.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel, LinearIntrinsics, pixel_grid
from autolabel.errors import ProjectError
from autolabel.field.ground import IGNORE, LANE, GroundLabeller, Labels, StraightRows, label_rows
from autolabel.field.maplabel import RasterLabeller
from autolabel.field.offsets import LevelOffsets
from autolabel.field.scratch import Scratch
from autolabel.field.terrain import Terrain
from autolabel.label.canopy import Layer, canopy_labels
from autolabel.label.passes import put, rotate
from autolabel.transform import Rigid, rot_z

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Mask = NDArray[np.uint8]
"""(H, W) uint8 label ids: 0 background, 1 crop, 2 lane."""

_BAND_EDGES = np.array([0.0, 0.02, 0.05, 0.1, 0.2, 0.35, 0.55, 0.8])
"""Upper bounds of the reference-frame ray z (= -sin(depression)) of each band but the last."""
_ROW_BLOCK = 64
"""Image rows per block when computing a ray grid (bounds the float64 temporaries)."""
_LEVEL_TOL = 1e-9
"""A ground frame whose up axis is this close to the reference up counts as level."""
_FAR = 1000.0
"""Beyond this distance (m) of the camera from the ground origin, coordinates go float64."""


@dataclass(frozen=True, eq=False)
class RayGrid:
    """The unit optical-frame ray of every pixel of a camera, NaN where the lens does not image.

    `rays` is (height * width, 3) float32 in row-major pixel order: 27.6 MB for 1920x1200.
    """

    width: int
    height: int
    rays: F32

    @classmethod
    def of(cls, camera: CameraModel) -> RayGrid:
        """Compute the grid of a camera (in blocks of rows, so temporaries stay small)."""
        w, h = int(camera.width), int(camera.height)
        if w <= 0 or h <= 0:
            raise ProjectError(f"camera image size {w}x{h}: width and height must be > 0")
        rays = np.empty((w * h, 3), dtype=np.float32)
        block = pixel_grid(w, _ROW_BLOCK)
        for top in range(0, h, _ROW_BLOCK):
            n = min(_ROW_BLOCK, h - top)
            uv = block[: n * w].copy()
            uv[:, 1] += top
            rays[top * w : (top + n) * w] = camera.pixel_to_ray(uv)
        rays.flags.writeable = False
        return cls(w, h, rays)

    @property
    def valid(self) -> NDArray[np.bool_]:
        """(H * W,) True where the pixel has a ray."""
        return np.isfinite(self.rays[:, 0])

    @property
    def valid_fraction(self) -> float:
        """Fraction of the image the lens images."""
        return float(self.valid.mean())


class Projector:
    """Label images of one camera on one mount, fast: rays are prepared once, frames are cheap.

    Args:
        camera: The camera, or its already computed `RayGrid`.
        R_ref_camera: (3, 3) rotation of the camera optical frame in a reference frame whose
            z is up when the robot stands level, such as the robot base (`T_base_camera`'s
            rotation; a `Rigid` is accepted). Any rotation gives the same masks; a good one
            lets level frames take the fast path and tilted frames skip the sky.

    Not thread-safe (it reuses work buffers); use one per process.
    """

    def __init__(self, camera: CameraModel | RayGrid, R_ref_camera: F64 | Rigid | None = None):
        rot = R_ref_camera.rotation if isinstance(R_ref_camera, Rigid) else R_ref_camera
        r = np.eye(3) if rot is None else np.asarray(rot, dtype=np.float64)
        self.R_ref_camera: F64 = r
        self._plane: LinearIntrinsics | None = (
            None if isinstance(camera, RayGrid) else camera.linear_intrinsics()
        )
        if self._plane is not None:
            # An ideal pinhole's rays are linear in (u, v): no grid, see `_plane_offsets`.
            self.width, self.height = int(camera.width), int(camera.height)
            self._alloc(self.width * self.height)
            return
        grid = camera if isinstance(camera, RayGrid) else RayGrid.of(camera)
        self.width, self.height = grid.width, grid.height
        index = np.flatnonzero(grid.valid)
        rays = grid.rays[index].astype(np.float64) @ r.T
        band = np.searchsorted(_BAND_EDGES, rays[:, 2], side="right").astype(np.int8)
        order = np.argsort(band, kind="stable")
        self._index = index[order].astype(np.int32)
        rays = rays[order]
        self._band_end = np.searchsorted(band[order], np.arange(len(_BAND_EDGES) + 1), "right")
        self._rays = [np.ascontiguousarray(rays[:, i], dtype=np.float32) for i in range(3)]
        down = rays[: self._band_end[0]]
        self._foot = [(down[:, i] / -down[:, 2]).astype(np.float32) for i in (0, 1)]
        self._alloc(len(self._index))

    STATE = ("index", "band_end", "rx", "ry", "rz", "fx", "fy")
    """Names of the arrays `state` returns (a fisheye projector's prepared rays)."""

    def state(self) -> dict[str, NDArray[Any]] | None:
        """Return the prepared arrays (to cache and share), None for an ideal pinhole's."""
        if self._plane is not None:
            return None
        arrays: list[NDArray[Any]] = [self._index, np.asarray(self._band_end)]
        arrays += [*self._rays, *self._foot]
        return dict(zip(self.STATE, arrays, strict=True))

    @classmethod
    def from_state(
        cls, width: int, height: int, R_ref_camera: F64, state: dict[str, NDArray[Any]]
    ) -> Projector:
        """Return the projector whose `state` this is (arrays may be read-only memory maps)."""
        self = cls.__new__(cls)
        self.R_ref_camera = np.asarray(R_ref_camera, dtype=np.float64)
        self._plane = None
        self.width, self.height = int(width), int(height)
        self._index, self._band_end = state["index"], np.asarray(state["band_end"])
        self._rays = [state["rx"], state["ry"], state["rz"]]
        self._foot = [state["fx"], state["fy"]]
        self._alloc(len(self._index))
        return self

    def _alloc(self, n: int) -> None:
        """Allocate the work buffers for `n` rays: four float32, five bool, a terrain's."""
        self._f = [np.empty(n, dtype=np.float32) for _ in range(4)]
        self._b = [np.empty(n, dtype=np.bool_) for _ in range(5)]
        self._scratch = Scratch()  # a terrain's work arrays, reused frame after frame

    def label(
        self,
        T_ground_camera: Rigid,
        labeller: GroundLabeller,
        out: Mask | None = None,
        terrain: Terrain | None = None,
        canopy: float | Layer = 0.0,
    ) -> Mask:
        """Return the (H, W) uint8 mask of a camera pose over a labeller's ground.

        Args:
            T_ground_camera: Camera optical frame in the ground frame (whose z = 0 plane is
                the ground), e.g. `Ground.T_ground_base @ T_base_camera`.
            labeller: Labels ground points given in the ground frame.
            out: Optional C-contiguous (H, W) uint8 array to fill (it is cleared first).
            terrain: The ground surface, when it is not the plane z = 0: each ray meets it
                exactly (`Terrain.intersect`) and the labeller labels the hit's (x, y).
            canopy: Height (m) of the crop rows' canopy above the ground, or a `Layer` of
                heights per row: a ray meeting a crop row's volume first is crop of it
                (`autolabel.label.canopy`).

        Raises:
            ProjectError: for a camera below the ground, or an `out` of another shape, type
                or memory layout (a copy would be filled instead of it).
        """
        h = float(T_ground_camera.translation[2])
        if not h > 0:
            raise ProjectError(
                f"the camera is {-h:.3f} m below the ground plane (height {h:.3f} m); "
                "check the camera z in the rig and the pose's height"
            )
        if out is None:
            mask = np.zeros((self.height, self.width), np.uint8)
        else:
            _check_out(out, self.height, self.width)
            mask = out
            mask[...] = 0
        if terrain is not None and _is_flat(terrain):
            terrain = None
        o = T_ground_camera.translation
        top = canopy.top if isinstance(canopy, Layer) else canopy
        if top > 0:
            if not h > top:
                raise ProjectError(
                    f"the camera is {h:.3f} m above the ground, not above the canopy "
                    f"({top:.3f} m high); check the canopy height"
                )
            self._label_canopy(T_ground_camera, labeller, mask, terrain, canopy)
            return mask
        if self._plane is not None:
            window, (dx, dy) = self._plane_offsets(T_ground_camera.rotation, h, o, terrain)
            if dx.size:
                labels = self._label_offsets(labeller, o, dx, dy)
                mask[window] = labels.reshape(mask[window].shape)
            return mask
        R_ground_ref = T_ground_camera.rotation @ self.R_ref_camera.T
        up = R_ground_ref[2]
        tilt = float(np.sqrt(max(0.0, 2.0 - 2.0 * up[2])))  # |up - e_z| = 2 sin(tilt / 2)
        if terrain is not None:
            n, (dx, dy) = self._terrain_offsets(R_ground_ref, tilt, o, terrain)
        elif tilt <= _LEVEL_TOL:
            o = T_ground_camera.translation
            if isinstance(labeller, RasterLabeller) and max(abs(o[0]), abs(o[1])) <= _FAR:
                # The raster looks the footprint up as it is: the offsets are never formed.
                n, offsets = self._level_offsets(R_ground_ref, h)
                labels = labeller.label_from((float(o[0]), float(o[1])), offsets)
                mask.reshape(-1)[self._index[:n]] = labels
                return mask
            n, (dx, dy) = self._level(R_ground_ref, h)
        else:
            n, (dx, dy) = self._tilted(R_ground_ref, h, tilt, o)
        labels = self._label_offsets(labeller, T_ground_camera.translation, dx, dy)
        mask.reshape(-1)[self._index[:n]] = labels
        return mask

    def _label_canopy(
        self,
        T_ground_camera: Rigid,
        labeller: GroundLabeller,
        mask: Mask,
        terrain: Terrain | None,
        canopy: float | Layer,
    ) -> None:
        """Fill `mask` with the labels of rays over standing crop rows."""
        o = T_ground_camera.translation
        if self._plane is not None:
            window, rays = self._plane_rays(T_ground_camera.rotation, terrain)
            if rays[0].size:
                labels = canopy_labels(labeller, o, *rays, terrain, canopy, self._scratch)
                mask[window] = labels.reshape(mask[window].shape)
            return
        R_ground_ref = T_ground_camera.rotation @ self.R_ref_camera.T
        tilt = float(np.sqrt(max(0.0, 2.0 - 2.0 * R_ground_ref[2, 2])))
        n, rays = self._tilted_rays(R_ground_ref, tilt, terrain, compiled=True)
        labels = canopy_labels(labeller, o, *rays, terrain, canopy, self._scratch)
        put(mask, self._index[:n], labels)

    def _level_offsets(self, R_ground_ref: F64, h: float) -> tuple[int, LevelOffsets]:
        """Return the stored footprint and the rotation `_level` would turn it by."""
        n = int(self._band_end[0])
        c, s = np.float32(R_ground_ref[0, 0] * h), np.float32(R_ground_ref[1, 0] * h)
        return n, LevelOffsets(self._foot[0], self._foot[1], c, s)

    def _level(self, R_ground_ref: F64, h: float) -> tuple[int, tuple[F32, F32]]:
        """Return the ground offsets (from the camera) of the stored footprint, rotated."""
        n, level = self._level_offsets(R_ground_ref, h)
        a, b, c, s = level.a, level.b, level.c, level.s
        dx, dy, tmp = self._f[0][:n], self._f[1][:n], self._f[2][:n]
        np.multiply(a, c, out=dx)
        np.multiply(b, s, out=tmp)
        dx -= tmp
        np.multiply(a, s, out=dy)
        np.multiply(b, c, out=tmp)
        dy += tmp
        return n, (dx, dy)

    def _tilted(
        self, R_ground_ref: F64, h: float, tilt: float, origin: F64
    ) -> tuple[int, tuple[F32, F32]]:
        """Return ground offsets of every candidate ray rotated in full (NaN: no hit)."""
        n, (dx, dy, dz) = self._tilted_rays(R_ground_ref, tilt, None)
        self._to_ground(dx, dy, dz, h, origin)
        return n, (dx, dy)

    def _terrain_offsets(
        self, R_ground_ref: F64, tilt: float, origin: F64, terrain: Terrain
    ) -> tuple[int, tuple[F32, F32]]:
        """Return the terrain hits' offsets of the candidate rays (NaN: no hit).

        The rays stay in the reference frame: the terrain's kernel folds the rotation into
        each ray's polynomial (`Terrain.hit_offsets`), so they are never rotated here.
        """
        n = self._candidates(tilt + terrain.rise())
        rays = (self._rays[0][:n], self._rays[1][:n], self._rays[2][:n])
        out = (self._f[0][:n], self._f[1][:n])
        terrain.hit_offsets(origin, R_ground_ref, rays, out, self._scratch)
        return n, out

    def _candidates(self, bound: float) -> int:
        """Return how many of the sorted rays have a reference z below `bound` (+ 1e-6)."""
        return int(self._band_end[np.searchsorted(_BAND_EDGES, bound + 1e-6, side="left")])

    def _tilted_rays(
        self, R_ground_ref: F64, tilt: float, terrain: Terrain | None, compiled: bool = False
    ) -> tuple[int, tuple[F32, F32, F32]]:
        """Return the ground-frame rays (x, y, z) of every ray that can meet the ground.

        `compiled`: in one compiled pass (`autolabel.label.passes`; the same bits), as the
        canopy's labels are (numba is imported then).
        """
        # A ray reaches the ground only if its ground z < 0 (< the terrain's rise); ground z
        # differs from the reference z by at most |up - e_z|, so rays above that never can.
        n = self._candidates(tilt + (0.0 if terrain is None else terrain.rise()))
        x, y, z = (r[:n] for r in self._rays)
        dz, dx, dy, tmp = (f[:n] for f in self._f)
        if compiled:
            rotate((x, y, z), R_ground_ref, (dx, dy, dz))
            return n, (dx, dy, dz)
        for out, row in ((dz, R_ground_ref[2]), (dx, R_ground_ref[0]), (dy, R_ground_ref[1])):
            np.multiply(x, np.float32(row[0]), out=out)
            np.multiply(y, np.float32(row[1]), out=tmp)
            out += tmp
            np.multiply(z, np.float32(row[2]), out=tmp)
            out += tmp
        return n, (dx, dy, dz)

    def _plane_offsets(
        self, R_ground_camera: F64, h: float, origin: F64, terrain: Terrain | None = None
    ) -> tuple[tuple[slice, slice], tuple[F32, F32]]:
        """Return the ground offsets of an ideal pinhole's pixels (NaN: no hit)."""
        window, (dx, dy, dz) = self._plane_rays(R_ground_camera, terrain)
        self._to_ground(dx, dy, dz, h, origin, terrain)
        return window, (dx, dy)

    def _plane_rays(
        self, R_ground_camera: F64, terrain: Terrain | None
    ) -> tuple[tuple[slice, slice], tuple[F32, F32, F32]]:
        """Return the ground-frame rays of the ideal pinhole's pixels that can look down.

        The ray of pixel (u, v) is K^-1 (u, v, 1), so each ground-frame component is a column
        term plus a row term: one broadcast add each instead of a rotation. Both terms are
        linear, so the pixels that can look down form one window of rows and columns: only
        that window is computed (the window's slices are returned with the rays).
        """
        assert self._plane is not None
        terms = self._plane.ray_terms(R_ground_camera, self.width, self.height)
        zu, zv = terms[2]
        # A ray can meet the ground if its z < |r| sin(rise) (rays here are not unit).
        rise = 0.0
        if terrain is not None:
            longest = sum((np.abs(tu).max() + np.abs(tv).max()) ** 2 for tu, tv in terms)
            rise = terrain.rise() * float(np.sqrt(longest))
        rows = np.flatnonzero(zv + zu.min() < rise)
        cols = np.flatnonzero(zu + zv.min() < rise)
        if rows.size == 0 or cols.size == 0:
            empty = np.empty(0, np.float32)
            return (slice(0, 0), slice(0, 0)), (empty, empty, empty)
        window = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        shape = (rows[-1] + 1 - rows[0], cols[-1] + 1 - cols[0])
        n = shape[0] * shape[1]
        dx, dy, dz = (f[:n].reshape(shape) for f in self._f[:3])
        for out, (tu, tv) in zip((dx, dy, dz), terms, strict=True):
            col = tu[window[1]].astype(np.float32)
            np.add(tv[window[0]].astype(np.float32)[:, None], col[None, :], out=out)
        dx, dy, dz = (a.reshape(-1) for a in (dx, dy, dz))
        return window, (dx, dy, dz)

    def _to_ground(
        self,
        dx: F32,
        dy: F32,
        dz: F32,
        h: float,
        origin: F64,
        terrain: Terrain | None = None,
    ) -> None:
        """Scale ground-frame ray components in place to offsets on the ground `h` m below.

        Rays at or above the horizon become NaN points, which every labeller calls background.
        With a terrain, each ray is scaled to its hit on it (NaN: none).
        """
        if terrain is not None:
            t = terrain.intersect(origin, dx, dy, dz, self._scratch)
            dx *= t
            dy *= t
            return
        miss = np.greater_equal(dz, np.float32(0.0), out=self._b[0][: len(dz)])
        np.copyto(dz, np.float32(np.nan), where=miss)
        np.divide(np.float32(-h), dz, out=dz)
        dx *= dz
        dy *= dz

    def _label_offsets(self, labeller: GroundLabeller, origin: F64, dx: F32, dy: F32) -> Labels:
        """Label ground points at `origin[:2] + (dx, dy)`; overwrites dx and dy."""
        ox, oy = float(origin[0]), float(origin[1])
        far = max(abs(ox), abs(oy)) > _FAR
        if isinstance(labeller, StraightRows) and not far:
            dx += np.float32(ox)
            dy += np.float32(oy)
            return label_rows(labeller, dx, dy, self._f[3][: len(dx)], self._b)
        if isinstance(labeller, RasterLabeller) and not far:
            return labeller.label_offsets((ox, oy), dx, dy)
        xy = np.empty((len(dx), 2))
        np.add(dx, np.float64(ox), out=xy[:, 0])  # a float64 scalar: the sum is float64
        np.add(dy, np.float64(oy), out=xy[:, 1])
        with np.errstate(invalid="ignore"):
            labels = np.asarray(labeller.label(xy), dtype=np.uint8)
        if labels.shape != (len(dx),):
            raise ProjectError(
                f"labeller {type(labeller).__name__} returned shape {labels.shape} for "
                f"{len(dx)} points; it must return one uint8 id per point"
            )
        return labels


def _is_flat(terrain: Terrain) -> bool:
    """True for the plane z = 0 itself (the plane's fast paths label it)."""
    return not any(terrain.height) and not any(terrain.cross)


def _check_out(out: Mask, height: int, width: int) -> None:
    """Refuse an output mask the labels cannot be written into in place."""
    if not isinstance(out, np.ndarray) or out.shape != (height, width) or out.dtype != np.uint8:
        got = f"{getattr(out, 'shape', '?')} {getattr(out, 'dtype', type(out).__name__)}"
        raise ProjectError(f"out must be a ({height}, {width}) uint8 array, got {got}")
    if not out.flags.c_contiguous or not out.flags.writeable:
        raise ProjectError("out must be a writeable C-contiguous array (np.ascontiguousarray)")


_CACHE: OrderedDict[tuple[int, bytes], tuple[CameraModel, Projector]] = OrderedDict()
_CACHE_SIZE = 4


def projector_for(camera: CameraModel, R_ref_camera: F64) -> Projector:
    """Return a cached `Projector` of `camera` (held, so ids stay unique) and a reference."""
    # + 0.0 turns -0.0 into 0.0: rotations equal to 9 places share one key.
    rounded = np.round(np.asarray(R_ref_camera, dtype=np.float64), 9) + 0.0
    key = (id(camera), rounded.tobytes())
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is camera:
        _CACHE.move_to_end(key)
        return hit[1]
    projector = Projector(camera, R_ref_camera)
    _CACHE[key] = (camera, projector)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return projector


def label_image(camera: CameraModel, T_ground_camera: Rigid, labeller: GroundLabeller) -> Mask:
    """Return the (H, W) uint8 label mask of a camera at a pose over a labeller's ground.

    The camera's projector is cached: repeated calls with the same camera object and the same
    tilt of the camera against the ground (any position and heading) reuse its rays.
    """
    r = T_ground_camera.rotation
    axis = r[:2, 2] if np.hypot(r[0, 2], r[1, 2]) > 1e-6 else r[:2, 0]
    R_level = rot_z(-float(np.arctan2(axis[1], axis[0]))) @ r
    return projector_for(camera, R_level).label(T_ground_camera, labeller)


def label_fractions(mask: Mask) -> tuple[float, float, float]:
    """Return the fractions of background, crop and lane among a mask's labelled pixels.

    Pixels marked `IGNORE` are left out, so the three always sum to 1 (all NaN when every
    pixel is ignored).

    Raises:
        ProjectError: when the mask holds an id that is neither a class nor `IGNORE`.
    """
    counts = _histogram(mask)
    stray = np.flatnonzero(counts[LANE + 1 : IGNORE]) + LANE + 1
    if stray.size:
        raise ProjectError(f"mask holds label id {int(stray[0])}: ids are 0, 1, 2 and {IGNORE}")
    labelled = int(counts[: LANE + 1].sum())
    if labelled == 0:
        return (math.nan, math.nan, math.nan)
    return tuple(float(c) / labelled for c in counts[: LANE + 1])  # type: ignore[return-value]


def _histogram(mask: Mask) -> NDArray[np.int64]:
    """Return the count of each byte value (256,) of a uint8 mask.

    OpenCV's histogram reads the bytes as they are; bincount would first widen the whole mask
    to 64-bit integers (about 6x slower for a 1920x1200 mask). Its float32 counts are exact
    below 2**24 pixels.
    """
    flat = np.ascontiguousarray(mask).reshape(1, -1)
    if mask.dtype != np.uint8 or flat.size >= 1 << 24:
        return np.bincount(flat.reshape(-1), minlength=256).astype(np.int64)
    hist = cv2.calcHist([flat], [0], None, [256], [0, 256]).reshape(-1)
    return hist.astype(np.int64)
