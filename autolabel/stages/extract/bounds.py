"""The extract's time window: `--start` and `--end` as seconds from the start or ISO 8601 times."""

from __future__ import annotations

import math
from datetime import UTC, datetime

from autolabel.errors import ExtractError

__all__ = ["TimeBound", "bound_ns", "parse_time_bound"]

TimeBound = float | str
"""A time window's end: seconds from a recording's start, or an absolute ISO 8601 time."""


def parse_time_bound(value: object, name: str = "start") -> TimeBound:
    """Return seconds (a number, or text that is one) or a checked ISO 8601 time as given.

    Absolute times are on the recording's own clock, the one `autolabel info` prints: UTC
    unless the text names a zone (`2024-06-01T10:15:30Z`, `2024-06-01 12:15:30+02:00`).

    >>> parse_time_bound("12.5"), parse_time_bound("2024-06-01 10:15:30")
    (12.5, '2024-06-01 10:15:30')
    """
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ExtractError(f"--{name} {value}: give seconds or a time (2024-06-01T10:15:30Z)")
        return float(value)
    text = str(value).strip()
    try:
        return float(text)
    except ValueError:
        pass
    _absolute_ns(text, name)
    return text


def _absolute_ns(text: str, name: str) -> int:
    """Return an ISO 8601 time as nanoseconds since the epoch (UTC when it names no zone)."""
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00").replace("z", "+00:00"))
    except ValueError:
        raise ExtractError(
            f"--{name} {text!r}: give seconds from the recording's start or an absolute time "
            "like 2024-06-01T10:15:30Z (as `autolabel info` prints, UTC)"
        ) from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    delta = t - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


def bound_ns(bound: TimeBound | None, start_ns: int, name: str = "start") -> int | None:
    """Return a window end in recording time (ns): seconds after `start_ns`, or absolute."""
    if bound is None:
        return None
    if isinstance(bound, str):
        return _absolute_ns(bound, name)
    return start_ns + round(bound * 1e9)
