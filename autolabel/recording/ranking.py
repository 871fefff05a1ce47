"""Heading candidates of a recording, ranked: which source is the best heading.

Dual-antenna / GNSS attitude > GNSS-INS > earth-referenced IMU > fused odometry > wheel
odometry. `info` shows the ranking with each source's frame and whether its yaw is
earth-referenced; extract picks the first when no heading topic is given and it ranks alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from autolabel.recording.gnss import BASELINE_KINDS, HEADING_KINDS_BY_TYPE, HeadingTable

__all__ = ["HeadingCandidate", "best_heading", "rank_headings"]

SOURCES = {
    1: "dual-antenna GNSS attitude",
    2: "GNSS-INS",
    3: "earth-referenced IMU",
    4: "fused odometry",
    5: "wheel odometry",
}
"""Rank -> what a source of that rank is."""


@dataclass(frozen=True)
class HeadingCandidate:
    """One heading topic, what it is and how it ranks (1 is best)."""

    topic: str
    msgtype: str
    kind: str
    frame_id: str
    """The sensor frame (header.frame_id; an Odometry's child_frame_id)."""
    world_frame: str
    """An Odometry's header.frame_id (its world), else ''."""
    earth_referenced: bool
    rank: int

    @property
    def source(self) -> str:
        """What kind of source this is, in words."""
        return SOURCES[self.rank]


def _rank(kind: str, world_frame: str) -> int:
    if kind in BASELINE_KINDS:
        return 1
    if kind == "gpsfix":
        return 2
    if kind != "odometry":
        return 3
    return 5 if not world_frame or "odom" in world_frame else 4


def rank_headings(reader: Any, limit: int = 20) -> list[HeadingCandidate]:
    """Return the heading topics with messages, best first (their first valid message read)."""
    out = []
    for info in reader.topics.values():
        if info.kind != "heading" or not info.msgcount:
            continue
        kind = HEADING_KINDS_BY_TYPE[info.msgtype]
        table = HeadingTable(kind)
        for i, m in enumerate(reader.messages([info.name])):
            if m.msg is not None:
                table.add(m.receive_ns, m.msg)
            if len(table) or i >= limit:
                break
        rank = _rank(kind, table.world_frame)
        out.append(
            HeadingCandidate(
                info.name, info.msgtype, kind, table.frame_id, table.world_frame,
                kind != "odometry", rank,
            )
        )  # fmt: skip
    return sorted(out, key=lambda c: (c.rank, c.topic))


def best_heading(candidates: list[HeadingCandidate]) -> str | None:
    """Return the topic that ranks first alone, or None (no candidate, or a tie)."""
    if not candidates:
        return None
    top = [c for c in candidates if c.rank == candidates[0].rank]
    return top[0].topic if len(top) == 1 else None
