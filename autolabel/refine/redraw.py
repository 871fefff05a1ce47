"""Crop/lane boundaries drawn by the image inside the band the geometry allows.

Per frame, on the working grid (`autolabel.refine.boundary`):

1. Appearance: the cue (`--cue`, learned Lab histograms by default) is fitted on the crop and
   lane pixels outside the band, i.e. the projected labels' interiors; never on hand labels.
   Its separation (Bhattacharyya distance over those interiors) decides whether the image is
   read at all: below `MIN_SEPARATION`, or with too few interior pixels, the frame keeps the
   strips (`fallback`); a frame with too few interior pixels of its own uses the drive's
   model (the interiors of a few frames spread over the drive, cue `learned`).
2. Decision, in the band only: the cue's log-likelihood ratio, counted only beyond what
   each class's own interior shows (lane-like past the crop interior's `ALPHA` quantile,
   crop-like past the lane interior's 1 - `ALPHA` one: soil in a row's gaps and in its
   lane is then no evidence; clipped to +-`LLR_CLIP`, so no pixel vetoes), plus the map's
   prior, logit(Phi(2 t)) for the projected label t of the band inside it (the band is two
   standard deviations of the map's edge error), smoothed by mean field on a Potts model
   (a Gaussian neighbourhood of `SIGMA` grid nodes, coupling `COUPLING`):
   m <- tanh((h + J G*m) / 2), m in [-1, 1] (+1 crop), `ITERATIONS` rounds.
3. The field's topology, on the grid: crop pieces not 4-connected to a row's core become
   lane, lane pieces not joined to a lane's core become crop; the cores are outside the band
   (a core piece cut off from its row's main core is decided too), so each row stays one
   connected band and a lane a lane. The mean field is then drawn at full resolution
   (bilinearly, nodes kept `MARGIN` from 0 so the pieces stay joined, edge nodes at their
   block's share of their own side so an edge falls inside its block); background and the
   pixels outside the band keep the strips' labels.

Band pixels whose |m| is below `UNSURE` are the uncertain ones (`--boundary-uncertain ignore`
marks them 255).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import CROP, IGNORE, LANE
from autolabel.refine import edges
from autolabel.refine.boundary import Boundary, FrameBand
from autolabel.refine.cues import Cue, evidence, learned_evidence
from autolabel.refine.search import MIN_PIXELS, MIN_SEPARATION

F32 = NDArray[np.float32]
Mask = NDArray[np.uint8]

EDGE_SIGMAS = 2.0
"""The band is this many standard deviations of the map's edge error: the prior's log-odds of
the projected label a fraction t of the band inside it is logit(Phi(EDGE_SIGMAS t))."""
ALPHA = 0.05
"""A colour is evidence against a class only when it is more unlike that class than all but
this share of the class's own interior (the one-sided 5 % level)."""
COUPLING = 3.0
"""Mean-field coupling J of the Potts smoothness."""
SIGMA = 1.5
"""Gaussian neighbourhood of the smoothness, working-grid nodes."""
ITERATIONS = 5
LLR_CLIP = 4.0
"""Log-likelihood ratios are clipped to +- this: no pixel vetoes the geometry."""
UNSURE = 0.5
"""|m| below this marks a band pixel uncertain."""
SECTION_M = 1.0
"""Length of a row section for `crop_width_fit_m`, m along the look-ahead."""
MIN_SECTION_PIXELS = 12
"""Working-grid crop pixels a row section needs for a fitted width."""


@dataclass(frozen=True, slots=True)
class Redrawn:
    """One frame's redrawn mask and what the image did to it."""

    mask: Mask
    separation: float
    """The cue's separation over the projected interiors (Bhattacharyya distance)."""
    fallback: bool
    """True when the frame kept the strips (no separation, or too little evidence)."""
    moved: float
    """Share of the frame's crop and lane pixels whose class the image changed."""
    widths: list[list[float]]
    """Fitted crop width (m) per row (left to right) and section (`SECTION_M` from the base);
    NaN where a section has too few pixels."""
    drive_model: bool = False
    """True when the frame had too few interior pixels and used the drive's model."""


