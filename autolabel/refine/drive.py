"""Refining the poses of a whole drive: one search per frame, then smoothing along the drive.

Each frame's search box is `sigmas` standard deviations of its pose: the lateral from the
fix covariance (`horizontal_std_m`, else `lateral_std`) and the heading from `heading_std`.
A refined pose (the recorded one plus its correction) is then smoothed along each recording
by a weighted local parabola over `window` seconds of refined neighbours (a robot does not jump
sideways between frames); frames whose evidence is weak keep their recorded pose. The
measured roll and pitch of refined frames are smoothed the same way (`smoothed_attitude`).
The per-frame work is the pure function `refine_frame`, run in worker processes by the stage.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.errors import RefineError
from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import level_terrain, tilted
from autolabel.field.terrain import Terrain
from autolabel.refine.cues import Cue
from autolabel.refine.search import REFINED, PoseFit, SearchBox, refine_image
from autolabel.transform import Rigid

F64 = NDArray[np.float64]

LATERAL_STD = 0.03
"""Lateral standard deviation (m) of a pose whose fixes carry no covariance."""
HEADING_STD = math.radians(0.5)
"""Heading standard deviation (rad) of a pose: receivers rarely report one per fix."""
IMAGE_LATERAL_STD = 0.017
"""Standard deviation (m) of one frame's lateral offset from its image: measured on the demo
(learned cue) against the pose that best fits its true labels (docs/refine.md)."""
IMAGE_HEADING_STD = math.radians(0.57)
"""Standard deviation (rad) of one frame's heading from its image (measured likewise)."""


@dataclass(frozen=True, slots=True)
class DriveRefine:
    """How a drive's poses are refined; recorded in the project stage's parameters."""

    cue: str = "learned"
    lateral_std_m: float = LATERAL_STD
    heading_std_deg: float = math.degrees(HEADING_STD)
    sigmas: float = 3.0
    window_s: float = 3.0
    """Smoothing window along the drive, seconds (0: none)."""
    lateral_m: float | None = None
    """A fixed search half-width (m) instead of `sigmas` standard deviations."""
    heading_deg: float | None = None
    image_lateral_std_m: float = IMAGE_LATERAL_STD
    image_heading_std_deg: float = math.degrees(IMAGE_HEADING_STD)

    def fuse(
        self, horizontal_std: F64, lateral_factor: F64, heading_factor: F64
    ) -> tuple[F64, F64]:
        """Return the weights of the image's lateral and heading estimates against the drive's.

        The fused pose is the smoothed recorded one plus weight x (image - smoothed). The
        recorded pose's error is the fix's (`horizontal_std`, else `lateral_std_m`; heading
        `heading_std_deg`), independent from fix to fix, so smoothing divides its variance by
        the smoothing's factor; a given `--refine-range` is instead taken as `sigmas`
        standard deviations of an error smoothing cannot remove (a biased lever arm).
        """
        lat = np.where(np.isfinite(horizontal_std), horizontal_std, self.lateral_std_m)
        var_y = lat**2 * lateral_factor
        var_h = math.radians(self.heading_std_deg) ** 2 * heading_factor
        if self.lateral_m is not None:
            var_y = var_y + (self.lateral_m / self.sigmas) ** 2
        if self.heading_deg is not None:
            var_h = var_h + math.radians(self.heading_deg / self.sigmas) ** 2
        wy = var_y / (var_y + self.image_lateral_std_m**2)
        wh = var_h / (var_h + math.radians(self.image_heading_std_deg) ** 2)
        return np.asarray(wy, dtype=np.float64), np.asarray(wh, dtype=np.float64)

    def box(self, horizontal_std: float) -> SearchBox:
        """Return the search box of a frame whose fix has `horizontal_std` m (NaN: unknown)."""
        lat = self.lateral_std_m if not np.isfinite(horizontal_std) else float(horizontal_std)
        a = self.lateral_m if self.lateral_m is not None else self.sigmas * max(lat, 0.005)
        b = self.heading_deg if self.heading_deg is not None else self.sigmas * self.heading_std_deg
        return SearchBox(a, math.radians(b))

    def to_dict(self) -> dict[str, Any]:
        """Return the settings as the manifest records them."""
        return asdict(self)

    def search_dict(self) -> dict[str, Any]:
        """Return the settings one frame's search depends on (not the drive's fusion)."""
        fusion = ("window_s", "image_lateral_std_m", "image_heading_std_deg")
        return {k: v for k, v in asdict(self).items() if k not in fusion}


