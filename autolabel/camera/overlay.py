"""Draw a calibration onto an image: incidence-angle rings and the valid-region outline.

A user sees at a glance whether a calibration fits a camera: the outline should follow the
lens' image circle, the rings should be centred on it, and straight lines through the
centre should cross the rings radially.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel, ring_rays
from autolabel.errors import CameraError

RING_COLOUR = (0, 255, 255)  # BGR yellow
OUTLINE_COLOUR = (0, 0, 255)  # BGR red
_SHIFT = 4  # cv2 fixed-point bits: sub-pixel polylines
_AZIMUTHS = 1440


def _runs(points: NDArray[np.float64]) -> list[NDArray[np.int32]]:
    """Split a polyline at NaN points; return the fixed-point pieces of 2 or more points."""
    ok = np.isfinite(points[:, 0])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    pieces = []
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        if stop - start >= 2:
            pieces.append(np.round(points[start:stop] * (1 << _SHIFT)).astype(np.int32))
    return pieces


def draw_overlay(camera: CameraModel, image: NDArray[Any], step_deg: float = 10.0) -> NDArray[Any]:
    """Return a BGR copy of `image` with rings every `step_deg` degrees and the valid outline.

    Rings are rays at a fixed angle from the optical axis, projected with `ray_to_pixel`; the
    outline is the ring at the camera's `max_incidence` plus the image border where it is
    valid (where the valid region is cut by the image).

    Raises:
        CameraError: when the image size differs from the calibration's.
    """
    h, w = image.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise CameraError(
            f"the image is {w}x{h} px but the calibration is for {camera.width}x{camera.height}"
        )
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image[..., :3].copy()
    if out.dtype != np.uint8:
        out = cv2.convertScaleAbs(out, alpha=255.0 / max(float(out.max()), 1.0))
    thick = max(1, round(min(w, h) / 500))
    max_inc = float(getattr(camera, "max_incidence", math.pi / 2))
    angles = np.arange(step_deg, math.degrees(max_inc) - 1e-6, step_deg)
    rings = camera.ray_to_pixel(ring_rays(np.radians(angles), _AZIMUTHS).reshape(-1, 3))
    rings = rings.reshape(len(angles), -1, 2)
    for deg, ring in zip(angles, rings, strict=True):
        pieces = _runs(ring)
        cv2.polylines(out, pieces, False, RING_COLOUR, thick, cv2.LINE_AA, _SHIFT)
        valid = ring[np.isfinite(ring[:, 0])]
        if valid.size and round(deg) % 30 == 0:
            x, y = valid[np.argmax(valid[:, 0] - valid[:, 1])]  # label towards upper right
            cv2.putText(out, f"{deg:g}", (int(x) + 3, int(y) - 3), cv2.FONT_HERSHEY_SIMPLEX,
                        0.4 * thick, RING_COLOUR, thick, cv2.LINE_AA)  # fmt: skip
    edge = camera.ray_to_pixel(ring_rays(np.array([min(max_inc, math.pi - 1e-9)]), _AZIMUTHS)[0])
    border = _border(w, h)
    border[np.isnan(camera.pixel_to_ray(border)[:, 0])] = np.nan
    outline = _runs(edge) + _runs(border)
    cv2.polylines(out, outline, False, OUTLINE_COLOUR, thick + 1, cv2.LINE_AA, _SHIFT)
    centre = camera.ray_to_pixel(np.array([[0.0, 0.0, 1.0]]))[0]
    if np.isfinite(centre).all():
        at = (round(float(centre[0])), round(float(centre[1])))
        cv2.drawMarker(out, at, RING_COLOUR, cv2.MARKER_CROSS, 10 * thick, thick)
    return out


def _border(w: int, h: int) -> NDArray[np.float64]:
    """Return the image border as one closed polyline of pixel positions, clockwise."""
    n = 4 * (w + h)
    t = np.linspace(0.0, 2 * (w + h), n + 1)
    x = np.clip(t, 0, w) - np.clip(t - (w + h), 0, w)
    y = np.clip(t - w, 0, h) - np.clip(t - (2 * w + h), 0, h)
    return np.stack([x - 0.5, y - 0.5], axis=1)