def interiors(band: FrameBand) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Return the crop and lane pixels of the working grid outside the band."""
    return (band.labels == CROP) & ~band.band, (band.labels == LANE) & ~band.band


def redraw(
    mask: Mask,
    coarse: NDArray[np.uint8],
    band: FrameBand,
    options: Boundary,
    crop_width: float,
    plant_mask: F32 | None = None,
    drive: NDArray[np.float64] | None = None,
) -> Redrawn:
    """Return the frame's mask with its crop/lane boundaries drawn by the image.

    Args:
        mask: (H, W) the strips' label ids.
        coarse: (h, w, 3) the frame's BGR block means on the working grid (`grid.coarse`).
        band: The frame's labels and band on the working grid.
        options: The boundary options (cue, uncertain).
        crop_width: The map's crop width, m (the widths are reported against it).
        plant_mask: (h, w) the user's plant mask on the grid, for cue `masks:DIR`.
        drive: The drive's Lab bin counts (`lab_counts`, summed): the appearance model of a
            frame with too few interior pixels of its own (cue `learned`).
    """
    band = edges.whole_cores(band)
    crop_core, lane_core = interiors(band)
    cue = Cue.parse(options.cue)
    few = min(int(crop_core.sum()), int(lane_core.sum())) < MIN_PIXELS
    borrowed = few and drive is not None and cue.name == "learned"
    if borrowed:
        assert drive is not None
        ev = learned_evidence(coarse, drive)
    else:
        ev = evidence(coarse, cue, crop_core, lane_core, plant_mask, smooth=0.0)
    weak = (few and not borrowed) or not ev.separation >= MIN_SEPARATION
    if weak or not band.band.any() or not (crop_core.any() and lane_core.any()):
        return Redrawn(mask, ev.separation, True, 0.0, [], borrowed)
    field = _mean_field(ev.score, band, crop_core, lane_core)
    m = edges.subnode(edges.topology(field, band), coarse, band, crop_core, lane_core)
    unsure = np.abs(field) < UNSURE if options.uncertain == "ignore" else None
    out, moved = _draw(mask, m, band, unsure)
    widths = _widths(m, band, crop_width)
    return Redrawn(out, ev.separation, False, moved, widths, borrowed)


def _mean_field(
    score: F32, band: FrameBand, crop_core: NDArray[np.bool_], lane_core: NDArray[np.bool_]
) -> F32:
    """Return m in [-1, 1] on the working grid: +1 crop, -1 lane, 0 background."""
    e = np.clip(score, 1e-6, 1 - 1e-6)
    llr = np.clip(np.log(e / (1 - e)), -LLR_CLIP, LLR_CLIP)
    # Evidence only beyond what each class's own interior shows: soil in the gaps of a row
    # and in its lane, or straw seen between leaves, move no edge.
    lo = float(np.quantile(llr[crop_core], ALPHA))
    hi = float(np.quantile(llr[lane_core], 1 - ALPHA))
    llr = np.clip(np.minimum(llr - lo, 0) + np.maximum(llr - hi, 0), -LLR_CLIP, LLR_CLIP)
    # The map's prior: where in the band a node lies, t = 0 at the projected boundary, 1 at
    # the band's edge (distances in grid nodes, so the band's own width is the scale).
    crop = band.labels == CROP
    lane = band.labels == LANE
    to_lane, to_crop = _distance(~lane), _distance(~crop)
    t_crop = to_lane / np.maximum(to_lane + _distance(~crop_core), 1e-3)
    t_lane = to_crop / np.maximum(to_crop + _distance(~lane_core), 1e-3)
    size = np.interp(np.where(crop, t_crop, t_lane), _T, _PRIOR_LOGIT)
    prior = np.where(crop, size, -size)
    h = np.where(band.band, llr + prior, 0).astype(np.float32)
    fixed = np.zeros(h.shape, np.float32)
    fixed[crop_core] = 1.0
    fixed[lane_core] = -1.0
    m = np.where(band.band, np.tanh(0.5 * h), fixed).astype(np.float32)
    for _ in range(ITERATIONS):
        field = cv2.GaussianBlur(m, (0, 0), SIGMA)
        m = np.where(band.band, np.tanh(0.5 * (h + COUPLING * field)), fixed).astype(np.float32)
    return m


_T = np.linspace(0.0, 1.0, 257)
_PHI = 0.5 * (1.0 + np.array([math.erf(EDGE_SIGMAS * t / math.sqrt(2.0)) for t in _T]))
_PRIOR_LOGIT = np.log(_PHI / (1.0 - _PHI))
"""logit(Phi(EDGE_SIGMAS t)) on a table of t in [0, 1]."""


def _distance(outside: NDArray[np.bool_]) -> F32:
    """Return each pixel's distance (grid pixels) to the nearest pixel not in `outside`."""
    d = cv2.distanceTransform(outside.astype(np.uint8), cv2.DIST_L2, 3)
    return np.asarray(d, dtype=np.float32)