class RefineTask(NamedTuple):
    """One frame's refinement: its image, recorded pose (m, rad) and fix uncertainty."""

    row: int
    image: Path
    frame_id: str
    pose: tuple[float, float, float, float, float]
    """x, y, yaw, roll, pitch in the dataset's local frame."""
    horizontal_std: float
    terrain: Terrain | None = None
    """The ground ahead (`stages.grounds`: local axes); None: the plane."""


def refine_frame(
    camera: CameraModel,
    mount: Rigid,
    fmap: FieldMap,
    params: dict[str, Any],
    settings: DriveRefine,
    task: RefineTask,
) -> PoseFit:
    """Return one frame's pose correction (a pure function of its image and pose)."""
    x, y, yaw, roll, pitch = task.pose
    ground = fmap.ground(
        x,
        y,
        yaw,
        geometry=params["geometry"],
        extent=params["extent_m"],
        window=params["window_m"],
    )
    T_ground_level = ground.T_ground_base
    attitude = (roll, pitch) if params["attitude"] else None
    terrain, tilt = tilted(T_ground_level, task.terrain, yaw, attitude)
    level = tilt @ mount if tilt is not None else mount
    image = cv2.imread(str(task.image), cv2.IMREAD_COLOR)
    if image is None:
        raise RefineError(f"{task.image}: cannot decode the frame; re-run 'autolabel extract'")
    cue = Cue.parse(settings.cue)
    plant = None
    if cue.masks is not None:
        plant = cue.mask_image(task.frame_id, (camera.width, camera.height))
    box = settings.box(task.horizontal_std)
    bgr = np.asarray(image, dtype=np.uint8)
    terrain = level_terrain(terrain, T_ground_level)
    labeller = ground.labeller
    return refine_image(bgr, camera, level, T_ground_level, labeller, cue, box, plant, terrain)


_WORKER: dict[str, Any] = {}


def init_worker(
    camera: CameraModel,
    mount: Rigid,
    fmap: FieldMap,
    params: dict[str, Any],
    settings: DriveRefine,
) -> None:
    """Hold what every frame's refinement shares (a worker process's initializer)."""
    cv2.setNumThreads(1)
    _WORKER.update(camera=camera, mount=mount, field=fmap, params=params, settings=settings)


def run_worker(task: RefineTask) -> tuple[int, PoseFit]:
    """Refine one frame in a worker set up by `init_worker`."""
    w = _WORKER
    fit = refine_frame(w["camera"], w["mount"], w["field"], w["params"], w["settings"], task)
    return task.row, fit


def smooth_along(
    t: F64, group: list[str], values: F64, ok: NDArray[np.bool_], window: float
) -> tuple[F64, F64]:
    """Return `values` smoothed by a local parabola over `window` s of ok neighbours per group.

    Also returns each value's variance factor: the smoothed value's variance over one
    value's, for independent errors (1 where not smoothed). Frames that are not ok keep
    their value; an ok frame with fewer than four ok neighbours keeps its own.
    """
    out = values.copy()
    factor = np.ones_like(values)
    if window <= 0:
        return out, factor
    groups = np.asarray(group, dtype=object)
    for g in set(group):
        idx = np.flatnonzero((groups == g) & ok)
        if len(idx) < 3:
            continue
        tt, vv = t[idx], values[idx]
        for j, i in enumerate(idx):
            near = np.abs(tt - tt[j]) <= 0.5 * window
            if near.sum() < 4:
                continue
            dt = (tt[near] - tt[j]) / window
            w = 1.0 - (2.0 * dt) ** 2 + 1e-3  # Epanechnikov weights
            a = np.stack([np.ones_like(dt), dt, dt * dt], axis=1) * w[:, None]
            row = np.linalg.pinv(a)[0] * w  # the fit's value at dt = 0 is row @ values
            out[i] = row @ vv[near]
            factor[i] = row @ row
    return out, factor


