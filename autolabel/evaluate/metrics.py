"""Segmentation metrics from confusion matrices, summed over frames, and boundary F1.

A frame adds its 3x3 confusion matrix (rows: reference class, columns: scored class) to a
running sum; dataset metrics come from the sum, so a large frame weighs what its pixels weigh
(the papers' IoU), never the mean of per-frame IoUs. Reference pixels labelled `IGNORE` are not
scored. Boundaries are the pixels with a 4-neighbour of another class (ignored pixels have none);
a boundary pixel of one mask matches when the other mask has a boundary within the tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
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


def boundary(mask: Mask) -> NDArray[np.bool_]:
    """Return the (H, W) pixels of a mask with a 4-neighbour of another class (not `IGNORE`)."""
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


def distance_to(edges: NDArray[np.bool_]) -> NDArray[np.float32]:
    """Return each pixel's Euclidean distance (px) to the nearest True pixel (inf if none)."""
    if not edges.any():
        return np.full(edges.shape, np.inf, dtype=np.float32)
    free = np.where(edges, 0, 255).astype(np.uint8)
    out = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.asarray(out, dtype=np.float32)


@dataclass
class Boundary:
    """Boundary match counts per tolerance: matched scored, scored, matched reference, reference."""

    counts: NDArray[np.int64] = field(
        default_factory=lambda: np.zeros((len(TOLERANCES), 4), np.int64)
    )

    def add(
        self, reference: Mask, scored: Mask, ref_distance: NDArray[np.float32] | None = None
    ) -> None:
        """Add one frame; `ref_distance` is `distance_to(boundary(reference))` if known."""
        ref_b = boundary(reference)
        got_b = boundary(np.where(reference == IGNORE, np.uint8(IGNORE), scored).astype(np.uint8))
        d_ref = distance_to(ref_b) if ref_distance is None else ref_distance
        d_got = distance_to(got_b)
        n_got, n_ref = int(got_b.sum()), int(ref_b.sum())
        for i, tol in enumerate(TOLERANCES):
            hit_got = int(np.count_nonzero(d_ref[got_b] <= tol))
            hit_ref = int(np.count_nonzero(d_got[ref_b] <= tol))
            self.counts[i] += (hit_got, n_got, hit_ref, n_ref)

    def __iadd__(self, other: Boundary) -> Boundary:
        self.counts += other.counts
        return self

    def f1(self) -> dict[str, float]:
        """Return the boundary F1 per tolerance, keys like `2px` (NaN with no boundaries)."""
        out = {}
        for i, tol in enumerate(TOLERANCES):
            hit_got, n_got, hit_ref, n_ref = (int(v) for v in self.counts[i])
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
