"""What is in a recording: topics with types, counts, rates and time ranges, and their uses."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces.typing import Typesdict

from autolabel.errors import BagError
from autolabel.recording.drive import group_drives
from autolabel.recording.gnss import HEADING_KINDS_BY_TYPE
from autolabel.recording.ranking import HeadingCandidate, best_heading, rank_headings
from autolabel.recording.reader import (
    KIND_OPTIONS,
    Recording,
    RecordingReader,
    group_recordings,
    select_topic,
)
from autolabel.recording.topics import spelled

__all__ = ["RecordingSummary", "TopicSummary", "describe_recordings", "spelled"]


@dataclass(frozen=True)
class TopicSummary:
    """One topic: type, message count, first and last receive time (ns), and its use."""

    name: str
    msgtype: str
    count: int
    first_ns: int | None
    last_ns: int | None
    use: str
    """'image', 'camera_info', 'fix', 'heading (<kind>)' or '' for topics autolabel ignores."""

    @property
    def rate_hz(self) -> float | None:
        """Mean message rate, or None with fewer than two messages."""
        if self.count < 2 or self.first_ns is None or self.last_ns is None:
            return None
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if span > 0 else None


@dataclass(frozen=True)
class RecordingSummary:
    """One recording and what `autolabel extract` would pick from it."""

    recording: Recording
    topics: list[TopicSummary]
    start_ns: int | None
    end_ns: int | None
    choice: dict[str, str] = field(default_factory=dict)
    """Per use ('image', 'fix', 'heading'): the topic chosen automatically, or why none is."""
    headings: list[HeadingCandidate] = field(default_factory=list)
    """The heading candidates, best first."""
    damage: list[str] = field(default_factory=list)
    """One line per file cut short or damaged (what was lost); empty for intact files."""

    def to_dict(self) -> dict[str, Any]:
        """Return the summary as JSON types (`autolabel info --json`): ns times, Hz rates."""
        return {
            "name": self.recording.name,
            "container": self.recording.container,
            "paths": [str(p) for p in self.recording.paths],
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "topics": [
                {
                    "name": t.name,
                    "msgtype": spelled(t.msgtype, self.recording.container),
                    "count": t.count,
                    "first_ns": t.first_ns,
                    "last_ns": t.last_ns,
                    "rate_hz": t.rate_hz,
                    "use": t.use,
                }
                for t in self.topics
            ],
            "heading_candidates": [
                {
                    "rank": c.rank,
                    "topic": c.topic,
                    "msgtype": c.msgtype,
                    "source": c.source,
                    "frame_id": c.frame_id,
                    "world_frame": c.world_frame,
                    "earth_referenced": c.earth_referenced,
                }
                for c in self.headings
            ],
            "choice": dict(self.choice),
            "damage": list(self.damage),
        }


def describe_recordings(
    paths: Sequence[str | Path],
    extra_types: Typesdict | None = None,
    advance: Callable[[int], None] | None = None,
) -> list[RecordingSummary]:
    """Summarise each recording among `paths` (split files grouped into one).

    Raises:
        BagError: for a path that is not a readable recording.
    """
    out = []
    for rec in group_drives(group_recordings(paths), extra_types):
        with RecordingReader(rec, extra_types) as reader:
            ranges = reader.time_ranges(advance)
            topics = []
            for t in reader.topics.values():
                use = t.kind or ""
                if use == "heading":
                    use = f"heading ({HEADING_KINDS_BY_TYPE[t.msgtype]})"
                first, last = ranges.get(t.name, (None, None))
                topics.append(TopicSummary(t.name, t.msgtype, t.msgcount, first, last, use))
            choice: dict[str, str] = {}
            ranked = rank_headings(reader)
            best = best_heading(ranked)
            for kind in ("image", "fix", "heading"):
                if kind == "heading" and best is not None:
                    choice[kind] = best if len(ranked) == 1 else f"{best} (ranks first)"
                    continue
                try:
                    chosen = select_topic(rec, reader.topics, kind, None)
                except BagError:
                    names = [
                        t.name for t in reader.topics.values() if t.kind == kind and t.msgcount
                    ]
                    chosen = f"choose one with {KIND_OPTIONS[kind]}: {', '.join(names)}"
                default = "none (course over ground)" if kind == "heading" else "none"
                choice[kind] = chosen or default
            damage = [d.describe() for d in reader.damage]
        starts = [t.first_ns for t in topics if t.first_ns is not None]
        ends = [t.last_ns for t in topics if t.last_ns is not None]
        out.append(
            RecordingSummary(
                rec,
                topics,
                min(starts, default=None),
                max(ends, default=None),
                choice,
                ranked,
                damage,
            )
        )
    return out