def smoothed_corrections(
    t: F64,
    group: list[str],
    lateral: F64,
    heading: F64,
    fits: list[PoseFit | None],
    settings: DriveRefine,
    horizontal_std: F64,
) -> tuple[F64, F64]:
    """Return per-frame (lateral m, heading rad) corrections: the drive's and the image's.

    The recorded row-relative poses of every frame on the map are smoothed along the drive
    first (their errors are independent from fix to fix, a robot does not jump sideways);
    each refined frame's image estimate is then fused with its smoothed pose by inverse
    variance (`DriveRefine.fuse`). Frames not refined keep their recorded pose.

    Args:
        t: Frame times, s.
        group: Recording of each frame (smoothing never crosses recordings).
        lateral: Recorded row-relative lateral offsets, m (NaN off the map).
        heading: Recorded heading errors, rad.
        fits: Each frame's search result (None: not refined).
        settings: The refinement's settings (window, standard deviations).
        horizontal_std: Each fix's horizontal standard deviation, m (NaN: unknown).
    """
    dy = np.array([f.lateral if f is not None else 0.0 for f in fits])
    dh = np.array([f.heading if f is not None else 0.0 for f in fits])
    ok = np.array([f is not None and f.status == REFINED for f in fits], dtype=bool)
    on_map = np.isfinite(lateral) & np.isfinite(heading)
    ok &= on_map
    base_y, base_h = np.nan_to_num(lateral), np.nan_to_num(heading)
    sy, fy = smooth_along(t, group, base_y, on_map, settings.window_s)
    sh, fh = smooth_along(t, group, base_h, on_map, settings.window_s)
    wy, wh = settings.fuse(horizontal_std, fy, fh)
    ry = sy + wy * (base_y + dy - sy)
    rh = sh + wh * (base_h + dh - sh)
    return np.where(ok, ry - base_y, 0.0), np.where(ok, rh - base_h, 0.0)


def smoothed_attitude(
    t: F64,
    group: list[str],
    roll: F64,
    pitch: F64,
    fits: list[PoseFit | None],
    settings: DriveRefine,
) -> tuple[F64, F64]:
    """Return per-frame (roll, pitch) corrections (rad): the measured attitude smoothed.

    The receiver's roll and pitch errors are independent from message to message while the
    robot's attitude changes smoothly, so each is smoothed along the drive like the
    row-relative pose (`smooth_along`, `settings.window_s`). One frame's image fixes pitch
    and roll no better than the receiver (docs/refine.md), so the image is not used.
    Only refined frames change (weak or at-limit frames keep their attitude exactly);
    NaN (unmeasured) attitudes are neither used nor changed.

    Args:
        t: Frame times, s.
        group: Recording of each frame (smoothing never crosses recordings).
        roll: Measured roll of each frame, rad (NaN: none).
        pitch: Measured pitch, rad.
        fits: Each frame's search result (None: not refined).
        settings: The refinement's settings (window).
    """
    ok = np.array([f is not None and f.status == REFINED for f in fits], dtype=bool)
    out = []
    for values in (roll, pitch):
        measured = np.isfinite(values)
        smooth, _ = smooth_along(t, group, np.nan_to_num(values), measured, settings.window_s)
        out.append(np.where(ok & measured, smooth - np.nan_to_num(values), 0.0))
    return out[0], out[1]


def corrected(x: float, y: float, yaw: float, dy: float, dh: float) -> tuple[float, float, float]:
    """Return the local-frame pose of a base moved `dy` m to its left and turned `dh` rad."""
    return x - dy * math.sin(yaw), y + dy * math.cos(yaw), yaw + dh
