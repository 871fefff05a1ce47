"""Per-frame scores of a comparison, and their running sums over frames."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.evaluate.metrics import (
    TOLERANCES,
    Mask,
    boundary,
    boundary_counts,
    boundary_f1,
    count_pairs,
    near_boundary,
    pair_index,
    scores,
)


def _union(a: Sequence[int], b: Sequence[int]) -> tuple[int, int, int, int]:
    """Return the box (x, y, w, h) around two boxes (an empty box adds nothing)."""
    boxes = [r for r in (a, b) if r[2] > 0 and r[3] > 0]
    if not boxes:
        return 0, 0, 0, 0
    x0, y0 = min(r[0] for r in boxes), min(r[1] for r in boxes)
    x1, y1 = max(r[0] + r[2] for r in boxes), max(r[1] + r[3] for r in boxes)
    return x0, y0, x1 - x0, y1 - y0


@dataclass(frozen=True, slots=True)
class FrameScore:
    """One frame's comparison: confusion matrices and boundary match counts."""

    cm: NDArray[np.int64]
    band: NDArray[np.int64] | None
    """The confusion matrix without the pixels near reference boundaries (None: no band)."""
    edges: NDArray[np.int64]
    """`boundary_counts` of the frame."""

    @classmethod
    def of(cls, reference: Mask, scored: Mask, band_px: float | None = None) -> FrameScore:
        """Compare two masks of equal shape (the reference may hold `IGNORE`).

        Only the box around the labelled pixels of either mask (grown by the boundary
        tolerance and the band) is looked at: outside it both masks are background, which
        adds to the matrices' background cell and holds no boundary.
        """
        x, y, w, h = _union(cv2.boundingRect(reference), cv2.boundingRect(scored))
        if w == 0 or h == 0:
            cm = np.zeros((3, 3), np.int64)
            cm[0, 0] = reference.size
            edges = np.zeros((len(TOLERANCES), 4), np.int64)
            return cls(cm, None if band_px is None else cm.copy(), edges)
        grow = max(TOLERANCES) + 1 + (math.ceil(band_px) if band_px is not None else 0)
        rows = slice(max(0, y - grow), min(reference.shape[0], y + h + grow))
        cols = slice(max(0, x - grow), min(reference.shape[1], x + w + grow))
        ref, got = reference[rows, cols], scored[rows, cols]
        outside = reference.size - ref.size
        index = pair_index(ref, got)
        cm = count_pairs(index)
        ref_edges = boundary(ref)
        band = None
        if band_px is not None:
            # Scored without the band: all pixels less those near a reference boundary.
            near = near_boundary(ref, band_px, ref_edges).view(np.uint8)
            band = cm - count_pairs(index, near)
            band[0, 0] += outside
        cm[0, 0] += outside
        return cls(cm, band, boundary_counts(ref, got, ref_edges))

    def metrics(self) -> dict[str, Any]:
        """Return the frame's metrics (as `scores`, and `boundary_f1`)."""
        return {**scores(self.cm), "boundary_f1": boundary_f1(self.edges)}


@dataclass
class Tally:
    """Sums of one comparison (scored masks against reference masks) over frames."""

    band_px: float | None = None
    """Pixels within this distance of a reference boundary are also scored apart (None: no)."""
    frames: int = 0
    cm: NDArray[np.int64] = field(default_factory=lambda: np.zeros((3, 3), np.int64))
    band: NDArray[np.int64] = field(default_factory=lambda: np.zeros((3, 3), np.int64))
    edges: NDArray[np.int64] = field(
        default_factory=lambda: np.zeros((len(TOLERANCES), 4), np.int64)
    )

    def score(self, reference: Mask, scored: Mask) -> FrameScore:
        """Compare one frame, add it, and return its own score."""
        one = FrameScore.of(reference, scored, self.band_px)
        self.add(one)
        return one

    def add(self, one: FrameScore) -> None:
        """Add a frame's score."""
        self.frames += 1
        self.cm += one.cm
        self.edges += one.edges
        if one.band is not None:
            self.band += one.band

    def summary(self) -> dict[str, Any]:
        """Return frames, classes, miou, fwiou, pixel_accuracy and boundary_f1."""
        return {"frames": self.frames, **scores(self.cm), "boundary_f1": boundary_f1(self.edges)}

    def band_summary(self) -> dict[str, Any] | None:
        """Return the metrics without the pixels near reference boundaries (None: no band)."""
        if self.band_px is None:
            return None
        return {"px": self.band_px, **scores(self.band)}
