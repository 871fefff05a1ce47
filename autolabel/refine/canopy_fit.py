"""Canopy height and crop width from many frames' crop evidence, the mount held fixed.

A standing crop shows in the image where a flat strip cannot put it: the rows beside the
robot show their near side from its foot up, and every row's top comes nearer the camera,
so the canopy height H and the crop width W are both told apart by the rows' edges (the near
edge of a side row fixes W, the rows' other edges fix H). Each frame's rays, at the
calibrated mount and the frame's recorded pose in its row frame, are labelled for candidate
(H, W) by `refine.canopy_model` (a mound or a box over each row) and scored by the agreement
(`refine.agreement`) with the frame's evidence; the evidence (`refine.cues`, unsmoothed) is
fitted on the confident interiors of the flat strips (crop `margin` narrower, lane `margin`
clear), then again around the first estimate.

The search: a grid over H in [0, `H_MAX`] and W in `WIDTHS` times the map's width, then a
trust-region climb on a quadratic model (`refine.quadratic`, halving steps) of the mean
agreement over the frames. Per row of the field the agreement splits exactly into what each
row's crop pixels gain over lane (`row_gains`), so each row seen in `min_frames` frames is
climbed on its own part. The uncertainty is the block jackknife of the mount's
(`refine.calibrate`): the last round's quadratic maximum with each of 8 stretches of the drive
left out, free to extrapolate 4 half-widths (so a flat field's estimate, clipped at 0, still
has a spread).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.errors import RefineError
from autolabel.field.ground import CROP, LANE
from autolabel.refine.agreement import SampleGrid, agreement
from autolabel.refine.calibrate import MIN_FRAMES, _left_out
from autolabel.refine.canopy_model import RowRays
from autolabel.refine.cues import F32, Cue, evidence
from autolabel.refine.quadratic import design, quadratic_max
from autolabel.refine.search import MIN_PIXELS, MIN_SEPARATION
from autolabel.transform import Rigid

F64 = NDArray[np.float64]

H_MAX = 0.6
"""Tallest canopy searched, m (and at most the camera's height less 10 cm)."""
WIDTHS = (0.5, 1.5)
"""Crop widths searched, as fractions of the map's crop width (at most 95 % of the spacing)."""
GRID = (13, 11)
"""Heights and widths of the first grid over the search box."""
STEP = (0.02, 0.02)
"""First half-widths (m) of the climb's design in H and W."""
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
class CanopyEstimate:
    """A canopy height and crop width, with their standard errors (block jackknife)."""

    height: float
    height_se: float
    width: float
    width_se: float
    frames: int
    """Frames whose evidence went into it."""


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
) -> tuple[RowRays, NDArray[np.intp]]:
    """Return a frame's rays in its row frame and their coarse pixels.

    Only rays that can meet a labelled row's volume or ground are kept: they come down to
    the tallest canopy searched inside the look-ahead and the rows labelled (others are
    background for every candidate, and add 0 to every agreement).
    """
    dirs = grid.rays @ T_row_camera.rotation.T
    o = T_row_camera.translation
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = np.where(dirs[:, 2] < -1e-6, (min(H_MAX, o[2] - 0.1) - o[2]) / dirs[:, 2], np.nan)
    x, y = o[0] + t_top * dirs[:, 0], o[1] + t_top * dirs[:, 1]
    bend = 0.5 * curvature * x * x
    keep = (x <= extent + 0.1) & (np.abs(y - bend) <= (rows_each_side + 1) * spacing)
    kept = dirs[keep].astype(np.float32)
    return RowRays(o.copy(), kept, spacing, rows_each_side, extent, curvature), grid.index[keep]


def row_gains(labels: NDArray[np.uint8], rows: NDArray[np.int8], evidence: F32, n: int) -> F64:
    """Return (M, 2n + 1) what each relative row's crop pixels gain over lane, bits/pixel.

    The agreement of labels whose crop and lane together cover a fixed set of pixels is the
    lane agreement of that set plus these gains summed over the rows, so each row's part can
    be maximised alone.
    """
    e = np.clip(evidence.astype(np.float32), np.float32(0.02), np.float32(0.98))
    gain = np.log2(e / (1 - e))
    out = np.zeros((labels.shape[0], 2 * n + 1))
    for j, k in enumerate(range(-n, n + 1)):
        mask = ((labels == CROP) & (rows == k)).astype(np.float32)
        out[:, j] = mask @ gain
    return out / max(1, labels.shape[1])


class _Scores:
    """The frames' evidence and their agreement under candidate canopies."""

    def __init__(self, frames: Sequence[CanopyFrame], cue: Cue, shape: tuple[int, int], kind: str):
        self.frames, self.cue, self.shape, self.kind = frames, cue, shape, kind
        self.evidence: list[F32 | None] = [None] * len(frames)

    def fit_evidence(self, height: float, width: float, margin: float) -> list[int]:
        """Fit each frame's evidence on the interiors around (height, width); return the usable."""
        used = []
        size = self.shape[0] * self.shape[1]
        for k, f in enumerate(self.frames):
            lab, _ = f.rays.labels(
                np.array([height, height]),
                np.array([width - 2 * margin, width + 2 * margin]),
                self.kind,
            )
            crop, lane = np.zeros(size, bool), np.zeros(size, bool)
            crop[f.pixels] = lab[0] == CROP
            lane[f.pixels] = lab[1] == LANE
            self.evidence[k] = None
            if min(crop.sum(), lane.sum()) < MIN_PIXELS:
                continue
            ev = evidence(
                f.image,
                self.cue,
                crop.reshape(self.shape),
                lane.reshape(self.shape),
                f.plant_mask,
                smooth=0.0,
            )
            if ev.separation >= MIN_SEPARATION:
                self.evidence[k] = ev.score.reshape(-1)[f.pixels]
                used.append(k)
        return used

    def frame_scores(self, cands: F64, frames: Sequence[int]) -> tuple[F64, list[F64]]:
        """Return (F, M) agreements and each frame's (M, 2n + 1) row gains of (H, W) candidates."""
        out = np.zeros((len(frames), len(cands)))
        gains = []
        for row, k in enumerate(frames):
            f, e = self.frames[k], self.evidence[k]
            assert e is not None
            labels, rows = f.rays.labels(cands[:, 0], cands[:, 1], self.kind)
            out[row] = agreement(labels, e)
            gains.append(row_gains(labels, rows, e, f.rays.rows_each_side))
        return out, gains


