"""Crop/lane boundaries drawn by the image inside the band the geometry allows.

Per frame, on the working grid (`autolabel.refine.boundary`):

1. Appearance: the cue (`--cue`, learned Lab histograms by default) is fitted on the crop and
   lane pixels outside the band, i.e. the projected labels' interiors; never on hand labels.
   Its separation (Bhattacharyya distance over those interiors) decides whether the image is
   read at all: below `MIN_SEPARATION`, or with too few interior pixels, the frame keeps the
   strips (`fallback`).
2. Decision, in the band only: the cue's log-likelihood ratio (clipped, so no pixel vetoes;
   shrunk by `DEAD` nats, so colours both interiors show are no evidence) plus the map's
   prior, zero at the projected boundary and `PRIOR` logits for the projected label at the
   band's edge, with spatial smoothness by mean field on a Potts model (a Gaussian
   neighbourhood of `SIGMA` grid nodes, coupling `COUPLING`): m <- tanh((h + J G*m) / 2),
   m in [-1, 1] (+1 crop), `ITERATIONS` rounds.
3. The field's topology, on the grid: crop pieces not 4-connected to a row's core become
   lane, lane pieces not joined to a lane's core become crop; the cores are outside the band
   (a core piece cut off from its row's main core is decided too), so each row stays one
   connected band and a lane a lane. The mean field is then drawn at full resolution
   (bilinearly, nodes kept `MARGIN` from 0 so the pieces stay joined); background and the
   pixels outside the band keep the strips' labels.

Band pixels whose |m| is below `UNSURE` are the uncertain ones (`--boundary-uncertain ignore`
marks them 255).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import CROP, IGNORE, LANE
from autolabel.refine.boundary import Boundary, FrameBand
from autolabel.refine.cues import Cue, evidence
from autolabel.refine.search import MIN_PIXELS, MIN_SEPARATION

F32 = NDArray[np.float32]
Mask = NDArray[np.uint8]

PRIOR = 2.0
"""Logits for the projected label at the band's edge (0 at the projected boundary)."""
COUPLING = 3.0
DEAD = 1.0
"""The cue's log-likelihood ratio loses this much (nats) of its size: colours both interiors
show (soil in the gaps of a row and in its lane) are not evidence of where the edge is."""
"""Mean-field coupling J of the Potts smoothness."""
SIGMA = 1.5
"""Gaussian neighbourhood of the smoothness, working-grid pixels."""
ITERATIONS = 5
LLR_CLIP = 4.0
"""The cue's log-likelihood ratio is clipped to +- this: no pixel vetoes the geometry."""
UNSURE = 0.5
"""|m| below this marks a band pixel uncertain."""
MARGIN = 0.5
"""After the topology, band nodes are kept at least this far from 0 (see `_topology`)."""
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


