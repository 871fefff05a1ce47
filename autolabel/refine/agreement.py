"""How well candidate label maps explain a frame's evidence, on a coarse pixel grid.

The grid (`SampleGrid`) averages the frame over blocks of `stride` x `stride` pixels and keeps
the ray of every block centre the lens images. A candidate's labels at those rays are scored
against the evidence e in [0, 1] (1: looks like crop) by a soft intersection over union,
counting only pixels the candidate labels crop or lane:

    IoU_crop = sum_crop e / (n_crop + sum_lane e)
    IoU_lane = sum_lane (1 - e) / (n_lane + sum_crop (1 - e))
    agreement = (IoU_crop + IoU_lane) / 2

With binary evidence this is the mean of the IoU of the crop label with the vegetation and
of the lane label with the rest. Hundreds of candidates cost two matrix-vector products.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.errors import RefineError
from autolabel.field.ground import CROP, LANE, GroundLabeller, StraightRows
from autolabel.field.maplabel import RasterLabeller
from autolabel.transform import Rigid

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Labels = NDArray[np.uint8]

DEFAULT_SAMPLES = 20000
"""Coarse pixels the grid aims for over the whole image."""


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


def level_points(rays: F64, T_level_camera: Rigid) -> F64:
    """Return ground hits (N, 2) of optical-frame rays in a level frame, NaN where none.

    The level frame has z up with the ground at z = 0 (the planar base frame: x forward);
    `T_level_camera` places the camera in it (attitude @ mount).
    """
    d = rays @ T_level_camera.rotation.T
    o = T_level_camera.translation
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(d[:, 2] < -1e-9, -o[2] / d[:, 2], np.nan)
    return o[:2] + lam[:, None] * d[:, :2]


def fast_labeller(labeller: GroundLabeller) -> GroundLabeller:
    """Return a labeller for scoring: a raster's edge cells count as background, no polygons."""
    if isinstance(labeller, RasterLabeller) and labeller.exact is not None:
        return RasterLabeller(labeller.grid, labeller.y0, labeller.resolution, labeller.yaw)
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
    dtype = np.float32 if isinstance(labeller, StraightRows | RasterLabeller) else np.float64
    xy = np.empty((len(lateral), len(points), 2), dtype=dtype)
    xy[..., 0] = c * px - s * py + ox
    xy[..., 1] = s * px + c * py + oy
    labels = np.asarray(labeller.label(xy.reshape(-1, 2)), dtype=np.uint8)
    return labels.reshape(len(lateral), len(points))


def agreement(labels: Labels, evidence: F32) -> F64:
    """Return the agreement (M,) of candidate labels (M, N) with evidence (N,) in [0, 1].

    NaN where a candidate labels no crop or no lane.
    """
    crop = (labels == CROP).astype(np.float32)
    lane = (labels == LANE).astype(np.float32)
    e = evidence.astype(np.float32)
    n_crop, n_lane = crop.sum(axis=1), lane.sum(axis=1)
    e_crop, e_lane = crop @ e, lane @ e
    with np.errstate(divide="ignore", invalid="ignore"):
        iou_crop = e_crop / (n_crop + e_lane)
        iou_lane = (n_lane - e_lane) / (n_lane + n_crop - e_crop)
        out = 0.5 * (iou_crop + iou_lane)
    out[(n_crop == 0) | (n_lane == 0)] = np.nan
    return np.asarray(out, dtype=np.float64)
