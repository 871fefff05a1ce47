"""Canopy height and crop width from many frames' crop evidence, the mount held fixed.

A standing crop shows in the image where a flat strip cannot put it: the rows beside the
robot show their near side from its foot up, and every row's top comes nearer the camera,
so the canopy height H and the crop width W are both told apart by the rows' edges (the near
edge of a side row fixes W, the rows' other edges fix H). Each frame's rays, at the
calibrated mount and the frame's recorded pose in its row frame, are labelled for candidate
(H, W) by `refine.canopy_model` (a mound or a box over each row, standing on the frame's
ground: the plane, or its terrain) and scored by the agreement
(`refine.agreement`) with the frame's evidence; the evidence (`refine.cues`, unsmoothed) is
fitted on the confident interiors of the flat strips (crop `margin` narrower, lane `margin`
clear), then again around the first estimate.

The search: a grid over H in [0, `H_MAX`] and W in `WIDTHS` times the map's width, then a
trust-region climb on a quadratic model (`refine.quadratic`, halving steps) of the mean
agreement over the frames. Each row of the field seen in `min_frames` frames is climbed
alone: its H and W move while the other rows stand at the drive's estimate (a taller row
hides its neighbours, so the rows' parts of the agreement are not independent). The
camera's height can be fitted with them (`camera_height`); by default the mount stays at
the value given (see docs/refine.md for why). The uncertainty is the block jackknife of the
mount's (`refine.calibrate`) on a last design of `STEP` half-widths: its quadratic maximum
with each of 8 stretches of the drive left out, free to extrapolate 4 half-widths (so a flat
field's estimate, clipped at 0, still has a spread), and `SYSTEMATIC` in quadrature
(`refine.canopy_error`). With the camera's height held, the last design is also scored with
the camera `LIFT` lower and higher: how far the estimate moves per metre of camera height
(`canopy_error.held_sensitivity`), which a stated error of the height turns into the part of
the uncertainty the frames cannot show.

Long because the scored frames (`_Scores`: evidence, batched candidate labels) and the
climbs over them (the drive's, each row's) change together.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from autolabel.errors import RefineError
from autolabel.field.ground import CROP, LANE
from autolabel.field.terrain import Terrain
from autolabel.refine.agreement import SampleGrid, agreement
from autolabel.refine.calibrate import MIN_FRAMES, _left_out
from autolabel.refine.canopy_error import LIFT, CanopyEstimate, estimate, held_sensitivity
from autolabel.refine.canopy_model import RowRays
from autolabel.refine.cues import F32, Cue, evidence
from autolabel.refine.quadratic import design, place, quadratic_max
from autolabel.refine.search import MIN_PIXELS, MIN_SEPARATION
from autolabel.transform import Rigid

F64 = NDArray[np.float64]

H_MAX = 0.6
"""Tallest canopy searched, m (and at most the camera's height less 10 cm)."""
WIDTHS = (0.5, 1.5)
"""Crop widths searched, as fractions of the map's crop width (at most 95 % of the spacing)."""
GRID = (13, 11)
"""Heights and widths of the first grid over the search box."""
STEP = (0.02, 0.02, 0.01)
"""Half-widths (m) in H, W and the camera height of the design that gives the estimate and
its jackknife (and of the climbs' first designs: twice them)."""
ROW_ROUNDS = 5
"""Rounds of each row's climb from the drive's estimate (from 8 cm steps: it may move 15 cm)."""
DZ_MAX = 0.1
"""Largest change of the camera's height searched, m."""
MARGIN = 0.15
"""Distance (m) of the evidence's crop and lane interiors from the strips' edges."""


@dataclass(frozen=True, slots=True)
class CanopyFrame:
    """One frame for the canopy fit: its coarse image and its rays in its row frame."""

    image: NDArray[np.uint8]
    rays: RowRays
    pixels: NDArray[np.intp]
    """(N,) flat coarse-image index of each ray."""
    row_ids: tuple[int, ...]
    """Field row id of each relative row -n .. n (-1: none)."""
    plant_mask: F32 | None = None


@dataclass(frozen=True, slots=True)
class CanopyFit:
    """The drive's canopy estimate, each row's seen in enough frames, and the agreements."""

    shape: str
    drive: CanopyEstimate
    rows: dict[int, CanopyEstimate]
    score_flat: float
    """Mean agreement of flat strips of the map's width (bits/pixel)."""
    score_after: float
    used: tuple[int, ...]


def row_rays(
    grid: SampleGrid,
    T_row_camera: Rigid,
    spacing: float,
    rows_each_side: int,
    extent: float,
    curvature: float = 0.0,
    terrain: Terrain | None = None,
) -> tuple[RowRays, NDArray[np.intp]]:
    """Return a frame's rays in its row frame and their coarse pixels.

    Only rays that can meet a labelled row's volume or ground are kept: they come down to
    the tallest canopy searched (over the highest ground of the `terrain` there) inside the
    look-ahead and the rows labelled (others are background for every candidate, and add 0
    to every agreement).
    """
    dirs = grid.rays @ T_row_camera.rotation.T
    o = T_row_camera.translation
    reach = (rows_each_side + 1) * spacing
    level = min(H_MAX, o[2] - 0.1)
    if terrain is not None:
        gx, gy = np.meshgrid(np.linspace(0, extent + 0.1, 24), np.linspace(-reach, reach, 9))
        level = min(H_MAX + max(0.0, float(terrain.height_at(gx, gy).max())), o[2] - 0.1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = np.where(dirs[:, 2] < -1e-6, (level - o[2]) / dirs[:, 2], np.nan)
    x, y = o[0] + t_top * dirs[:, 0], o[1] + t_top * dirs[:, 1]
    bend = 0.5 * curvature * x * x
    keep = (x <= extent + 0.1) & (np.abs(y - bend) <= reach)
    kept = dirs[keep].astype(np.float32)
    rays = RowRays(o.copy(), kept, spacing, rows_each_side, extent, curvature, terrain)
    return rays, grid.index[keep]


class _Scores:
    """The frames' evidence and their agreement under candidate canopies."""

    def __init__(self, frames: Sequence[CanopyFrame], cue: Cue, shape: tuple[int, int], kind: str):
        self.frames, self.cue, self.shape, self.kind = frames, cue, shape, kind
        self.evidence: list[F32 | None] = [None] * len(frames)

    def fit_evidence(self, x: F64, margin: float) -> list[int]:
        """Fit each frame's evidence on the interiors around canopy x; return the usable frames."""
        used = []
        size = self.shape[0] * self.shape[1]
        h, w = np.full(2, x[0]), np.array([x[1] - 2 * margin, x[1] + 2 * margin])
        for k, f in enumerate(self.frames):
            lab, _ = _raised(f.rays, float(x[2])).labels(h, w, self.kind)
            crop, lane = np.zeros(size, bool), np.zeros(size, bool)
            crop[f.pixels] = lab[0] == CROP
            lane[f.pixels] = lab[1] == LANE
            self.evidence[k] = None
            if min(crop.sum(), lane.sum()) < MIN_PIXELS:
                continue
            crop_, lane_ = crop.reshape(self.shape), lane.reshape(self.shape)
            ev = evidence(f.image, self.cue, crop_, lane_, f.plant_mask, smooth=0.0)
            if ev.separation >= MIN_SEPARATION:
                self.evidence[k] = ev.score.reshape(-1)[f.pixels]
                used.append(k)
        return used

    def frame_scores(
        self,
        cands: F64,
        frames: Sequence[int],
        cols: Sequence[int] | None = None,
        base: F64 | None = None,
    ) -> F64:
        """Return (F, M) agreements of candidates (H, W, dz).

        A candidate is a canopy height, a crop width and a change of the camera height, m.
        With `cols` (one relative row index 0 .. 2n per frame), only that row of each frame
        takes the candidates' H and W; the others stand at `base`'s.
        """
        out = np.zeros((len(frames), len(cands)))
        lifts, which = np.unique(cands[:, 2], return_inverse=True)
        for row, k in enumerate(frames):
            f, e = self.frames[k], self.evidence[k]
            assert e is not None
            heights, widths = cands[:, 0], cands[:, 1]
            if cols is not None and base is not None:
                r = 2 * f.rays.rows_each_side + 3
                heights = np.repeat(np.full((1, r), base[0]), len(cands), axis=0)
                widths = np.repeat(np.full((1, r), base[1]), len(cands), axis=0)
                heights[:, cols[row] + 1], widths[:, cols[row] + 1] = cands[:, 0], cands[:, 1]
            labels = np.empty((len(cands), len(f.pixels)), np.uint8)
            for j, dz in enumerate(lifts):
                sel = which == j
                rays = _raised(f.rays, float(dz))
                labels[sel] = rays.labels(heights[sel], widths[sel], self.kind)[0]
            out[row] = agreement(labels, e)
        return out


def _raised(rays: RowRays, dz: float) -> RowRays:
    """Return the rays of a camera `dz` m higher."""
    if dz == 0.0:
        return rays
    return replace(rays, origin=rays.origin + np.array([0.0, 0.0, dz]))


def _climb(
    score: Callable[[F64], F64],
    start: F64,
    free: NDArray[np.intp],
    bounds: tuple[F64, F64],
    rounds: int,
    step: F64,
    lift: bool = False,
) -> tuple[F64, list[F64], F64 | None]:
    """Climb a quadratic model of `score` (candidates (M, 3) -> (F, M)) from `start`.

    Only the `free` parameters move, by a central composite design of half-widths `step`
    (halved each round) kept inside `bounds`. A last design of half-widths `STEP` around
    the result gives the estimate (its fitted maximum) and the jackknife's: the maxima with
    each stretch of the frames left out. Label changes of a few millimetres are below the
    coarse grid's resolution, so the last design is not shrunk with the climb. With `lift`
    (the camera's height held), the last design is scored again with the camera `LIFT`
    lower and higher, and the third value is the estimate's change per metre of camera
    height (`held_sensitivity`; else None).
    """
    unit = design(len(free))
    lower, upper = bounds[0][free], bounds[1][free]

    def centred(x: F64, h: F64) -> F64:
        c = x.copy()
        c[free] = np.clip(x[free], lower + h, upper - h)  # every design point valid
        return c

    x, h = start.copy(), step[free].copy()
    for _ in range(rounds):
        centre = centred(x, h)
        per_frame = score(np.stack([place(centre, free, u * h) for u in unit]))
        x = place(centre, free, h * quadratic_max(unit, per_frame.mean(axis=0)))
        h = 0.5 * h
    h = np.asarray(STEP)[free]
    centre = centred(x, h)
    cands = np.stack([place(centre, free, u * h) for u in unit])
    lifts = (-LIFT, LIFT) if lift else ()
    scored = score(np.vstack([cands, *(cands + np.array([0.0, 0.0, d]) for d in lifts)]))
    per_frame = scored[:, : len(unit)]
    jack = [
        place(centre, free, h * quadratic_max(unit, per_frame[keep].mean(0), limit=4.0))
        for keep in _left_out(len(per_frame))
    ]
    best = place(centre, free, h * quadratic_max(unit, per_frame.mean(axis=0)))
    if not lift:
        return best, jack, None
    levels = scored.mean(axis=0).reshape(3, len(unit))[[1, 0, 2]]  # lower, held, higher
    return best, jack, place(np.zeros(3), free, h * held_sensitivity(unit, levels) / LIFT)


def fit_canopy(
    grid: SampleGrid,
    frames: Sequence[CanopyFrame],
    cue: Cue,
    width: float,
    *,
    shape: str = "mound",
    camera_height: bool = False,
    margin: float = MARGIN,
    min_frames: int = MIN_FRAMES,
    advance: Callable[[int], None] | None = None,
    start: tuple[float, float] | None = None,
    rows: bool = True,
    row_height: bool = True,
    sensitivity: bool = True,
) -> CanopyFit:
    """Return the canopy height and crop width that best explain the frames' evidence.

    Args:
        grid: The camera's sample grid (its coarse image shape).
        frames: The frames, their rays at the calibrated mount (`row_rays`), in drive order.
        cue: Which evidence.
        width: The field map's crop width, m: the flat strips the evidence starts from.
        shape: The canopy's cross-section, `mound` or `box` (`refine.canopy_model`).
        camera_height: Fit the camera's height with them (a mount fitted to flat strips
            takes up part of a tall canopy in its height); else hold it.
        margin: Distance of the evidence's interiors from the strips' edges, m.
        min_frames: Frames showing crop and lane apart that the drive, and each row, needs.
        advance: Progress callback: one unit per step of ten.
        start: (H, W) to climb from (a fit at a nearby mount's) instead of the first grid.
        rows: Also fit each row alone (else `rows` is empty).
        row_height: Each row's fit moves its height too (else only its width, the height
            held at the drive's).
        sensitivity: With the camera's height held, measure each estimate's change per
            metre of it (`CanopyEstimate.height_dz`, `width_dz`; else 0): the last designs
            are scored at two more camera heights.

    Raises:
        RefineError: when too few frames show the crop and lane apart.
    """
    step = advance or (lambda n: None)
    if not frames:
        raise RefineError("canopy fit: no frames")
    scores = _Scores(frames, cue, grid.shape, shape)
    x = np.array([0.0, width, 0.0])
    used = scores.fit_evidence(x, margin)
    step(1)
    if len(used) < min_frames:
        raise RefineError(
            f"canopy fit: only {len(used)} of {len(frames)} frames show crop and lane apart "
            f"with cue {cue} (need {min_frames}); give more frames or another --cue"
        )
    spacing = frames[0].rays.spacing
    top = min(H_MAX, min(float(f.rays.origin[2]) for f in frames) - 0.1 - DZ_MAX)
    bounds = (
        np.array([0.0, WIDTHS[0] * width, -DZ_MAX]),
        np.array([top, min(WIDTHS[1] * width, 0.95 * spacing), DZ_MAX]),
    )
    if start is None:
        hs, ws = (np.linspace(bounds[0][i], bounds[1][i], GRID[i]) for i in range(2))
        hw = np.stack(np.meshgrid(hs, ws, indexing="ij"), axis=-1).reshape(-1, 2)
        cands = np.hstack([hw, np.zeros((len(hw), 1))])
        x = cands[int(np.argmax(scores.frame_scores(cands, used).mean(axis=0)))]
    else:
        x = np.clip(np.array([start[0], start[1], 0.0]), bounds[0], bounds[1])
    step(3)
    free = np.arange(3 if camera_height else 2)
    first = np.asarray(STEP)
    x, _, _ = _climb(lambda c: scores.frame_scores(c, used), x, free, bounds, 4, 2 * first)
    again = scores.fit_evidence(x, margin)
    used = [k for k in used if k in again] or again
    step(2)
    lift = sensitivity and not camera_height
    x, jack, dxdz = _climb(lambda c: scores.frame_scores(c, used), x, free, bounds, 2, first, lift)
    flat, after = scores.frame_scores(np.array([[0.0, width, 0.0], x]), used).mean(axis=0)
    drive = estimate(x, jack, len(used), dxdz)
    step(2)
    free_row = np.arange(2) if row_height else np.array([1])
    fits = _row_fits(scores, used, x, bounds, first, min_frames, free_row, lift) if rows else {}
    step(2)
    return CanopyFit(shape, drive, fits, float(flat), float(after), tuple(used))


def _row_fits(
    scores: _Scores,
    used: Sequence[int],
    start: F64,
    bounds: tuple[F64, F64],
    step: F64,
    min_frames: int,
    free: NDArray[np.intp],
    lift: bool,
) -> dict[int, CanopyEstimate]:
    """Return each field row's (H, W), climbed on its own part of the agreement (dz held).

    `free`: which of H, W move (0, 1); `lift`: measure their sensitivity to the camera height
    (the other rows held at `start`'s).
    """
    seen: dict[int, list[tuple[int, int]]] = {}
    for k in used:
        f = scores.frames[k]
        for j, rid in enumerate(f.row_ids):
            if rid >= 0:
                seen.setdefault(rid, []).append((k, j))
    out: dict[int, CanopyEstimate] = {}
    for rid, where in sorted(seen.items()):
        if len(where) < min_frames:
            continue
        frames = [k for k, _ in where]
        cols = [j for _, j in where]

        def score(c: F64, frames: list[int] = frames, cols: list[int] = cols) -> F64:
            return scores.frame_scores(c, frames, cols, start)

        x, jack, dxdz = _climb(score, start, free, bounds, ROW_ROUNDS, 4 * step, lift)
        out[rid] = estimate(x, jack, len(frames), dxdz)
    return out
