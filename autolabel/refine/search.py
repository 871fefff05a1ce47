"""Per-frame pose refinement: the lateral offset and heading that best fit the frame's evidence.

The search runs over corrections of the planar base pose within a box the pose's uncertainty
allows (`SearchBox`): a grid over the whole box, two finer grids around the best, then a
parabola through the best and its neighbours on each axis. The evidence is fitted on the
pixels whose label is the same at the centre and every corner of the box (the confident
interior: whatever the true pose in the box, they are crop, or lane), and, for the learned
cue, fitted again on the interior around the refined pose before a second search.

Long because the search's grids (whole box on a pixel subsample, finer ones, the parabola)
and the frame they score (`FrameGround`, its confident interior) change together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.field.ground import CROP, LANE, GroundLabeller
from autolabel.field.terrain import Terrain
from autolabel.refine.agreement import (
    SampleGrid,
    agreement,
    candidate_labels,
    fast_labeller,
    level_points,
)
from autolabel.refine.cues import F32, Cue, Evidence, evidence
from autolabel.transform import Rigid

F64 = NDArray[np.float64]

REFINED, WEAK, AT_LIMIT = "refined", "weak_evidence", "at_limit"
"""`PoseFit.status`: corrected; left unchanged for weak evidence, or an optimum at the box edge."""
MIN_SEPARATION = 0.15
"""Bhattacharyya distance below which a cue does not separate crop from lane."""
MIN_PIXELS = 50
"""Labelled coarse pixels (crop and lane interiors each) a frame needs to be refined."""
INTERIOR = 0.5
"""The confident interior is labelled alike over this fraction of the search box."""
COARSE_EVERY = 4
"""The whole-box grid of a search scores every so many of the frame's pixels: it only has to
find the optimum's neighbourhood, which the finer grids then score on every pixel."""


@dataclass(frozen=True, slots=True)
class SearchBox:
    """Half-widths of the correction search: lateral (m) and heading (rad)."""

    lateral: float = 0.25
    heading: float = math.radians(6.0)
    steps: int = 9
    """Grid points per axis of the first, whole-box grid."""

    @classmethod
    def of_uncertainty(
        cls, lateral_std: float, heading_std: float, sigmas: float = 3.0
    ) -> SearchBox:
        """Return the box of `sigmas` standard deviations of a pose (m, rad)."""
        return cls(sigmas * lateral_std, sigmas * heading_std)


@dataclass(frozen=True, slots=True)
class FrameGround:
    """One frame as the search sees it: the grid pixels that may be labelled, and the ground."""

    pixels: NDArray[np.intp]
    """(N,) flat coarse-image indices of the pixels some pose in the box labels."""
    points: F64
    """(N, 2) their ground hits in the level base frame."""
    T_ground_level: Rigid
    """The planar base pose in the labeller's ground frame."""
    labeller: GroundLabeller

    @classmethod
    def of(
        cls,
        grid: SampleGrid,
        T_level_camera: Rigid,
        T_ground_level: Rigid,
        labeller: GroundLabeller,
        box: SearchBox,
        terrain: Terrain | None = None,
    ) -> FrameGround:
        """Return a frame's ground, keeping the pixels labelled at the box's centre or corners.

        Args:
            grid: The camera's sample grid.
            T_level_camera: The camera in the level base frame (attitude @ mount).
            T_ground_level: The planar base pose in the labeller's ground frame.
            labeller: The frame's ground labeller.
            box: The search box (pixels no pose of it can label are dropped).
            terrain: The ground surface in the level base frame (None: the plane). The rays
                meet it at the given pose; the candidates move the hits.
        """
        points = level_points(grid.rays, T_level_camera, terrain)
        hit = np.isfinite(points[:, 0])
        fast = fast_labeller(labeller)
        whole = cls(grid.index[hit], points[hit], T_ground_level, fast)
        dy, dh = _corners(box.lateral, box.heading)
        keep = (whole.labels(dy, dh) > 0).any(axis=0)
        return cls(whole.pixels[keep], whole.points[keep], T_ground_level, fast)

    def labels(self, lateral: F64, heading: F64) -> NDArray[np.uint8]:
        """Return (M, N) labels under M corrections (m, rad)."""
        return candidate_labels(self.points, self.T_ground_level, self.labeller, lateral, heading)

    def image_of(self, values: NDArray[np.bool_], shape: tuple[int, int]) -> NDArray[np.bool_]:
        """Return an (h, w) image with `values` (N,) at this frame's pixels, False elsewhere."""
        out = np.zeros(shape[0] * shape[1], dtype=np.bool_)
        out[self.pixels] = values
        return out.reshape(shape)


