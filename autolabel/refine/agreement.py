"""How well candidate label maps explain a frame's evidence, on a coarse pixel grid.

The grid (`SampleGrid`) averages the frame over blocks of `stride` x `stride` pixels and keeps
the ray of every block centre the lens images. A candidate's labels at those rays are scored
against the evidence e in [0, 1] (1: looks like crop) by a log-likelihood ratio per pixel,
in bits, against labels that ignore the image:

    agreement = (1/N) (sum_crop log2(2 e) + sum_lane log2(2 (1 - e)))

over a fixed set of N pixels (background adds 0). Hundreds of candidates cost two
matrix-vector products.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.errors import RefineError
from autolabel.field.ground import CROP, LANE, GroundLabeller, StraightRows
from autolabel.field.maplabel import RasterLabeller
from autolabel.field.terrain import Terrain, ground_t
from autolabel.transform import Rigid

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Labels = NDArray[np.uint8]

DEFAULT_SAMPLES = 20000
"""Coarse pixels the grid aims for over the whole image."""
_CLIP = 0.02
"""Evidence is clipped to [_CLIP, 1 - _CLIP]: no pixel may veto a label."""


@dataclass(frozen=True, eq=False)
class SampleGrid:
    """The coarse pixel grid of a camera: block-mean colours and block-centre rays."""

    stride: int
    shape: tuple[int, int]
    """(h, w) of the coarse image."""
    index: NDArray[np.intp]
    """(N,) flat coarse-image index of every block whose centre the lens images."""
    rays: F64
    """(N, 3) unit optical-frame rays of those block centres."""

    @classmethod
    def of(cls, camera: CameraModel, samples: int = DEFAULT_SAMPLES) -> SampleGrid:
        """Return the grid whose blocks number about `samples` over the image."""
        w, h = int(camera.width), int(camera.height)
        stride = max(1, round(math.sqrt(w * h / samples)))
        cw, ch = w // stride, h // stride
        if cw < 4 or ch < 4:
            raise RefineError(f"image {w}x{h} px is too small to refine labels on")
        c = 0.5 * (stride - 1)
        u, v = np.meshgrid(np.arange(cw) * stride + c, np.arange(ch) * stride + c)
        rays = camera.pixel_to_ray(np.stack([u.ravel(), v.ravel()], axis=1))
        ok = np.isfinite(rays).all(axis=1)
        return cls(stride, (ch, cw), np.flatnonzero(ok), rays[ok])

    def coarse(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Return the (h, w, 3) block means of a full-size BGR (or grey) image."""
        ch, cw = self.shape
        s = self.stride
        crop = image[: ch * s, : cw * s]
        if crop.ndim == 2:
            crop = np.asarray(cv2.cvtColor(crop, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
        out = cv2.resize(crop[..., :3], (cw, ch), interpolation=cv2.INTER_AREA)
        return np.asarray(out, dtype=np.uint8)

    def coarse_float(self, values: F32) -> F32:
        """Return the block means of a full-size float image."""
        ch, cw = self.shape
        s = self.stride
        out = cv2.resize(values[: ch * s, : cw * s], (cw, ch), interpolation=cv2.INTER_AREA)
        return np.asarray(out, dtype=np.float32)

    def image_of(self, values: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Return (h, w) with `values` (N,) at the grid's pixels, False elsewhere."""
        out = np.zeros(self.shape[0] * self.shape[1], dtype=np.bool_)
        out[self.index] = values
        return out.reshape(self.shape)


def level_points(rays: F64, T_level_camera: Rigid, terrain: Terrain | None = None) -> F64:
    """Return ground hits (N, 2) of optical-frame rays in a level frame, NaN where none.

    The level frame has z up with the ground at z = 0 (the planar base frame: x forward);
    `T_level_camera` places the camera in it (attitude @ mount). `terrain`: the ground
    surface in that frame instead of the plane (`field.ground.level_terrain`).
    """
    d = rays @ T_level_camera.rotation.T
    o = T_level_camera.translation
    lam = ground_t(terrain, o, d[:, 0], d[:, 1], d[:, 2])
    return o[:2] + lam[:, None] * d[:, :2]


def fast_labeller(labeller: GroundLabeller) -> GroundLabeller:
    """Return a labeller for scoring: a raster's edge cells count as background, no polygons."""
    if isinstance(labeller, RasterLabeller) and labeller.index is not None:
        return labeller.grid_only()
    return labeller


@dataclass(frozen=True, slots=True)
class CoreRows:
    """`StraightRows` with only the cores labelled: `margin` m clear of every crop/lane edge."""

    rows: StraightRows
    margin: float

    def label(self, xy: NDArray[np.floating[Any]]) -> Labels:
        """Return uint8 ids (N,) of row-frame points: crop and lane cores, else 0."""
        r, m = self.rows, self.margin
        x, y = xy[:, 0], xy[:, 1]
        s, half, n = r.lane_spacing, 0.5 * r.crop_width, r.rows_each_side
        with np.errstate(invalid="ignore"):
            ahead = (x >= 0.0) & (x <= r.extent)
            k = np.rint(y / s)
            d = np.abs(y - k * s)
            crop = ahead & (d <= half - m) & (np.abs(k) <= n)
            lane = ahead & (d >= half + m) & (np.abs(y) < n * s - half - m)
        out = np.zeros(x.shape, dtype=np.uint8)
        out[lane] = LANE
        out[crop] = CROP
        return out


def core_labeller(labeller: GroundLabeller, margin: float) -> GroundLabeller:
    """Return a labeller of the cores of crop and lane, `margin` m from their edges (for scoring).

    Straight rows are narrowed analytically and a raster is eroded across its rows (its
    edge cells count as background); other labellers are returned as they are.
    """
    if margin <= 0:
        return fast_labeller(labeller)
    if isinstance(labeller, StraightRows):
        return CoreRows(labeller, margin)
    if isinstance(labeller, RasterLabeller):
        cells = max(1, round(margin / labeller.resolution))
        kernel = np.ones((2 * cells + 1, 1), np.uint8)  # across the rows: the grid's y
        grid = np.zeros_like(labeller.grid)
        for k in (CROP, LANE):
            core = cv2.erode((labeller.grid == k).astype(np.uint8), kernel, borderValue=0)
            grid[core > 0] = k
        return labeller.grid_only(grid)
    return labeller


def candidate_labels(
    points: F64, T_ground_level: Rigid, labeller: GroundLabeller, lateral: F64, heading: F64
) -> Labels:
    """Return (M, N) label ids of level-frame ground points under M pose corrections.

    A correction moves the level (planar base) frame `lateral[k]` m to its left and turns it
    by `heading[k]` rad: the points land at T_ground_level @ C_k @ p.
    """
    theta = math.atan2(T_ground_level.rotation[1, 0], T_ground_level.rotation[0, 0])
    t = T_ground_level.translation
    ang = theta + heading[:, None]
    c, s = np.cos(ang), np.sin(ang)
    px, py = points[None, :, 0], points[None, :, 1]
    ox = t[0] - math.sin(theta) * lateral[:, None]
    oy = t[1] + math.cos(theta) * lateral[:, None]
    # float32 suffices for the coarse grid (the ground origin is near the base) and halves
    # the work; other labellers get the float64 points the protocol promises.
    fast = StraightRows | RasterLabeller | CoreRows
    dtype = np.float32 if isinstance(labeller, fast) else np.float64
    xy = np.empty((len(lateral), len(points), 2), dtype=dtype)
    xy[..., 0] = c * px - s * py + ox
    xy[..., 1] = s * px + c * py + oy
    labels = np.asarray(labeller.label(xy.reshape(-1, 2)), dtype=np.uint8)
    return labels.reshape(len(lateral), len(points))


def agreement(labels: Labels, evidence: F32) -> F64:
    """Return the agreement (M,) of candidate labels (M, N) with evidence (N,) in [0, 1].

    The mean over the N pixels of the log-likelihood ratio, in bits, of each pixel's evidence
    under its label against a label that ignores the image: log2(2 e) for crop, log2(2 (1 - e))
    for lane, 0 for background (e clipped to [0.02, 0.98]). 0 means no better than chance,
    1 bit is the most a pixel can add. A sum over a fixed pixel set, not a ratio over each
    candidate's own labelled pixels: a candidate cannot gain by labelling fewer pixels.
    """
    e = np.clip(evidence.astype(np.float32), np.float32(_CLIP), np.float32(1 - _CLIP))
    w_crop = np.log2(2 * e)
    w_lane = np.log2(2 * (1 - e))
    crop = (labels == CROP).astype(np.float32)
    lane = (labels == LANE).astype(np.float32)
    out = (crop @ w_crop + lane @ w_lane) / max(1, labels.shape[1])
    return np.asarray(out, dtype=np.float64)