def interiors(band: FrameBand) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Return the crop and lane pixels of the working grid outside the band."""
    return (band.labels == CROP) & ~band.band, (band.labels == LANE) & ~band.band


def redraw(
    image: NDArray[np.uint8],
    mask: Mask,
    coarse: NDArray[np.uint8],
    band: FrameBand,
    options: Boundary,
    crop_width: float,
    plant_mask: F32 | None = None,
) -> Redrawn:
    """Return the frame's mask with its crop/lane boundaries drawn by the image.

    Args:
        image: (H, W, 3) BGR uint8 frame (only its size is used; `coarse` holds its colours).
        mask: (H, W) the strips' label ids.
        coarse: (h, w, 3) the frame's block means on the working grid.
        band: The frame's labels and band on the working grid.
        options: The boundary options (cue, uncertain).
        crop_width: The map's crop width, m (the widths are reported against it).
        plant_mask: (h, w) the user's plant mask on the grid, for cue `masks:DIR`.
    """
    band = _whole_cores(band)
    crop_core, lane_core = interiors(band)
    cue = Cue.parse(options.cue)
    ev = evidence(coarse, cue, crop_core, lane_core, plant_mask, smooth=0.0)
    few = min(int(crop_core.sum()), int(lane_core.sum())) < MIN_PIXELS
    if few or not ev.separation >= MIN_SEPARATION or not band.band.any():
        return Redrawn(mask, ev.separation, True, 0.0, [])
    field = _mean_field(ev.score, band, crop_core, lane_core)
    m = _subnode(_topology(field, band), coarse, band, crop_core, lane_core)
    unsure = np.abs(field) < UNSURE if options.uncertain == "ignore" else None
    out, moved = _draw(mask, m, band, unsure)
    widths = _widths(m, band, crop_width)
    return Redrawn(out, ev.separation, False, moved, widths)


def _subnode(
    m: F32,
    coarse: NDArray[np.uint8],
    band: FrameBand,
    crop_core: NDArray[np.bool_],
    lane_core: NDArray[np.bool_],
) -> F32:
    """Return m with its edge nodes set to their block's crop share, 2 f - 1 (sign kept).

    A block across an edge averages the two sides' colours: unmixed against the interiors'
    mean colours, its share f places the bilinear field's zero crossing inside the block,
    not halfway between nodes. Only nodes with an opposite neighbour on one side of an axis
    (an edge, not a one-node corridor, which keeps `MARGIN`).
    """
    colour = coarse.astype(np.float32)
    mc, ml = colour[crop_core].mean(axis=0), colour[lane_core].mean(axis=0)
    d = mc - ml
    if not float(d @ d) > 1.0:
        return m
    f = np.clip(((colour - ml) @ d) / float(d @ d), 0.0, 1.0)
    pos = m > 0
    edge = np.zeros(m.shape, dtype=np.bool_)
    corridor = np.zeros(m.shape, dtype=np.bool_)
    for axis in (0, 1):
        lo = np.roll(pos, 1, axis) != pos
        hi = np.roll(pos, -1, axis) != pos
        edge |= lo ^ hi
        corridor |= lo & hi
    edge &= band.band & ~corridor
    share = np.where(pos, 2 * f - 1, 1 - 2 * f)  # agreement with the node's own sign
    size = np.clip(share, 0.05, 1.0).astype(np.float32)
    out = m.copy()
    out[edge] = np.where(pos[edge], size[edge], -size[edge])
    return out


def _whole_cores(band: FrameBand) -> FrameBand:
    """Return the band grown by the core pieces cut off from their row's or lane's main core.

    Each projected row (and lane) keeps its largest core piece fixed; smaller pieces (at the
    ends of the look-ahead, where the grid is coarse against the band) are decided by the
    image too, so no fixed piece can end up an island inside the other class.
    """
    grown = band.band.copy()
    for k, conn in ((CROP, 8), (LANE, 4)):
        whole = band.labels == k
        core = whole & ~band.band
        n, parts = _components(core, 4)
        if n <= 2:
            continue
        _, owner = _components(whole, conn)
        size = np.bincount(parts[core], minlength=n)
        of = np.zeros(n, dtype=np.intp)
        of[parts[core]] = owner[core]
        # The largest piece of each projected component stays its core.
        best = np.zeros(int(of.max()) + 1, dtype=np.intp)
        order = np.argsort(size)
        best[of[order]] = order
        keep = np.zeros(n, dtype=np.bool_)
        keep[best[of[1:]]] = True
        grown |= core & ~keep[parts]
    return FrameBand(band.labels, grown, band.ahead, band.stride)


def _mean_field(
    score: F32, band: FrameBand, crop_core: NDArray[np.bool_], lane_core: NDArray[np.bool_]
) -> F32:
    """Return m in [-1, 1] on the working grid: +1 crop, -1 lane, 0 background."""
    e = np.clip(score, 1e-6, 1 - 1e-6)
    llr = np.clip(np.log(e / (1 - e)), -LLR_CLIP, LLR_CLIP).astype(np.float32)
    llr = np.sign(llr) * np.maximum(np.abs(llr) - np.float32(DEAD), np.float32(0.0))
    # The map's prior: where in the band a pixel lies, 0 at the projected boundary, 1 at
    # the band's edge (distances in grid pixels, so the band's own width is the scale).
    crop = band.labels == CROP
    lane = band.labels == LANE
    to_lane = _distance(~lane)
    to_crop = _distance(~crop)
    to_crop_core = _distance(~crop_core)
    to_lane_core = _distance(~lane_core)
    t_crop = to_lane / np.maximum(to_lane + to_crop_core, 1e-3)
    t_lane = to_crop / np.maximum(to_crop + to_lane_core, 1e-3)
    prior = np.where(crop, PRIOR * t_crop, -PRIOR * t_lane).astype(np.float32)
    h = np.where(band.band, llr + prior, 0).astype(np.float32)
    fixed = np.zeros(h.shape, np.float32)
    fixed[crop_core] = 1.0
    fixed[lane_core] = -1.0
    m = np.where(band.band, np.tanh(0.5 * h), fixed).astype(np.float32)
    for _ in range(ITERATIONS):
        field = cv2.GaussianBlur(m, (0, 0), SIGMA)
        m = np.where(band.band, np.tanh(0.5 * (h + COUPLING * field)), fixed).astype(np.float32)
    return m


def _distance(outside: NDArray[np.bool_]) -> F32:
    """Return each pixel's distance (grid pixels) to the nearest pixel not in `outside`."""
    d = cv2.distanceTransform(outside.astype(np.uint8), cv2.DIST_L2, 3)
    return np.asarray(d, dtype=np.float32)


