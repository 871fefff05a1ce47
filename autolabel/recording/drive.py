"""Drives recorded in several files: files whose time ranges overlap are one drive.

Real robots often record the camera and the GNSS in separate bags of one drive, in any mix
of containers (ROS 1, ROS 2 db3, MCAP). `group_drives` joins recordings (already grouped
into split files by `containers.group_recordings`) whose receive-time ranges overlap into one
`Recording` with `parts`, which `RecordingReader` reads as one time-ordered stream. Split
files and separate drives do not overlap, so they stay as they are.
"""

from __future__ import annotations

from collections.abc import Sequence

from rosbags.interfaces.typing import Typesdict

from autolabel.recording.containers import Recording
from autolabel.recording.reader import RecordingReader

__all__ = ["group_drives"]


def _span(rec: Recording, extra_types: Typesdict | None) -> tuple[int, int]:
    with RecordingReader(rec, extra_types) as reader:
        return reader.start_ns, reader.end_ns


def group_drives(
    recordings: Sequence[Recording], extra_types: Typesdict | None = None
) -> list[Recording]:
    """Return the drives of `recordings`: those whose time ranges overlap become one.

    A joined drive keeps the name of its first recording (in the order given), lists every
    file in `paths` and its members in `parts`; the others are returned unchanged, in order.
    """
    if len(recordings) < 2:
        return list(recordings)
    spans = [_span(r, extra_types) for r in recordings]
    group = list(range(len(recordings)))  # each recording's drive: the index of its first

    def root(i: int) -> int:
        while group[i] != i:
            i = group[i]
        return i

    for i in range(len(recordings)):
        for j in range(i + 1, len(recordings)):
            (a0, a1), (b0, b1) = spans[i], spans[j]
            if a0 <= b1 and b0 <= a1 and a1 > 0 and b1 > 0:
                ri, rj = root(i), root(j)
                group[max(ri, rj)] = min(ri, rj)
    drives: list[Recording] = []
    for i, rec in enumerate(recordings):
        if root(i) != i:
            continue
        members = [r for j, r in enumerate(recordings) if root(j) == i]
        if len(members) == 1:
            drives.append(rec)
            continue
        paths = tuple(p for m in members for p in m.paths)
        container = "+".join(dict.fromkeys(m.container for m in members))
        drives.append(Recording(rec.name, paths, container, tuple(members)))
    return drives
