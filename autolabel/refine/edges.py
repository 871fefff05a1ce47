"""The field's topology on the working grid, and edges placed inside a grid node.

The image may move crop/lane edges (`autolabel.refine.redraw`) but never the field's shape:
each row stays one connected band, each lane a lane. On the grid: crop pieces not
4-connected to a row's core become lane, lane pieces not joined to a lane's core become
crop; a core piece cut off from its row's main core is decided like the band. Nodes are then
kept `MARGIN` from 0, so the bilinear field drawn at full resolution keeps those pieces
joined, and an edge node takes its block's crop share (colour unmixing), so the zero
crossing falls inside the block rather than halfway between nodes.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import CROP, LANE
from autolabel.refine.boundary import FrameBand

F32 = NDArray[np.float32]

MARGIN = 0.5
"""After the topology, band nodes are kept at least this far from 0 (see `topology`)."""


def whole_cores(band: FrameBand) -> FrameBand:
    """Return the band grown by the core pieces cut off from their row's or lane's main core.

    Each projected row (and lane) keeps its largest core piece fixed; smaller pieces (at the
    ends of the look-ahead, where the grid is coarse against the band) are decided by the
    image too, so no fixed piece can end up an island inside the other class.
    """
    grown = band.band.copy()
    for k, conn in ((CROP, 8), (LANE, 4)):
        whole = band.labels == k
        core = whole & ~band.band
        n, parts = components(core, 4)
        if n <= 2:
            continue
        _, owner = components(whole, conn)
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


def topology(m: F32, band: FrameBand) -> F32:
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


def subnode(
    m: F32,
    coarse: NDArray[np.uint8],
    band: FrameBand,
    crop_core: NDArray[np.bool_],
    lane_core: NDArray[np.bool_],
) -> F32:
    """Return m with its edge nodes set to their block's share of their own side, 2 f - 1.

    A block across an edge averages the two sides' colours. Unmixed between the node one
    further in on its own side and the opposite neighbour (along each axis where exactly
    one neighbour is of the other sign), its share f places the bilinear field's zero
    crossing inside the block, not halfway between nodes. Only where those two neighbours
    differ in colour by at least half the interiors' contrast (an edge the image shows, not
    one the geometry holds across uniform ground), and never on a one-node corridor (which
    keeps `MARGIN`). The sign, hence the topology, is kept.
    """
    colour = coarse.astype(np.float32)
    contrast = colour[crop_core].mean(axis=0) - colour[lane_core].mean(axis=0)
    floor = 0.25 * float(contrast @ contrast)
    if not floor > 0.25:
        return m
    pos = m > 0
    total = np.zeros(m.shape, np.float32)
    count = np.zeros(m.shape, np.float32)
    corridor = np.zeros(m.shape, dtype=np.bool_)
    for axis in (0, 1):
        before, after = np.roll(pos, 1, axis) != pos, np.roll(pos, -1, axis) != pos
        corridor |= before & after
        for step, opposite in ((1, before), (-1, after)):
            # `opposite`: the neighbour at -step is of the other sign; own side at +step.
            one = opposite & ~(before & after)
            other = np.roll(colour, step, axis)
            own = np.roll(colour, -step, axis)
            d = own - other
            dd = np.einsum("...k,...k->...", d, d)
            ok = one & band.band & (dd >= floor)
            f = np.einsum("...k,...k->...", colour - other, d) / np.maximum(dd, 1e-6)
            total += np.where(ok, np.clip(f, 0.0, 1.0), 0.0)
            count += ok
    edge = (count > 0) & ~corridor
    share = np.clip(2 * total / np.maximum(count, 1) - 1, 0.05, 1.0).astype(np.float32)
    out = m.copy()
    out[edge] = np.where(pos[edge], share[edge], -share[edge])
    return out


def _joined(region: NDArray[np.bool_], core: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Return the pixels of `region` 4-connected within it to a pixel of `core`."""
    n, comp = components(region, 4)
    keep = np.zeros(n, dtype=np.bool_)
    keep[comp[core]] = True
    keep[0] = False
    return np.asarray(keep[comp], dtype=np.bool_)


def components(region: NDArray[np.bool_], connectivity: int) -> tuple[int, NDArray[np.intp]]:
    """Return the number of labels (background 0 included) and the label of every pixel."""
    n, labels = cv2.connectedComponents(region.view(np.uint8), connectivity=connectivity)
    return int(n), np.asarray(labels, dtype=np.intp)
