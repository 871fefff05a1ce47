"""What Foxglove needs beyond the images: transforms, the camera's calibration, label outlines.

- `FrameTransform`s on `/tf`: `local` (the dataset's local metric frame, ENU: the map) ->
  `base` from each frame's pose, and `base` -> `camera` (the optical frame: x right, y down,
  z forward) from the rig's mount, once; the images and the calibration are in `camera`.
- `CameraCalibration` on `/camera/calibration`: a distortion-free pinhole as `plumb_bob` with
  zero distortion; any other camera (the fisheye) as `kannala_brandt` (OpenCV's fisheye model,
  the nearest model Foxglove draws with), fitted to the camera's own rays over its valid
  pixels. `kannala_fit` returns the fit's RMS error in pixels, which the export records.
- `ImageAnnotations` on `/camera/annotations`: the crop and lane regions' outlines as closed
  polylines in the overlay's colours, so the Image panel draws the labels on the drive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.camera import CameraModel
from autolabel.export.polygons import mask_polygons
from autolabel.field.ground import CROP, LANE
from autolabel.label.draw import PALETTE
from autolabel.transform import Rigid


@dataclass(frozen=True)
class Calibration:
    """A camera as Foxglove's CameraCalibration describes it."""

    model: str
    """`plumb_bob` (a pinhole without distortion) or `kannala_brandt` (fitted)."""
    K: tuple[float, ...]
    D: tuple[float, ...]
    width: int
    height: int
    rms_px: float
    """RMS distance (px) between the camera's own projection and the model's, on the fit."""


def kannala_project(rays: NDArray[np.float64], cal: Calibration) -> NDArray[np.float64]:
    """Project (N, 3) optical-frame rays with a Kannala-Brandt calibration (OpenCV fisheye)."""
    x, y, z = rays[:, 0], rays[:, 1], rays[:, 2]
    r = np.hypot(x, y)
    theta = np.arctan2(r, z)
    t2 = theta * theta
    k1, k2, k3, k4 = cal.D
    theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    scale = np.divide(theta_d, r, out=np.zeros_like(r), where=r > 0)
    fx, _, cx, _, fy, cy = cal.K[0], cal.K[1], cal.K[2], cal.K[3], cal.K[4], cal.K[5]
    return np.column_stack([fx * scale * x + cx, fy * scale * y + cy])


def calibration_of(camera: CameraModel, step: int = 8) -> Calibration:
    """Return the camera as a Foxglove calibration (see the module docstring)."""
    w, h = int(camera.width), int(camera.height)
    linear = camera.linear_intrinsics()
    if linear is not None:
        K = (linear.fx, 0.0, linear.cx, 0.0, linear.fy, linear.cy, 0.0, 0.0, 1.0)
        return Calibration("plumb_bob", K, (0.0,) * 5, w, h, 0.0)
    return kannala_fit(camera, step)


def kannala_fit(camera: CameraModel, step: int = 8) -> Calibration:
    """Fit a Kannala-Brandt model (one focal length, centre, k1..k4) to a camera's rays.

    The model is linear in its unknowns once the focal length multiplies each k
    (u = cx + sum_i a_i theta^(2i+1) x / r, the same a_i for v), so it is one least-squares
    solve over the valid pixels of a grid every `step` pixels.
    """
    w, h = int(camera.width), int(camera.height)
    u, v = np.meshgrid(np.arange(0, w, step, dtype=np.float64), np.arange(0, h, step))
    uv = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)
    rays = camera.pixel_to_ray(uv)
    ok = np.isfinite(rays).all(axis=1)
    uv, rays = uv[ok], rays[ok]
    r = np.hypot(rays[:, 0], rays[:, 1])
    keep = r > 1e-9
    uv, rays, r = uv[keep], rays[keep], r[keep]
    theta = np.arctan2(r, rays[:, 2])
    powers = np.column_stack([theta ** (2 * i + 1) for i in range(5)])
    cx_, cy_ = rays[:, 0] / r, rays[:, 1] / r
    n = len(theta)
    design = np.zeros((2 * n, 7))
    design[:n, 0], design[n:, 1] = 1.0, 1.0
    design[:n, 2:] = powers * cx_[:, None]
    design[n:, 2:] = powers * cy_[:, None]
    target = np.concatenate([uv[:, 0], uv[:, 1]])
    solution, *_ = np.linalg.lstsq(design, target, rcond=None)
    cx, cy, f = (float(solution[k]) for k in range(3))
    D = tuple(float(a / f) for a in solution[3:])
    K = (f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0)
    cal = Calibration("kannala_brandt", K, D, w, h, 0.0)
    err = np.linalg.norm(kannala_project(rays, cal) - uv, axis=1)
    return Calibration(cal.model, K, D, w, h, float(np.sqrt(np.mean(err * err))))


def calibration_message(pb: Any, cal: Calibration, ns: int) -> Any:
    """Return a foxglove.CameraCalibration of `cal` in frame `camera`."""
    fx, fy, cx, cy = cal.K[0], cal.K[4], cal.K[2], cal.K[5]
    msg = pb.CameraCalibration(
        frame_id="camera", width=cal.width, height=cal.height, distortion_model=cal.model,
        D=list(cal.D), K=list(cal.K), R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
        P=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )  # fmt: skip
    msg.timestamp.FromNanoseconds(ns)
    return msg


def transform_message(pb: Any, parent: str, child: str, T: Rigid, ns: int) -> Any:
    """Return a foxglove.FrameTransform: `T` maps `child` coordinates into `parent`."""
    msg = pb.FrameTransform(parent_frame_id=parent, child_frame_id=child)
    msg.timestamp.FromNanoseconds(ns)
    t = msg.translation
    t.x, t.y, t.z = (float(a) for a in T.translation)
    q = msg.rotation
    q.x, q.y, q.z, q.w = _quaternion(T.rotation)
    return msg


def _quaternion(R: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """Return (x, y, z, w) of a rotation matrix (Shepperd's method, w >= 0)."""
    m = R
    trace = float(m[0, 0] + m[1, 1] + m[2, 2])
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    x, y, z, w = (float(a) for a in q)
    return (-x, -y, -z, -w) if w < 0 else (x, y, z, w)


def annotations_message(pb: Any, points_pb: Any, mask: NDArray[np.uint8], ns: int) -> Any:
    """Return foxglove.ImageAnnotations: each crop and lane region's outline, closed."""
    msg = pb.ImageAnnotations()
    for o in mask_polygons(mask):
        if o.label not in (CROP, LANE):
            continue
        pts = cv2.approxPolyDP(o.points.astype(np.float32).reshape(-1, 1, 2), 1.0, True)
        line = msg.points.add()
        line.timestamp.FromNanoseconds(ns)
        line.type = points_pb.PointsAnnotation.LINE_LOOP
        line.thickness = 2.0
        b, g, r = (c / 255.0 for c in PALETTE[o.label])
        line.outline_color.r, line.outline_color.g, line.outline_color.b = r, g, b
        line.outline_color.a = 1.0
        for x, y in pts.reshape(-1, 2):
            p = line.points.add()
            p.x, p.y = float(x) + 0.5, float(y) + 0.5  # Foxglove: pixel (u, v) spans u..u+1
    return msg