def _draw(
    mask: Mask, m: F32, band: FrameBand, unsure: NDArray[np.bool_] | None
) -> tuple[Mask, float]:
    """Return the full-resolution mask with its band decided by the bilinear field m.

    Only the image rows the band spans are touched; outside the band the strips stay.
    """
    w, stride = band.labels.shape[1], band.stride
    rows = np.flatnonzero(band.band.any(axis=1))
    top, bottom = int(rows[0]), int(rows[-1]) + 1
    # Grid node (i, j) is full-resolution pixel (i, j) * stride + (stride - 1) / 2; resize
    # maps pixel centres alike, so rows top..bottom of the grid are these full rows.
    y0, y1 = top * stride, min(mask.shape[0], bottom * stride)
    out = mask.copy()
    part = mask[y0:y1]
    W = mask.shape[1]
    size = (w * stride, (bottom - top) * stride)
    # Background nodes beside the band too: their blocks may hold crop or lane pixels at
    # full resolution, which must follow the decision around them (else they are islands).
    grown = cv2.dilate(band.band.view(np.uint8), np.ones((3, 3), np.uint8))
    near = np.where(band.labels == 0, grown, band.band.view(np.uint8))
    b = _fit(
        np.asarray(cv2.resize(near[top:bottom], size, interpolation=cv2.INTER_NEAREST)), y1 - y0, W
    )
    f = _fit(
        np.asarray(cv2.resize(m[top:bottom], size, interpolation=cv2.INTER_LINEAR)), y1 - y0, W
    )
    ours = (part == CROP) | (part == LANE)
    in_band = (b > 0) & ours
    decided = np.where(f > 0, np.uint8(CROP), np.uint8(LANE))
    new = np.where(in_band, decided, part)
    if unsure is not None:
        u = cv2.resize(
            (unsure & band.band)[top:bottom].view(np.uint8), size, interpolation=cv2.INTER_NEAREST
        )
        new[in_band & (_fit(u, y1 - y0, W) > 0)] = IGNORE
    out[y0:y1] = new
    total = int(np.count_nonzero((mask == CROP) | (mask == LANE)))
    moved = int(np.count_nonzero(new[in_band] != part[in_band]))
    return out, moved / total if total else 0.0


def _fit(a: NDArray[Any], height: int, width: int) -> NDArray[Any]:
    """Return `a` cut or edge-padded to (height, width): the grid leaves a remainder."""
    a = a[:height, :width]
    pad = ((0, height - a.shape[0]), (0, width - a.shape[1]))
    return np.pad(a, pad, mode="edge") if any(p[1] for p in pad) else a


def _widths(m: F32, band: FrameBand, crop_width: float) -> list[list[float]]:
    """Return the fitted crop width per row and section: the map's times crop area ratio.

    On the grid: a row is a piece of the strips' crop; its redrawn crop the grid nodes
    decided crop that are joined to it. Rows are ordered by image column (left to right).
    """
    h, w = band.labels.shape
    strip_crop = band.labels == CROP
    n, rows = edges.components(strip_crop, 8)
    if n <= 1:
        return []
    redrawn = np.where(band.band, m > 0, strip_crop)
    ncomp, comp = edges.components(redrawn, 8)
    owner = np.zeros(ncomp, dtype=np.intp)
    owner[comp[strip_crop]] = rows[strip_crop]
    got = owner[comp] * redrawn
    section = np.floor(np.nan_to_num(band.ahead, nan=-1.0) / SECTION_M).astype(np.intp)
    ahead_crop = section[strip_crop]
    sections = int(ahead_crop.max()) + 1 if (ahead_crop >= 0).any() else 0
    if sections == 0:
        return []
    ok = (section >= 0) & (section < sections)
    size = n * sections
    key_before = (rows * sections + section)[strip_crop & ok]
    key_after = (got * sections + section)[(got > 0) & ok]
    before = np.bincount(key_before, minlength=size).reshape(n, sections)
    after = np.bincount(key_after, minlength=size).reshape(n, sections)
    xs = np.broadcast_to(np.arange(w, dtype=np.float64), (h, w))
    column = np.bincount(rows[strip_crop], xs[strip_crop], minlength=n)
    count = np.maximum(np.bincount(rows[strip_crop], minlength=n), 1)
    enough = before >= MIN_SECTION_PIXELS
    fit = np.where(enough, crop_width * after / np.maximum(before, 1), np.nan)
    order = sorted(range(1, n), key=lambda r: float(column[r] / count[r]))
    return [[round(float(v), 4) for v in fit[r]] for r in order]