def _topology(m: F32, band: FrameBand) -> F32:
    """Return m with crop islands set to lane and lane holes set to crop, on the grid.

    A piece is kept when it is 4-connected (through nodes of its sign) to its class's core:
    then the bilinear field's zero set keeps it joined at full resolution too. Two rounds,
    as setting a hole to crop can leave a crop node that only touches the core diagonally.
    """
    crop_core = (band.labels == CROP) & ~band.band
    lane_core = (band.labels == LANE) & ~band.band
    m = m.copy()
    for _ in range(2):
        crop = (m > 0) & band.band | crop_core
        m[band.band & (m > 0) & ~_joined(crop, crop_core)] = -1.0
        lane = (m <= 0) & band.band | lane_core
        m[band.band & (m <= 0) & ~_joined(lane, lane_core)] = 1.0
    # Nodes kept at least MARGIN from zero: the full-resolution pixels either side of the
    # segment between two 4-neighbours of one sign then take that sign (the grid's pieces
    # stay joined), while the zero crossing between nodes of either sign still falls
    # between them at sub-node precision.
    inside = band.band & (np.abs(m) < MARGIN)
    m[inside] = np.where(m[inside] > 0, MARGIN, -MARGIN)
    return m


def _joined(region: NDArray[np.bool_], core: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Return the pixels of `region` 4-connected within it to a pixel of `core`."""
    n, comp = _components(region, 4)
    keep = np.zeros(n, dtype=np.bool_)
    keep[comp[core]] = True
    keep[0] = False
    return np.asarray(keep[comp], dtype=np.bool_)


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


def _components(region: NDArray[np.bool_], connectivity: int) -> tuple[int, NDArray[np.intp]]:
    """Return the number of labels (background 0 included) and the label of every pixel."""
    n, labels = cv2.connectedComponents(region.view(np.uint8), connectivity=connectivity)
    return int(n), np.asarray(labels, dtype=np.intp)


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
    n, rows = _components(strip_crop, 8)
    if n <= 1:
        return []
    redrawn = np.where(band.band, m > 0, strip_crop)
    ncomp, comp = _components(redrawn, 8)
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
