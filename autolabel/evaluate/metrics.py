"""Segmentation metrics from confusion matrices, summed over frames, and boundary F1.

A frame adds its 3x3 confusion matrix (rows: reference class, columns: scored class) to a
running sum; dataset metrics come from the sum, so a large frame weighs what its pixels weigh
(the papers' IoU), never the mean of per-frame IoUs. Reference pixels labelled `IGNORE` are not
scored. Boundaries are the pixels with a 4-neighbour of another class (ignored pixels have none);
a boundary pixel of one mask matches when the other mask has a boundary within the tolerance.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import CROP, IGNORE, LABELS, LANE

Mask = NDArray[np.uint8]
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
    where = None if keep is None else np.ascontiguousarray(keep).view(np.uint8)
    return count_pairs(pair_index(reference, scored), where)


def pair_index(reference: Mask, scored: Mask) -> Mask:
    """Return reference * 3 + scored per pixel: 0..8, or >= 9 where either mask is `IGNORE`.

    A scored `IGNORE` (auto labels made with `--ignore-band`, `--far-field ignore` or
    `--boundary-uncertain ignore`) marks a pixel the labels say nothing of: it is not scored.

    Raises:
        ValueError: for ids other than 0..2 and `IGNORE`, which would wrap (uint8) into the
            cells of real classes.
    """
    for name, mask in (("scored", scored), ("reference", reference)):
        if mask.size and int(mask.max()) >= _N:
            bad = mask[(mask >= _N) & (mask != IGNORE)]
            if bad.size:
                raise ValueError(f"{name} label id {int(bad[0])}: give 0..{_N - 1} or {IGNORE}")
    index: Mask = np.ascontiguousarray(reference * np.uint8(_N) + scored)
    if scored.size and int(scored.max()) == IGNORE:
        index[scored == IGNORE] = IGNORE
    return index


def count_pairs(index: Mask, where: Mask | None = None) -> NDArray[np.int64]:
    """Return the (3, 3) confusion matrix of a `pair_index` (only where `where` is nonzero)."""
    hist = cv2.calcHist([index], [0], where, [256], [0, 256])
    # float32 counts are exact up to 2**24 pixels per frame (4K frames have 8.3 M).
    return np.rint(hist.reshape(-1)[: _N * _N]).astype(np.int64).reshape(_N, _N)


_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)


def boundary(mask: Mask) -> NDArray[np.bool_]:
    """Return the (H, W) pixels of a mask with a 4-neighbour of another class (not `IGNORE`).

    A scored pixel is on a boundary when the cross around it holds a higher scored id (its
    max, with ignored pixels read as 0) or a lower one (its min: `IGNORE` is the largest id,
    so ignored pixels never lower it). Outside the image counts as neither.
    """
    ignore = int(mask.max()) == IGNORE
    low = cv2.threshold(mask, IGNORE - 1, 0, cv2.THRESH_TOZERO_INV)[1] if ignore else mask
    up = cv2.compare(cv2.dilate(low, _CROSS), mask, cv2.CMP_GT)
    edges = cv2.bitwise_or(up, cv2.compare(cv2.erode(mask, _CROSS), mask, cv2.CMP_LT))
    if ignore:
        valid = cv2.threshold(mask, IGNORE - 1, 255, cv2.THRESH_BINARY_INV)[1]
        edges = cv2.bitwise_and(edges, valid)
    out: NDArray[np.bool_] = np.bitwise_and(edges, 1, out=np.asarray(edges)).view(bool)
    return out


@functools.cache
def disc(radius: float) -> NDArray[np.uint8]:
    """Return the structuring element of the pixels within `radius` (Euclidean) of the centre."""
    r = math.floor(radius)
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    out = np.asarray(dx * dx + dy * dy <= radius * radius, dtype=np.uint8)
    out.flags.writeable = False  # cached: shared by every caller
    return out


def near_boundary(
    mask: Mask, radius: float, edges: NDArray[np.bool_] | None = None
) -> NDArray[np.bool_]:
    """Return the pixels within `radius` px (Euclidean) of a boundary pixel of a mask.

    `edges` is `boundary(mask)` when the caller has it.
    """
    edges = boundary(mask) if edges is None else edges
    out: NDArray[np.bool_] = cv2.dilate(edges.view(np.uint8), disc(radius)).view(bool)
    return out


def _matched(edges: NDArray[np.bool_], other: NDArray[np.bool_]) -> list[int]:
    """Return per tolerance how many `other` pixels have an `edges` pixel that near.

    One uint8 dilation of the edges by the tolerance's Euclidean disc, ANDed with the other
    edges and counted: SIMD passes over the image, no distance transform.
    """
    grown = [cv2.dilate(edges.view(np.uint8), disc(r)) for r in TOLERANCES]
    return [cv2.countNonZero(cv2.bitwise_and(g, other.view(np.uint8))) for g in grown]


def boundary_counts(
    reference: Mask, scored: Mask, ref_edges: NDArray[np.bool_] | None = None
) -> NDArray[np.int64]:
    """Return per tolerance: matched scored, scored, matched reference, reference boundary px.

    Scored pixels where the reference is `IGNORE` are not scored, so they draw no boundary.
    `ref_edges` is `boundary(reference)` when the caller has it.
    """
    if int(reference.max()) == IGNORE:
        ignored = cv2.threshold(reference, IGNORE - 1, 255, cv2.THRESH_BINARY)[1]
        scored = np.asarray(cv2.bitwise_or(scored, ignored), dtype=np.uint8)
    ref_b = boundary(reference) if ref_edges is None else ref_edges
    got_b = boundary(scored)
    n_ref, n_got = cv2.countNonZero(ref_b.view(np.uint8)), cv2.countNonZero(got_b.view(np.uint8))
    near_ref = _matched(ref_b, got_b)  # scored boundary near the reference's
    near_got = _matched(got_b, ref_b)
    out = np.zeros((len(TOLERANCES), 4), np.int64)
    for i in range(len(TOLERANCES)):
        out[i] = (near_ref[i], n_got, near_got[i], n_ref)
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
