"""A calibration summarised for people: model, size, centre and fields of view."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from autolabel.camera.base import ring_rays
from autolabel.camera.ocam import OcamCamera
from autolabel.camera.pinhole import PinholeCamera

Camera = OcamCamera | PinholeCamera


def describe(camera: Camera) -> dict[str, Any]:
    """Return the model's type, size, centre and fields of view (degrees), JSON-ready.

    `fov_horizontal_deg` / `fov_vertical_deg` span the valid pixels along the image row and
    column through the optical axis; `fov_circle_deg` is twice the largest incidence imaged
    anywhere in the valid region; `max_incidence_deg` is the valid region's limit.
    """
    w, h = camera.width, camera.height
    centre = camera.ray_to_pixel(np.array([[0.0, 0.0, 1.0]]))[0]
    u0, v0 = (float(x) for x in centre)
    info: dict[str, Any] = {}
    if isinstance(camera, OcamCamera):
        info["type"] = "OcamCalib fisheye"
        info["pol"] = list(camera.pol)
        info["invpol_terms"] = len(camera.invpol or ())
        info["affine_cde"] = [camera.c, camera.d, camera.e]
    else:
        info["type"] = f"pinhole ({camera.model})"
        info["focal_px"] = [camera.fx, camera.fy]
        info["distortion"] = list(camera.coeffs)
    info["width"], info["height"] = w, h
    info["centre_uv"] = [u0, v0]
    info["fov_horizontal_deg"] = _span_deg(camera, np.linspace(-0.5, w - 0.5, 8 * w + 1), centre, 0)
    info["fov_vertical_deg"] = _span_deg(camera, np.linspace(-0.5, h - 0.5, 8 * h + 1), centre, 1)
    info["fov_circle_deg"] = 2 * _largest_incidence_deg(camera)
    info["max_incidence_deg"] = math.degrees(camera.max_incidence)
    return info


def _incidence_deg(rays: Any) -> Any:
    return np.degrees(np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2]))


def _span_deg(camera: Camera, t: Any, centre: Any, axis: int) -> float:
    """Return the angle spanned by valid pixels along the line through the optical axis.

    `t` are positions along image axis `axis` (0: u, 1: v); `centre` is the optical axis' pixel.
    """
    if not np.isfinite(centre).all():
        return float("nan")
    uv = np.empty((len(t), 2))
    uv[:, axis], uv[:, 1 - axis] = t, centre[1 - axis]
    inc = _incidence_deg(camera.pixel_to_ray(uv))
    before = inc[(t <= centre[axis]) & np.isfinite(inc)]
    after = inc[(t >= centre[axis]) & np.isfinite(inc)]
    return float((before.max() if before.size else 0.0) + (after.max() if after.size else 0.0))


def _largest_incidence_deg(camera: Camera) -> float:
    """Return the largest incidence over the valid region: on its boundary, by monotonicity."""
    w, h = camera.width, camera.height
    tu, tv = np.linspace(-0.5, w - 0.5, 4 * w + 1), np.linspace(-0.5, h - 0.5, 4 * h + 1)
    border = np.concatenate(
        [
            np.stack([tu, np.full_like(tu, -0.5)], 1),
            np.stack([tu, np.full_like(tu, h - 0.5)], 1),
            np.stack([np.full_like(tv, -0.5), tv], 1),
            np.stack([np.full_like(tv, w - 0.5), tv], 1),
        ]
    )
    inc = _incidence_deg(camera.pixel_to_ray(border))
    best = float(np.nanmax(inc)) if np.isfinite(inc).any() else 0.0
    a = min(camera.max_incidence, math.pi - 1e-9)
    ring = ring_rays(np.array([a]), 3600)[0]
    if np.isfinite(camera.ray_to_pixel(ring)[:, 0]).any():
        best = max(best, math.degrees(camera.max_incidence))
    return best
