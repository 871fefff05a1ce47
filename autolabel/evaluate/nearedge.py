"""The pose fit's counts on the curved map, from a few labels per point near an edge.

`PoseFitter` counts, for every candidate shift and turn of a level, the sampled pixels whose
ground point the field map labels as the mask does. On the curved map (`EdgeMap`) most of a
level's points have no boundary segment within the distance its candidates move them, so one
label serves all of them; the others' candidates are grouped by their sides of the segments
within that distance, one label per group (`near_edge_hits`). The counts are those of
labelling every candidate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.evaluate.edgemap import EdgeMap

F64 = NDArray[np.float64]
Mask = NDArray[np.uint8]
_SLACK = 1e-6
"""Metres added to a point's reach (float rounding of its candidates)."""
_CODE_BITS = 12
"""Near segments a point's candidates are grouped by at most (more: each one labelled)."""


@dataclass(frozen=True, slots=True)
class Turned:
    """How a candidate moves planar base-frame points into the labeller's ground frame."""

    origin: F64
    """The reference base's ground-frame position (x, y), m."""
    axis: F64
    """The unit ground-frame direction of a positive shift."""
    yaw0: float
    """The reference base's ground-frame yaw, rad."""


def turned(points: F64, move: Turned, turns: F64) -> tuple[F64, F64]:
    """Return (turns, points) ground-frame x and y of the points turned by each turn."""
    t = move.yaw0 + turns
    c, sn = np.cos(t)[:, None], np.sin(t)[:, None]
    px, py = points
    return c * px - sn * py + move.origin[0], sn * px + c * py + move.origin[1]


def near_edge_hits(
    points: F64, want: Mask, move: Turned, shifts: F64, turns: F64, edges: EdgeMap
) -> NDArray[np.int64]:
    """Return (shifts, turns): how many points have their `want` label, on the curved map.

    The points are (2, N) planar base-frame x, y; a candidate turns them by `turns` and
    shifts them by `shifts` along `move.axis` (as `PoseFitter` does), and `edges` labels
    them. Only a few candidates of each point are labelled.

    All candidates of a point lie within `reach` of its centre candidate (a turn moves a
    point at most its distance from the base times the turn). A point with no boundary
    segment that close has one label at all of them. For the others, candidates on the same
    side of every such segment's line are joined by a straight path that crosses no boundary,
    so they share a label: each point's candidates are grouped by their sides (one bit per
    segment, certain beyond float64's rounding) and one of each group is labelled. The labels
    are those of every candidate, as `_agreement` finds them.
    """
    ns, nt = len(shifts), len(turns)
    ax, ay = move.axis
    ms, mt = ns // 2, nt // 2
    xc, yc = turned(points, move, turns[mt : mt + 1])
    cx, cy = xc[0] + shifts[ms] * ax, yc[0] + shifts[ms] * ay
    reach = np.hypot(points[0], points[1]) * float(np.abs(turns - turns[mt]).max())
    reach += float(np.abs(shifts - shifts[ms]).max()) * math.hypot(ax, ay)
    reach = reach * (1.0 + 1e-9) + _SLACK
    maybe = np.flatnonzero(~edges.far(cx, cy, reach))
    point, seg = edges.near(cx[maybe], cy[maybe], reach[maybe])
    point = maybe[point]
    first = np.flatnonzero(np.diff(point, prepend=-1))
    near, per = point[first], np.diff(first, append=len(point))
    far = np.ones(len(cx), np.bool_)
    far[near] = False
    fixed = int(np.count_nonzero(edges.label(np.stack([cx[far], cy[far]], 1)) == want[far]))
    if not len(near):
        return np.full((ns, nt), fixed, np.int64)
    # Points with the most near segments first: a point's r-th segments are then the
    # first points' ones, for every r.
    order = np.argsort(-per, kind="stable")
    near, first, per = near[order], first[order], per[order]
    xr, yr = turned(points[:, near], move, turns)
    ox, oy = edges.reference.origin
    # Beyond this the sign is that of the labeller's float64 point (rounding of the local
    # coordinates, the origin's size included).
    size = abs(ox) + abs(oy) + float(np.abs(xr).max() + np.abs(yr).max()) + 100.0
    tol = 1e-9 + 64.0 * float(np.finfo(np.float64).eps) * size
    # (shifts, turns, points): the points innermost, so every operation runs along them.
    nn = len(near)
    code = np.zeros((ns, nt, nn), np.uint16)
    alone = np.zeros((ns, nt, nn), np.bool_)
    side = np.empty((ns, nt, nn))
    out = np.empty((ns, nt, nn), np.bool_)
    bits = np.empty((ns, nt, nn), np.uint16)
    for r in range(min(int(per[0]), _CODE_BITS)):
        n = int(np.count_nonzero(per > r))
        p = seg[first[:n] + r]
        # Signed distance of the candidates to the segment's line (left positive).
        x1, y1 = edges.x1[p] - ox, edges.y1[p] - oy
        dx, dy = edges.x2[p] - edges.x1[p], edges.y2[p] - edges.y1[p]
        length = np.hypot(dx, dy)
        nx, ny = -dy / length, dx / length
        base = nx * (xr[:, :n] - x1) + ny * (yr[:, :n] - y1)  # (turns, points)
        sd, o, bt = side[:, :, :n], out[:, :, :n], bits[:, :, :n]
        np.multiply(shifts[:, None, None], (nx * ax + ny * ay)[None, None, :], out=sd)
        np.add(sd, base[None], out=sd)
        np.greater(sd, 0.0, out=o)
        np.left_shift(o.view(np.uint8), np.uint16(r), out=bt)
        np.bitwise_or(code[:, :, :n], bt, out=code[:, :, :n])
        np.abs(sd, out=sd)
        np.less_equal(sd, tol, out=o)
        np.logical_or(alone[:, :, :n], o, out=alone[:, :, :n])
    alone[:, :, per > _CODE_BITS] = True
    # One labelled candidate per (point, group), in a slot per possible group of a point;
    # unsure and crowded candidates each in a slot of their own.
    room = np.left_shift(1, np.minimum(per, _CODE_BITS))
    slot = ((np.cumsum(room) - room).astype(np.int32)[None, None, :] + code).ravel()
    lone = np.flatnonzero(alone.ravel())
    slot[lone] = int(room.sum()) + np.arange(len(lone), dtype=np.int32)
    owner = np.full(int(room.sum()) + len(lone), -1, np.intp)
    owner[slot] = np.arange(len(slot))  # any candidate of a group stands for it
    used = np.flatnonzero(owner >= 0)
    ask = owner[used]
    a, t, k = ask // (nt * nn), ask // nn % nt, ask % nn
    xy = np.stack([xr[t, k] + shifts[a] * ax, yr[t, k] + shifts[a] * ay], 1)
    by_slot = np.zeros(len(owner), np.uint8)
    by_slot[used] = edges.label(xy)
    labels = by_slot[slot]
    same = labels.reshape(ns, nt, nn) == want[near][None, None, :]
    hits: NDArray[np.int64] = same.sum(axis=2, dtype=np.int64) + fixed
    return hits
