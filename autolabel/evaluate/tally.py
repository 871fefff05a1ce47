"""Running sums of a comparison over frames: confusion matrices and boundary matches."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.evaluate.metrics import (
    Boundary,
    Mask,
    boundary,
    confusion,
    distance_to,
    scores,
)


@dataclass(frozen=True, slots=True)
class FrameScore:
    """One frame's comparison: its confusion matrices and boundary F1."""

    cm: NDArray[np.int64]
    band: NDArray[np.int64] | None
    boundary_f1: dict[str, float]

    def metrics(self) -> dict[str, Any]:
        """Return the frame's metrics (as `scores`, and `boundary_f1`)."""
        return {**scores(self.cm), "boundary_f1": self.boundary_f1}


@dataclass
class Tally:
    """Sums of one comparison (scored masks against reference masks) over frames."""

    band_px: float | None = None
    """Pixels within this distance of a reference boundary are also scored apart (None: no)."""
    frames: int = 0
    cm: NDArray[np.int64] = field(default_factory=lambda: np.zeros((3, 3), np.int64))
    band: NDArray[np.int64] = field(default_factory=lambda: np.zeros((3, 3), np.int64))
    edges: Boundary = field(default_factory=Boundary)

    def add(self, reference: Mask, scored: Mask) -> FrameScore:
        """Add one frame (masks of equal shape); return its own score."""
        d_ref = distance_to(boundary(reference))
        one = Boundary()
        one.add(reference, scored, d_ref)
        cm = confusion(reference, scored)
        band = None
        if self.band_px is not None:
            band = confusion(reference, scored, keep=d_ref > self.band_px)
            self.band += band
        self.frames += 1
        self.cm += cm
        self.edges += one
        return FrameScore(cm, band, one.f1())

    def summary(self) -> dict[str, Any]:
        """Return frames, classes, miou, fwiou, pixel_accuracy and boundary_f1."""
        return {"frames": self.frames, **scores(self.cm), "boundary_f1": self.edges.f1()}

    def band_summary(self) -> dict[str, Any] | None:
        """Return the metrics without the pixels near reference boundaries (None: no band)."""
        if self.band_px is None:
            return None
        return {"px": self.band_px, **scores(self.band)}