@dataclass(frozen=True, slots=True)
class PoseFit:
    """The correction of one frame's pose and what the evidence said about it."""

    lateral: float
    """Move the base this far to its left, m (0 unless refined)."""
    heading: float
    """Turn it this much to the left, rad (0 unless refined)."""
    score_before: float
    """Agreement at the given pose."""
    score_after: float
    """Agreement at the refined pose (the given one's unless refined)."""
    separation: float
    """Bhattacharyya distance of the cue over the crop and lane interiors."""
    status: str


def interior(
    ground: FrameGround, grid: SampleGrid, box: SearchBox, centre: tuple[float, float] = (0, 0)
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Return (h, w) crop and lane pixels labelled alike over the core of the box.

    The core is `INTERIOR` of the box (its centre, corners and edge midpoints): the colour
    models tolerate some mislabelled pixels, and a whole box would leave few far ones.
    """
    dy, dh = _corners(INTERIOR * box.lateral, INTERIOR * box.heading)
    labels = ground.labels(dy + centre[0], dh + centre[1])
    crop = (labels == CROP).all(axis=0)
    lane = (labels == LANE).all(axis=0)
    return ground.image_of(crop, grid.shape), ground.image_of(lane, grid.shape)


def frame_evidence(
    image: NDArray[np.uint8],
    grid: SampleGrid,
    ground: FrameGround,
    cue: Cue,
    box: SearchBox,
    plant_mask: F32 | None = None,
    centre: tuple[float, float] = (0.0, 0.0),
) -> tuple[Evidence, int]:
    """Return a frame's evidence (coarse image) and the smaller of its two interiors' sizes."""
    crop, lane = interior(ground, grid, box, centre)
    return evidence(image, cue, crop, lane, plant_mask), int(min(crop.sum(), lane.sum()))


def grid_search(
    ground: FrameGround, e: F32, box: SearchBox, start: tuple[float, float] | None = None
) -> tuple[float, float, float]:
    """Return the correction (m, rad) maximising the agreement in the box, and its score.

    Without `start`: a `box.steps`-square grid over the whole box, scored on every
    `COARSE_EVERY`-th pixel (it only has to find the optimum's neighbourhood), then two
    5 x 5 grids at half the step around the best and a parabola on each axis, on every
    pixel. With `start` (a previous search's optimum), the whole-box grid is skipped and the
    5 x 5 grids start there at the whole-box grid's step.
    """
    a, b = box.lateral, box.heading
    n = max(3, box.steps)
    step_y, step_h = 2 * a / (n - 1), 2 * b / (n - 1)
    if start is None:
        dy, dh = _mesh(0.0, 0.0, a, b, n)
        k = int(np.nanargmax(_scores(ground, e, dy, dh, COARSE_EVERY)))
        start = (float(dy[k]), float(dh[k]))
    # The first 5 x 5 grid holds its centre: `best` is then scored on every pixel.
    best = (start[0], start[1], -math.inf)
    for _ in range(2):
        dy, dh = _mesh(best[0], best[1], step_y, step_h, 5)
        dy, dh = np.clip(dy, -a, a), np.clip(dh, -b, b)
        scores = _scores(ground, e, dy, dh)
        k = int(np.nanargmax(scores))
        if scores[k] >= best[2]:
            best = (float(dy[k]), float(dh[k]), float(scores[k]))
        step_y, step_h = step_y / 2, step_h / 2
    y = _parabola(ground, e, best, (step_y, 0.0), a)
    h = _parabola(ground, e, best, (0.0, step_h), b)
    score = float(_scores(ground, e, np.array([y]), np.array([h]))[0])
    if not score >= best[2]:
        return best
    return y, h, score


def refine_pose(
    image: NDArray[np.uint8],
    grid: SampleGrid,
    ground: FrameGround,
    cue: Cue,
    box: SearchBox,
    plant_mask: F32 | None = None,
    min_separation: float = MIN_SEPARATION,
) -> PoseFit:
    """Return the correction of one frame's pose that best fits its evidence.

    Args:
        image: (h, w, 3) coarse BGR image (`SampleGrid.coarse`).
        grid: The camera's sample grid.
        ground: The frame's ground at the given pose.
        cue: Which evidence.
        box: How far the pose may be wrong.
        plant_mask: (h, w) coarse plant mask, for the `masks` cue.
        min_separation: Leave the pose unchanged when the cue separates the classes less.
    """
    ev, pixels = frame_evidence(image, grid, ground, cue, box, plant_mask)
    e = ev.score.reshape(-1)[ground.pixels]
    before = float(_scores(ground, e, np.zeros(1), np.zeros(1))[0])
    if pixels < MIN_PIXELS or not ev.separation >= min_separation:
        return PoseFit(0.0, 0.0, before, before, ev.separation, WEAK)
    dy, dh, after = grid_search(ground, e, box)
    if cue.name == "learned":
        # Refit the colours on the interior around the refined pose, then search again.
        ev2, pixels2 = frame_evidence(image, grid, ground, cue, box, plant_mask, (dy, dh))
        if pixels2 >= MIN_PIXELS and ev2.separation >= min_separation:
            ev, e = ev2, ev2.score.reshape(-1)[ground.pixels]
            before = float(_scores(ground, e, np.zeros(1), np.zeros(1))[0])
            dy, dh, after = grid_search(ground, e, box, (dy, dh))
    if abs(dy) >= 0.98 * box.lateral or abs(dh) >= 0.98 * box.heading:
        return PoseFit(0.0, 0.0, before, before, ev.separation, AT_LIMIT)
    return PoseFit(dy, dh, before, after, ev.separation, REFINED)


def _corners(a: float, b: float) -> tuple[F64, F64]:
    """Return the centre, corners and edge midpoints of the box +- (a, b)."""
    dy = np.array([0.0, -a, -a, a, a, 0.0, 0.0, -a, a])
    dh = np.array([0.0, -b, b, -b, b, -b, b, 0.0, 0.0])
    return dy, dh


def _mesh(cy: float, ch: float, a: float, b: float, n: int) -> tuple[F64, F64]:
    """Return an n x n grid of corrections spanning centre +- (a, b), flattened."""
    y, h = np.meshgrid(np.linspace(cy - a, cy + a, n), np.linspace(ch - b, ch + b, n))
    return y.ravel(), h.ravel()


def _scores(ground: FrameGround, e: F32, dy: F64, dh: F64, every: int = 1) -> F64:
    """Return the agreement of corrections (m, rad), -inf where undefined.

    `every` > 1 scores only every so many of the frame's pixels (a coarser, cheaper grid).
    """
    if every > 1:
        sub = slice(None, None, every)
        ground = FrameGround(
            ground.pixels[sub], ground.points[sub], ground.T_ground_level, ground.labeller
        )
        e = e[sub]
    s = agreement(ground.labels(dy, dh), e)
    return np.where(np.isfinite(s), s, -np.inf)


def _parabola(
    ground: FrameGround,
    e: F32,
    best: tuple[float, float, float],
    step: tuple[float, float],
    limit: float,
) -> float:
    """Return the vertex of the parabola through the best and its two neighbours on one axis."""
    axis = 0 if step[0] else 1
    d = step[axis]
    dy = best[0] + np.array([-1.0, 1.0]) * step[0]
    dh = best[1] + np.array([-1.0, 1.0]) * step[1]
    lo, hi = _scores(ground, e, dy, dh)
    curve = lo + hi - 2 * best[2]
    x = best[axis]
    if not (np.isfinite(curve) and curve < 0):
        return x
    shift = 0.5 * d * (lo - hi) / curve
    return float(np.clip(x + np.clip(shift, -d, d), -limit, limit))


def refine_image(
    image: NDArray[np.uint8],
    camera: CameraModel,
    T_level_camera: Rigid,
    T_ground_level: Rigid,
    labeller: GroundLabeller,
    cue: Cue,
    box: SearchBox,
    plant_mask: F32 | None = None,
    terrain: Terrain | None = None,
) -> PoseFit:
    """Return the pose correction of one full-size BGR image (grid, ground and search).

    Args:
        image: (H, W, 3) BGR uint8 frame.
        camera: Its camera model.
        T_level_camera: The camera in the level base frame (attitude @ mount).
        T_ground_level: The planar base pose in the labeller's ground frame.
        labeller: The ground labeller.
        cue: Which evidence.
        box: How far the pose may be wrong.
        plant_mask: (H, W) plant mask in [0, 1], for the `masks` cue.
        terrain: The ground surface in the level base frame (None: the plane).
    """
    grid = grid_of(camera)
    ground = FrameGround.of(grid, T_level_camera, T_ground_level, labeller, box, terrain)
    mask = None if plant_mask is None else grid.coarse_float(plant_mask)
    return refine_pose(grid.coarse(image), grid, ground, cue, box, mask)


_GRIDS: dict[int, tuple[CameraModel, SampleGrid]] = {}


def grid_of(camera: CameraModel) -> SampleGrid:
    """Return the (cached) sample grid of a camera."""
    hit = _GRIDS.get(id(camera))
    if hit is not None and hit[0] is camera:
        return hit[1]
    grid = SampleGrid.of(camera)
    _GRIDS.clear()
    _GRIDS[id(camera)] = (camera, grid)
    return grid
