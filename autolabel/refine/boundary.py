"""Where the image may redraw the projected labels: the band around crop/lane boundaries.

`--boundary image` relabels only pixels near a projected crop/lane boundary, the band given
on the ground (`Boundary.band_m`), so it narrows with distance in the image. The band is
found on a working grid (`SampleGrid`, about `WORK_PIXELS` block means over the image): a
crop or lane pixel is in it when the ground point `band_m` to its left or right (across the
robot's heading, which is along the rows it follows) carries the other of the two labels.
Two label lookups a frame more; background and row ends are never part of it.

The grid also gives each pixel its distance ahead of the base, for the per-row widths.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.errors import ProjectError
from autolabel.field.ground import CROP, LANE, GroundLabeller
from autolabel.refine.agreement import SampleGrid, level_points
from autolabel.refine.cues import Cue
from autolabel.transform import Rigid

MODES = ("strips", "image")
"""`--boundary`: the projected strips as they are, or their crop/lane edges drawn by the image."""
UNCERTAIN = ("keep", "ignore")
"""`--boundary-uncertain`: band pixels the image is unsure of keep their decision, or are 255."""
FAR_FIELD = ("background", "ignore")
"""`--far-field`: the rows' corridor beyond the extent is background (the paper's) or 255."""
DEFAULT_BAND = 0.15
"""Half-width (m, on the ground) of the band the image may relabel."""
WORK_PIXELS = 40_000
"""Nodes of the working grid the image is read on: 8 px blocks of a 1920x1200 frame, 3 px of
a 640x480 one; finer grids cost more and scored no better (docs/project.md)."""
BAND_SHARE = 0.4
"""The band may take at most this share of the narrower of crop width and lane width on each
side, so every row and every lane keeps a core the image never touches (their topology)."""


@dataclass(frozen=True, slots=True)
class Boundary:
    """How crop/lane boundaries are drawn: `strips` (projected) or `image` (redrawn)."""

    mode: str = "strips"
    band_m: float = DEFAULT_BAND
    cue: str = "learned"
    uncertain: str = "keep"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ProjectError(f"--boundary {self.mode!r}: give one of {', '.join(MODES)}")
        if self.uncertain not in UNCERTAIN:
            raise ProjectError(
                f"--boundary-uncertain {self.uncertain!r}: give one of {', '.join(UNCERTAIN)}"
            )
        if not (math.isfinite(self.band_m) and self.band_m > 0):
            raise ProjectError(f"--boundary-band {self.band_m:g}: give a width > 0 m")
        Cue.parse(self.cue)

    @property
    def image(self) -> bool:
        """True when the image draws the boundaries."""
        return self.mode == "image"

    def to_dict(self) -> dict[str, float | str]:
        """Return the options as the manifest records them (only the image mode is recorded)."""
        return asdict(self)

    def fitted(self, crop_width: float, lane_width: float) -> float:
        """Return the band half-width (m) for rows of these widths: at most `BAND_SHARE`."""
        return min(self.band_m, BAND_SHARE * min(crop_width, lane_width))


def work_grid(camera: CameraModel, pixels: int = WORK_PIXELS) -> SampleGrid:
    """Return the camera's working grid: block means of about `pixels` pixels in all."""
    return SampleGrid.of(camera, samples=min(pixels, int(camera.width) * int(camera.height)))


@dataclass(frozen=True, slots=True)
class FrameBand:
    """One frame's projected labels on the working grid, and its band, as (h, w) images."""

    labels: NDArray[np.uint8]
    """The strips' label ids at the grid's pixels (0 where the lens or the ground is not)."""
    band: NDArray[np.bool_]
    """Crop or lane pixels within the band of a crop/lane boundary."""
    ahead: NDArray[np.float32]
    """Ground distance (m) ahead of the base along its heading; NaN off the ground."""
    stride: int
    """Full-resolution pixels per grid node along each axis."""


def frame_band(
    grid: SampleGrid,
    T_ground_camera: Rigid,
    T_ground_base: Rigid,
    labeller: GroundLabeller,
    band_m: float,
) -> FrameBand:
    """Return a frame's labels, band and look-ahead on the working grid.

    Args:
        grid: The working grid (`work_grid`).
        T_ground_camera: The camera in the ground frame (z = 0 the ground).
        T_ground_base: The base in the ground frame: its heading sets "across the rows".
        labeller: The frame's ground labeller.
        band_m: The band's half-width on the ground, m.
    """
    h, w = grid.shape
    pts = level_points(grid.rays, T_ground_camera)
    ok = np.isfinite(pts[:, 0])
    index, pts = grid.index[ok], pts[ok]
    R, t = T_ground_base.rotation, T_ground_base.translation
    theta = math.atan2(R[1, 0], R[0, 0])
    fwd = np.array([math.cos(theta), math.sin(theta)])
    left = np.array([-fwd[1], fwd[0]]) * band_m
    here = labeller.label(pts)
    near = np.zeros(len(pts), dtype=np.bool_)
    ours = (here == CROP) | (here == LANE)
    for shift in (left, -left):
        there = labeller.label(pts + shift)
        near |= ours & ((there == CROP) | (there == LANE)) & (there != here)
    labels = np.zeros(h * w, dtype=np.uint8)
    labels[index] = here
    band = np.zeros(h * w, dtype=np.bool_)
    band[index] = near
    ahead = np.full(h * w, np.nan, dtype=np.float32)
    ahead[index] = (pts - t[:2]) @ fwd
    return FrameBand(labels.reshape(h, w), band.reshape(h, w), ahead.reshape(h, w), grid.stride)
