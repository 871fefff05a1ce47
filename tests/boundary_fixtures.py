"""Frames painted from known labels, for the tests of boundaries drawn by the image.

Leaves (green, dark speckles) and straw (pale) with per-pixel noise where the truth says crop
and lane, grass elsewhere; the truth's rows may be wider or narrower than the map's, or vary
in width along the row (`WavyRows`), which is what `--boundary image` must follow.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from autolabel.field.ground import CROP, LANE, StraightRows

MAP = StraightRows(1.25, 0.6125, 1, 5.0)
"""The map's rows (the field map's default crop width, 0.49 of the lane spacing)."""


@dataclass(frozen=True)
class WavyRows:
    """Straight rows whose crop width varies along them: `width` + `swing` sin(2 pi x / 3)."""

    width: float
    swing: float = 0.0

    def label(self, xy):
        x, y = xy[:, 0], xy[:, 1]
        s, n = MAP.lane_spacing, MAP.rows_each_side
        w = self.width + self.swing * np.sin(2 * np.pi * x / 3.0)
        ahead = (x >= 0) & (x <= MAP.extent)
        k = np.rint(y / s)
        crop = ahead & (np.abs(k) <= n) & (np.abs(y - k * s) <= 0.5 * w)
        lane = ahead & (np.abs(y) < n * s) & ~crop
        return (crop * CROP + lane * LANE).astype(np.uint8)


def paint(truth, seed=3):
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
    return cv2.GaussianBlur(np.clip(image, 0, 255).astype(np.uint8), (3, 3), 0)
