"""One recording's GNSS track: fixes and heading read first, filtered, synchronised.

`read_track` reads the (small) fix, heading and camera_info topics of a recording, decides
which clock to trust, filters fixes by status and accuracy, converts headings to the base's
attitude in the local frame (grid convergence and the dual-antenna baseline included) and
builds the `Trajectory` that the frames are then interpolated on, with the plausibility
checks' figures (`sync.checks`).

Long because reading, clock choice, fix filtering and attitude conversion share one pass's
state and read best top to bottom.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.errors import BagError, SyncError
from autolabel.geo import LocalFrame
from autolabel.recording.gnss import (
    BASELINE_KINDS,
    HEADING_KINDS_BY_TYPE,
    FixTable,
    HeadingTable,
    base_attitude,
    earth_referenced,
    header_stamp_ns,
)
from autolabel.recording.mounts import resolve_mount, rpy_deg
from autolabel.recording.reader import RecordingReader
from autolabel.rig import AttitudeMount, Checks, GnssRig
from autolabel.sync.checks import (
    align_to_course,
    clock_offsets,
    gps_time_shift,
    heading_check,
    mixed_clocks,
    tilt_check,
)
from autolabel.sync.trajectory import Trajectory, course_over_ground, sort_unique

__all__ = ["PLAUSIBLE_OFFSET_S", "Track", "camera_only_track", "choose_clock", "read_track"]

F64 = NDArray[np.float64]

PLAUSIBLE_OFFSET_S = 2.0
"""Header stamps are trusted when non-zero and within this (median) of the receive time."""

COURSE_OVER_GROUND = "course_over_ground"


def plausible(receive_ns: Sequence[int], header_ns: Sequence[int]) -> tuple[bool, str]:
    """Return whether header stamps look like the recording clock, and why not."""
    r = np.asarray(receive_ns, dtype=np.int64)
    h = np.asarray(header_ns, dtype=np.int64)
    if r.size == 0:
        return True, ""
    zeros = int(np.count_nonzero(h <= 0))
    if zeros:
        return False, f"{zeros} of {h.size} header stamps are 0"
    offset = float(np.median(h - r)) / 1e9
    if abs(offset) > PLAUSIBLE_OFFSET_S:
        return False, f"header stamps are {offset:+.1f} s off the recording clock"
    return True, ""


def choose_clock(
    requested: str, samples: dict[str, tuple[Sequence[int], Sequence[int]]]
) -> tuple[str, str]:
    """Return ('header' | 'receive', why) for a recording.

    `samples` maps each topic that has headers to (receive stamps, header stamps). 'auto'
    takes the header clock only when every topic's stamps are plausible.
    """
    if requested in {"header", "receive"}:
        return requested, f"--clock {requested}"
    for topic, (r, h) in samples.items():
        ok, why = plausible(r, h)
        if not ok:
            return "receive", f"{topic}: {why}"
    return "header", "header stamps agree with the recording clock"


@dataclass
class Track:
    """The GNSS side of one recording, ready to place frames."""

    fix_topic: str
    heading_topic: str | None
    heading_source: str
    clock: str
    clock_reason: str
    fixes: FixTable
    fix_stamp_ns: NDArray[np.int64]
    """Stamp of every fix on the chosen clock (recording order)."""
    fix_xyz: F64
    """(N, 3) local antenna positions of every fix (recording order)."""
    fix_reason: list[str]
    """'' for fixes used, else why each was rejected."""
    headings: HeadingTable | None
    heading_stamp_ns: NDArray[np.int64]
    """Stamps of the valid heading samples, sorted (or course-over-ground stamps)."""
    heading_order: NDArray[np.int64]
    """Indices into `headings` of the sorted samples."""
    heading_base: tuple[F64, F64, F64]
    """Base (yaw local, pitch, roll) of every valid heading sample."""
    trajectory: Trajectory | None
    camera_info: Any = None
    counts: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    checks: dict[str, Any] = field(default_factory=dict)
    """Plausibility figures: heading vs course over ground, tilt, clock offsets, the mount."""


def _frame_for(
    frame: LocalFrame | None,
    make_frame: Callable[[float, float, float], LocalFrame],
    t: FixTable,
    used: NDArray[np.bool_],
) -> LocalFrame:
    if frame is not None:
        return frame
    i = int(np.flatnonzero(used)[0])
    return make_frame(t.lat[i], t.lon[i], t.alt[i])


def read_track(
    reader: RecordingReader,
    fix_topic: str,
    heading_topic: str | None,
    info_topic: str | None,
    gnss: GnssRig,
    frame: LocalFrame | None,
    make_frame: Callable[[float, float, float], LocalFrame],
    *,
    clock: str = "auto",
    image_header_samples: tuple[Sequence[int], Sequence[int]] | None = None,
    image_topic: str | None = None,
    min_status: int = 0,
    max_std: float | None = None,
    max_gap: float = 0.3,
    max_heading_gap: float = 1.0,
    mount: AttitudeMount | None = None,
    limits: Checks | None = None,
    advance: Callable[[int], None] | None = None,
) -> tuple[Track, LocalFrame]:
    """Read and synchronise the GNSS topics of one recording.

    `frame` is the dataset's local frame, or None to make one (with `make_frame`) at the
    first usable fix. `mount` says how the heading sensor sits in the base frame; `limits`
    set the checks, whose figures are in `Track.checks`. Returns the track and the local frame.

    Raises:
        BagError: for an empty or unusable fix or heading topic.
        SyncError: when fewer than two fixes pass the filters.
    """
    rec = reader.recording
    fixes = FixTable()
    kind = HEADING_KINDS_BY_TYPE[reader.topic(heading_topic).msgtype] if heading_topic else None
    headings = HeadingTable(kind) if kind else None
    camera_info = None
    corrupt: Counter[str] = Counter()
    topics = [t for t in (fix_topic, heading_topic, info_topic) if t]
    for m in reader.messages(topics):
        if advance:
            advance(1)
        if m.msg is None:
            corrupt[m.topic] += 1
            continue
        if m.topic == fix_topic:
            fixes.add(m.receive_ns, m.msg)
        elif m.topic == heading_topic and headings is not None:
            headings.add(m.receive_ns, m.msg)
        elif m.topic == info_topic and camera_info is None:
            camera_info = m.msg
    if not len(fixes):
        raise BagError(
            f"{rec}: fix topic {fix_topic} has no decodable messages ({corrupt[fix_topic]} corrupt)"
        )

    header_samples: dict[str, tuple[Sequence[int], Sequence[int]]] = {
        fix_topic: (fixes.receive_ns, fixes.header_ns)
    }
    if headings is not None and heading_topic and headings.has_header and len(headings):
        header_samples[heading_topic] = (headings.receive_ns, headings.header_ns)
    if image_header_samples is not None and image_topic:
        header_samples[image_topic] = image_header_samples
    plaus: dict[str, Any] = {"clock_offsets": clock_offsets(header_samples)}
    early_notes: list[str] = []
    shifts: dict[str, int] = {}
    for topic, table in ((fix_topic, fixes), (heading_topic, headings)):
        shift = gps_time_shift(plaus["clock_offsets"], topic or "", image_topic)
        if shift and table is not None and topic:  # a receiver stamping GPS time: back to UTC
            shifts[topic] = shift
            header_samples[topic] = (table.receive_ns, [h + shift for h in table.header_ns])
            plaus["clock_offsets"][topic]["corrected_s"] = shift / 1e9
            early_notes.append(
                f"{rec.name}: {topic} header stamps are GPS time: corrected by {shift / 1e9:+.0f} s"
            )
    chosen, why = choose_clock(clock, header_samples)
    if chosen == "header":
        reference = image_topic if image_header_samples is not None else None
        mixed = mixed_clocks(rec.name, plaus["clock_offsets"], PLAUSIBLE_OFFSET_S, reference)
        if mixed:
            early_notes.append(mixed)

    receive = np.asarray(fixes.receive_ns, dtype=np.int64)
    stamps = (
        np.asarray(fixes.header_ns, dtype=np.int64) + shifts.get(fix_topic, 0)
        if chosen == "header"
        else receive
    )
    lat, lon, alt = (np.asarray(a, dtype=np.float64) for a in (fixes.lat, fixes.lon, fixes.alt))
    status = np.asarray(fixes.status, dtype=np.int64)
    std = fixes.horizontal_std()
    reason = np.full(len(fixes), "", dtype="<U20")
    checks = [
        (~(np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt)), "not_finite"),
        ((np.abs(lat) > 90) | (np.abs(lon) > 180), "out_of_range"),
        (status < min_status, "status"),
    ]
    if max_std is not None:
        checks.append((~(std <= max_std), "std"))
    if chosen == "header" and clock == "auto":
        checks.append((np.abs(stamps - receive) > PLAUSIBLE_OFFSET_S * 1e9, "implausible_stamp"))
    for bad, r in checks:  # the first failing check names the reason
        reason[bad & (reason == "")] = r
    used = reason == ""
    order, _ = sort_unique(np.where(used, stamps, -1))
    order = order[used[order]]
    duplicated = np.ones(len(fixes), dtype=bool)
    duplicated[order] = False
    reason[used & duplicated] = "duplicate_stamp"
    used = reason == ""
    if used.sum() < 2:
        tally = Counter(str(r) for r in reason if r)
        rejected = ", ".join(f"{n} {r}" for r, n in sorted(tally.items())) or "none"
        raise SyncError(
            f"{rec}: {int(used.sum())} of {len(fixes)} fixes on {fix_topic} pass the filters "
            f"(rejected: {rejected}); at least 2 are needed: check --min-status and --max-std"
        )
    frame = _frame_for(frame, make_frame, fixes, used)
    # Only positions on the globe are converted: one garbage fix must not fail the others.
    on_globe = ~np.isin(reason, ("not_finite", "out_of_range"))
    xyz = np.full((len(fixes), 3), np.nan)
    xyz[on_globe] = frame.to_local(lat[on_globe], lon[on_globe], alt[on_globe])

    fix_ns, fix_xyz = stamps[order], xyz[order]
    out_of_order = int(np.count_nonzero(np.diff(stamps[used]) < 0))
    notes: list[str] = early_notes
    heading_ns = np.zeros(0, dtype=np.int64)
    horder = np.zeros(0, dtype=np.int64)
    base: tuple[F64, F64, F64] = (np.zeros(0), np.zeros(0), np.zeros(0))
    if headings is not None and kind is not None:
        if not len(headings):
            raise BagError(
                f"{rec}: heading topic {heading_topic} has no valid samples ({headings.invalid} "
                "marked invalid by the receiver); use --heading-topic none for course over ground"
            )
        h_stamps = np.asarray(
            headings.header_ns if chosen == "header" else headings.receive_ns, dtype=np.int64
        ) + (shifts.get(heading_topic or "", 0) if chosen == "header" else 0)
        horder, _ = sort_unique(h_stamps)
        r_mount = resolve_mount(reader, mount, headings.frame_id, heading_topic or "")
        baseline_yaw = gnss.baseline_yaw
        if r_mount is not None and kind in BASELINE_KINDS:
            baseline_yaw = float(np.arctan2(r_mount[1, 0], r_mount[0, 0]))
        plaus["mount"] = {
            "frame_id": headings.frame_id,
            "rpy_deg": None if r_mount is None else rpy_deg(r_mount),
            "from_tf": bool(mount and mount.from_tf),
        }
        yaw, pitch, roll = base_attitude(
            kind,
            np.asarray(headings.yaw)[horder],
            np.asarray(headings.pitch)[horder],
            np.asarray(headings.roll)[horder],
            baseline_yaw,
            gnss.heading_offset,
            None if kind in BASELINE_KINDS else r_mount,
        )
        heading_ns = h_stamps[horder]
        at_lat = np.interp(heading_ns, fix_ns, lat[order])
        at_lon = np.interp(heading_ns, fix_ns, lon[order])
        base = (frame.local_yaw(at_lat, at_lon, yaw), pitch, roll)
        source = reader.topic(heading_topic or "").msgtype
        lim = limits or Checks()
        lever = gnss.antenna_xyz
        plaus["heading"] = heading_check(
            fix_ns, fix_xyz, heading_ns, base[0], lim.min_speed, lever_arm=lever,
            pitch=base[1], roll=base[2],
        )  # fmt: skip
        plaus["tilt"] = tilt_check(pitch, roll)
        earth, why_not = earth_referenced(kind, headings.world_frame, mount)
        plaus["earth_referenced"] = earth
        if not earth:
            base, note = align_to_course(str(rec), heading_topic or "", why_not, base, plaus, lim)
            plaus["heading"] = heading_check(
                fix_ns, fix_xyz, heading_ns, base[0], lim.min_speed, lever_arm=lever,
                pitch=base[1], roll=base[2],
            )  # fmt: skip
            plaus["heading"]["aligned_offset_deg"] = plaus["aligned_offset_deg"]
            notes.append(note)
    else:
        heading_ns, cog = course_over_ground(fix_ns, fix_xyz)
        base = (cog, np.full(cog.shape, np.nan), np.full(cog.shape, np.nan))
        source = COURSE_OVER_GROUND
        notes.append(
            f"{rec.name}: no heading topic: yaw is the course over ground between fixes "
            "(valid only while driving forwards)"
        )
    trajectory = None
    if heading_ns.size:
        trajectory = Trajectory(
            fix_ns,
            fix_xyz,
            heading_ns,
            *base,
            lever_arm=gnss.antenna_xyz,
            fix_status=status[order],
            horizontal_std=std[order],
            max_gap=max_gap,
            max_heading_gap=max_heading_gap,
            heading_source=source,
        )
    else:
        notes.append(f"{rec.name}: no heading samples (the robot never moved): no poses")
    counts: dict[str, Any] = {
        "fixes": len(fixes),
        "fixes_used": int(used.sum()),
        "fixes_rejected": dict(sorted(Counter(r for r in reason if r).items())),
        "fixes_out_of_order": out_of_order,
        "heading_samples": int(heading_ns.size),
        "heading_invalid": headings.invalid if headings is not None else 0,
        "corrupt_messages": dict(sorted(corrupt.items())),
    }
    track = Track(
        fix_topic=fix_topic, heading_topic=heading_topic, heading_source=source, clock=chosen,
        clock_reason=why, fixes=fixes, fix_stamp_ns=stamps, fix_xyz=xyz, fix_reason=list(reason),
        headings=headings, heading_stamp_ns=heading_ns, heading_order=horder, heading_base=base,
        trajectory=trajectory, camera_info=camera_info, counts=counts, notes=notes,
        checks=plaus,
    )  # fmt: skip
    return track, frame


def camera_only_track(
    reader: RecordingReader,
    info_topic: str | None,
    image_topic: str,
    image_samples: tuple[Sequence[int], Sequence[int]],
    clock: str = "auto",
) -> Track:
    """Return the track of a recording with a camera and no GNSS: no fixes, no trajectory."""
    chosen, why = choose_clock(clock, {image_topic: image_samples})
    camera_info = None
    if info_topic:
        camera_info = next((m.msg for m in reader.messages([info_topic]) if m.msg), None)
    empty = np.zeros(0)
    return Track(
        fix_topic="", heading_topic=None, heading_source="none", clock=chosen, clock_reason=why,
        fixes=FixTable(), fix_stamp_ns=np.zeros(0, np.int64), fix_xyz=np.zeros((0, 3)),
        fix_reason=[], headings=None, heading_stamp_ns=np.zeros(0, np.int64),
        heading_order=np.zeros(0, np.int64), heading_base=(empty, empty, empty),
        trajectory=None, camera_info=camera_info,
        counts={"fixes": 0, "fixes_used": 0, "heading_samples": 0},
        checks={"clock_offsets": clock_offsets({image_topic: image_samples})},
    )  # fmt: skip


def image_header_samples(
    reader: RecordingReader, topic: str, limit: int = 20
) -> tuple[list[int], list[int]]:
    """Return (receive, header) stamps of the first `limit` decodable messages of `topic`."""
    receive: list[int] = []
    header: list[int] = []
    for m in reader.messages([topic]):
        if m.msg is None:
            continue
        receive.append(m.receive_ns)
        header.append(header_stamp_ns(m.msg) or 0)
        if len(receive) >= limit:
            break
    return receive, header
