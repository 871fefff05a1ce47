"""Frames painted from known labels: the tests' and benchmarks' truth for image-drawn edges.

Where the truth says crop the frame shows leaves (green, dark speckles), where it says lane
straw (pale), elsewhere grass, each with per-pixel noise; the truth's rows may be wider or
narrower than a map's, or vary in width along the row (`WavyRows`), which is what
`project --boundary image` must follow. Unlike the rendered scenes (`synth.render`), the
colour edge here is exactly the label edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import CROP, LANE, Labels, StraightRows

MAP = StraightRows(1.25, 0.6125, 1, 5.0)
"""A map's rows (the field map's default crop width, 0.49 of the lane spacing)."""


@dataclass(frozen=True, slots=True)
class WavyRows:
    """`MAP`'s rows, but `width` + `swing` sin(2 pi x / 3) wide (m) at x ahead (row frame)."""

    width: float
    swing: float = 0.0

    def label(self, xy: NDArray[np.float64]) -> Labels:
        """Return uint8 ids (N,) of row-frame ground points (N, 2)."""
        x, y = xy[:, 0], xy[:, 1]
        s, n = MAP.lane_spacing, MAP.rows_each_side
        w = self.width + self.swing * np.sin(2 * np.pi * x / 3.0)
        with np.errstate(invalid="ignore"):
            ahead = (x >= 0) & (x <= MAP.extent)
            k = np.rint(y / s)
            crop = ahead & (np.abs(k) <= n) & (np.abs(y - k * s) <= 0.5 * w)
            lane = ahead & (np.abs(y) < n * s) & ~crop
        return (crop * CROP + lane * LANE).astype(np.uint8)


def paint(truth: NDArray[np.uint8], seed: int = 3) -> NDArray[np.uint8]:
    """Return a BGR frame (H, W, 3) whose crop and lane pixels look like leaves and straw."""
    rng = np.random.default_rng(seed)
    h, w = truth.shape
    noise = rng.normal(0.0, 1.0, (h, w, 3))
    speckle = rng.random((h, w)) < 0.15
    leaf = np.array([45.0, 140.0, 60.0]) + 18 * noise
    leaf[speckle] *= 0.5  # shadows between leaves
    straw = np.array([120.0, 175.0, 200.0]) + 22 * noise
    grass = np.array([60.0, 120.0, 90.0]) + 25 * noise
    crop, lane = (truth == CROP)[..., None], (truth == LANE)[..., None]
    image = np.where(crop, leaf, np.where(lane, straw, grass))
    out = cv2.GaussianBlur(np.clip(image, 0, 255).astype(np.uint8), (3, 3), 0)
    return np.asarray(out, dtype=np.uint8)
