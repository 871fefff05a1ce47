"""The extract stage's parameters."""

from __future__ import annotations

import math
from dataclasses import dataclass

from autolabel.errors import ExtractError
from autolabel.stages.extract.bounds import TimeBound, bound_ns, parse_time_bound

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
    start: TimeBound | None = None
    """Seconds from the start of each recording, or an absolute ISO 8601 time (UTC unless it
    names a zone; see `bounds.parse_time_bound`)."""
    end: TimeBound | None = None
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
        for name in ("start", "end"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, parse_time_bound(v, name))
        lo, hi = self.start, self.end
        if lo is not None and hi is not None and isinstance(lo, str) == isinstance(hi, str):
            a, b = (bound_ns(v, 0, n) for v, n in ((lo, "start"), (hi, "end")))
            if a is not None and b is not None and b <= a:
                raise ExtractError(f"--end {hi} must be after --start {lo}")
