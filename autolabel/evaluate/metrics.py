"""Segmentation metrics from confusion matrices, summed over frames, and boundary F1.

A frame adds its 3x3 confusion matrix (rows: reference class, columns: scored class) to a
running sum; dataset metrics come from the sum, so a large frame weighs what its pixels weigh
(the papers' IoU), never the mean of per-frame IoUs. Reference pixels labelled `IGNORE` are not
scored. Boundaries are the pixels with a 4-neighbour of another class (ignored pixels have none);
a boundary pixel of one mask matches when the other mask has a boundary within the tolerance.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import CROP, LABELS, LANE

Mask = NDArray[np.uint8]
IGNORE = 255
"""Reference label id of pixels that are not scored."""
CLASSES = tuple(LABELS[k] for k in sorted(LABELS))
"""Class names by id: background, crop, lane."""
TOLERANCES = (2, 5)
"""Boundary F1 tolerances, px."""
_N = len(CLASSES)


def confusion(
    reference: Mask, scored: Mask, keep: NDArray[np.bool_] | None = None
) -> NDArray[np.int64]:
    """Return the (3, 3) confusion matrix of two masks: counts[reference, scored].

    Reference pixels labelled `IGNORE`, and pixels where `keep` is False, are not counted.
    Both masks hold ids 0..2 (the reference may hold `IGNORE`).
    """
    index = reference * np.uint8(_N) + scored  # 0..8, or >= 9 where the reference is ignored
    if keep is not None:
        index = np.where(keep, index, np.uint8(IGNORE)).astype(np.uint8)
    hist = cv2.calcHist([np.ascontiguousarray(index)], [0], None, [256], [0, 256])
    # float32 counts are exact up to 2**24 pixels per frame (4K frames have 8.3 M).
    return np.rint(hist.reshape(-1)[: _N * _N]).astype(np.int64).reshape(_N, _N)


_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)


def boundary(mask: Mask) -> NDArray[np.bool_]:
    """Return the (H, W) pixels of a mask with a 4-neighbour of another class (not `IGNORE`)."""
    if int(mask.max()) != IGNORE:
        # A pixel differs from a 4-neighbour where the cross's max and min differ.
        edges: NDArray[np.bool_] = cv2.dilate(mask, _CROSS) != cv2.erode(mask, _CROSS)
        return edges
    valid = mask != IGNORE
    out = np.zeros(mask.shape, dtype=bool)
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        edge = (mask[tuple(a)] != mask[tuple(b)]) & valid[tuple(a)] & valid[tuple(b)]
        out[tuple(a)] |= edge
        out[tuple(b)] |= edge
    return out


def disc(radius: float) -> NDArray[np.uint8]:
    """Return the structuring element of the pixels within `radius` (Euclidean) of the centre."""
    r = math.floor(radius)
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    return np.asarray(dx * dx + dy * dy <= radius * radius, dtype=np.uint8)


def near_boundary(mask: Mask, radius: float) -> NDArray[np.bool_]:
    """Return the pixels within `radius` px (Euclidean) of a boundary pixel of a mask."""
    edges = boundary(mask).view(np.uint8)
    out: NDArray[np.bool_] = cv2.dilate(edges, disc(radius)).view(bool)
    return out


def _within(
    points: NDArray[np.intp], edges: NDArray[np.bool_], radii: tuple[int, ...]
) -> list[NDArray[np.bool_]]:
    """Return per radius whether each point (a flat index) has an edge pixel that near.

    A Euclidean disc is a stack of rows: for each row offset dy, a horizontal run of
    half-width isqrt(r^2 - dy^2). Each half-width is one fast horizontal dilation of the edges
    (shared by the radii), so a point costs one lookup per row of a disc, whatever the image.
    """
    h, w = edges.shape
    top = max(radii)
    padded = np.zeros((h + 2 * top, w), np.uint8)
    padded[top : top + h] = edges
    base = points + top * w
    runs: dict[int, NDArray[np.uint8]] = {0: padded.reshape(-1)}
    out = []
    for r in radii:
        hit = np.zeros(points.shape, dtype=bool)
        for dy in range(-r, r + 1):
            k = math.isqrt(r * r - dy * dy)
            if k not in runs:
                grown = cv2.dilate(padded, np.ones((1, 2 * k + 1), np.uint8))
                runs[k] = np.asarray(grown, np.uint8).reshape(-1)
            hit |= runs[k][base + dy * w].view(bool)
        out.append(hit)
    return out


def boundary_counts(reference: Mask, scored: Mask) -> NDArray[np.int64]:
    """Return per tolerance: matched scored, scored, matched reference, reference boundary px.

    Scored pixels where the reference is `IGNORE` are not scored, so they draw no boundary.
    """
    if int(reference.max()) == IGNORE:
        scored = np.where(reference == IGNORE, np.uint8(IGNORE), scored).astype(np.uint8)
    ref_b, got_b = boundary(reference), boundary(scored)
    ref_i, got_i = np.flatnonzero(ref_b), np.flatnonzero(got_b)
    near_ref = _within(got_i, ref_b, TOLERANCES)  # scored boundary near the reference's
    near_got = _within(ref_i, got_b, TOLERANCES)
    out = np.zeros((len(TOLERANCES), 4), np.int64)
    for i in range(len(TOLERANCES)):
        hits = (np.count_nonzero(near_ref[i]), np.count_nonzero(near_got[i]))
        out[i] = (hits[0], got_i.size, hits[1], ref_i.size)
    return out


def boundary_f1(counts: NDArray[np.int64]) -> dict[str, float]:
    """Return the boundary F1 per tolerance (keys `2px`, `5px`) of summed `boundary_counts`."""
    out = {}
    for i, tol in enumerate(TOLERANCES):
        hit_got, n_got, hit_ref, n_ref = (int(v) for v in counts[i])
        if n_got == 0 or n_ref == 0:
            # Neither mask has a boundary: they agree; only one has: none is matched.
            out[f"{tol}px"] = 1.0 if n_got == n_ref else 0.0
            continue
        p, r = hit_got / n_got, hit_ref / n_ref
        out[f"{tol}px"] = 2 * p * r / (p + r) if p + r else 0.0
    return out


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b else math.nan


def scores(cm: NDArray[np.int64]) -> dict[str, Any]:
    """Return the metrics of a summed confusion matrix (see docs/evaluate.md).

    `miou` is the mean IoU of crop and lane, and `fwiou` their IoU weighted by reference
    pixels: background is ignored in training, as in Paper III.
    """
    tp = np.diag(cm).astype(np.float64)
    ref, got = cm.sum(axis=1), cm.sum(axis=0)
    classes = {
        name: {
            "iou": _ratio(tp[k], ref[k] + got[k] - tp[k]),
            "precision": _ratio(tp[k], got[k]),
            "recall": _ratio(tp[k], ref[k]),
            "pixels": int(ref[k]),
        }
        for k, name in enumerate(CLASSES)
    }
    rows = [CROP, LANE]
    ious = [classes[CLASSES[k]]["iou"] for k in rows]
    finite = [v for v in ious if math.isfinite(v)]
    weight = ref[rows].astype(np.float64)
    fw = float(np.dot(weight, np.nan_to_num(ious)) / weight.sum()) if weight.sum() else math.nan
    return {
        "classes": classes,
        "miou": float(np.mean(finite)) if finite else math.nan,
        "fwiou": fw,
        "pixel_accuracy": _ratio(tp.sum(), cm.sum()),
    }