def _climb(
    score: Callable[[F64], F64],
    start: F64,
    lower: F64,
    upper: F64,
    rounds: int,
    step: F64,
) -> tuple[F64, list[F64]]:
    """Climb a quadratic model of `score` (candidates (M, 2) -> (F, M)) from `start`.

    Returns the estimate and the jackknife's estimates of the last round.
    """
    unit = design(2)
    x, h = start.copy(), step.copy()
    jack: list[F64] = []
    for r in range(rounds):
        centre = np.clip(x, lower + h, upper - h)  # every design point a valid canopy
        per_frame = score(centre + unit * h)
        if r == rounds - 1:
            jack = [
                centre + h * quadratic_max(unit, per_frame[keep].mean(axis=0), limit=4.0)
                for keep in _left_out(len(per_frame))
            ]
        x = centre + h * quadratic_max(unit, per_frame.mean(axis=0))
        h = 0.5 * h
    return x, jack


def _estimate(x: F64, jack: list[F64], frames: int) -> CanopyEstimate:
    e = np.array(jack)
    g = len(e)
    se = np.sqrt((g - 1) / g * ((e - e.mean(axis=0)) ** 2).sum(axis=0)) if g > 1 else np.zeros(2)
    return CanopyEstimate(max(0.0, float(x[0])), float(se[0]), float(x[1]), float(se[1]), frames)


def fit_canopy(
    grid: SampleGrid,
    frames: Sequence[CanopyFrame],
    cue: Cue,
    width: float,
    *,
    shape: str = "mound",
    margin: float = MARGIN,
    min_frames: int = MIN_FRAMES,
    advance: Callable[[int], None] | None = None,
) -> CanopyFit:
    """Return the canopy height and crop width that best explain the frames' evidence.

    Args:
        grid: The camera's sample grid (its coarse image shape).
        frames: The frames, their rays at the calibrated mount (`row_rays`), in drive order.
        cue: Which evidence.
        width: The field map's crop width, m: the flat strips the evidence starts from.
        shape: The canopy's cross-section, `mound` or `box` (`refine.canopy_model`).
        margin: Distance of the evidence's interiors from the strips' edges, m.
        min_frames: Frames showing crop and lane apart that the drive, and each row, needs.
        advance: Progress callback: one unit per step of ten.

    Raises:
        RefineError: when too few frames show the crop and lane apart.
    """
    step = advance or (lambda n: None)
    if not frames:
        raise RefineError("canopy fit: no frames")
    scores = _Scores(frames, cue, grid.shape, shape)
    used = scores.fit_evidence(0.0, width, margin)
    step(1)
    if len(used) < min_frames:
        raise RefineError(
            f"canopy fit: only {len(used)} of {len(frames)} frames show crop and lane apart "
            f"with cue {cue} (need {min_frames}); give more frames or another --cue"
        )
    spacing = frames[0].rays.spacing
    top = min(H_MAX, min(float(f.rays.origin[2]) for f in frames) - 0.1)
    lower = np.array([0.0, WIDTHS[0] * width])
    upper = np.array([top, min(WIDTHS[1] * width, 0.95 * spacing)])
    hs, ws = (np.linspace(lo, hi, n) for lo, hi, n in zip(lower, upper, GRID, strict=True))
    cands = np.stack(np.meshgrid(hs, ws, indexing="ij"), axis=-1).reshape(-1, 2)
    coarse = scores.frame_scores(cands, used)[0].mean(axis=0)
    x = cands[int(np.argmax(coarse))]
    step(3)
    first = np.asarray(STEP) * 2
    x, _ = _climb(lambda c: scores.frame_scores(c, used)[0], x, lower, upper, 4, first)
    again = scores.fit_evidence(float(x[0]), float(x[1]), margin)
    used = [k for k in used if k in again] or again
    step(2)
    x, jack = _climb(lambda c: scores.frame_scores(c, used)[0], x, lower, upper, 3, first / 2)
    flat, after = scores.frame_scores(np.array([[0.0, width], x]), used)[0].mean(axis=0)
    drive = _estimate(x, jack, len(used))
    step(2)
    rows = _row_fits(scores, used, x, lower, upper, first / 2, min_frames)
    step(2)
    return CanopyFit(shape, drive, rows, float(flat), float(after), tuple(used))


def _row_fits(
    scores: _Scores,
    used: Sequence[int],
    start: F64,
    lower: F64,
    upper: F64,
    step: F64,
    min_frames: int,
) -> dict[int, CanopyEstimate]:
    """Return each field row's estimate, climbed on its own part of the agreement."""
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
            gains = scores.frame_scores(c, frames)[1]
            return np.stack([g[:, j] for g, j in zip(gains, cols, strict=True)])

        x, jack = _climb(score, start, lower, upper, 3, step)
        out[rid] = _estimate(x, jack, len(frames))
    return out
