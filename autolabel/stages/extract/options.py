"""The extract stage's parameters."""

from __future__ import annotations

import math
from dataclasses import dataclass

from autolabel.errors import ExtractError

__all__ = ["NO_HEADING", "ExtractOptions"]

NO_HEADING = "none"
"""`heading_topic` value that forces the course-over-ground fallback."""


@dataclass(frozen=True)
class ExtractOptions:
    """Parameters of the extract stage (SI units; seconds, metres)."""

    image_topic: str | None = None
    fix_topic: str | None = None
    heading_topic: str | None = None
    """A heading/attitude topic, or 'none' for course over ground."""
    msg_dir: str | None = None
    every_distance: float | None = None
    every_time: float | None = None
    stride: int = 1
    start: float | None = None
    """Seconds from the start of each recording."""
    end: float | None = None
    min_status: int = 0
    max_std: float | None = None
    clock: str = "auto"
    max_gap: float = 0.3
    max_heading_gap: float = 1.0
    track_only: bool = False
    field: str | None = None
    crs: str | None = None
    accept_heading_offset: bool = False
    """Go on when the heading disagrees with the course over ground (see `sync.checks`)."""
    accept_tilt: bool = False
    """Go on when the median roll or pitch is implausibly large."""

    def __post_init__(self) -> None:
        if self.clock not in {"auto", "header", "receive"}:
            raise ExtractError(f"clock must be auto, header or receive, got {self.clock!r}")
        if self.stride < 1:
            raise ExtractError(f"stride must be >= 1, got {self.stride}")
        for name in ("every_distance", "every_time", "max_std", "max_gap", "max_heading_gap"):
            v = getattr(self, name)
            if v is not None and not (v > 0 and math.isfinite(v)):
                raise ExtractError(f"{name.replace('_', '-')} must be > 0, got {v}")
        if self.start is not None and self.end is not None and self.end <= self.start:
            raise ExtractError(f"end ({self.end} s) must be after start ({self.start} s)")
