"""Pose plausibility checks, always on: heading vs course over ground, roll and pitch, clocks.

Labels are only as good as the poses, so no pose source is used unchecked. While the robot
drives faster than a threshold on a nearly straight stretch, the direction of its fixes (the
course over ground) is the base's yaw; the median difference between the two says whether
the heading source, its mount or the antenna baseline is wrong. Samples whose offset is more
than 90 deg from the dominant one are driving in reverse, told apart by the fix motion (the
dominant direction of travel), and left out of the median. A level field robot's median roll
and pitch are small; a large one is an IMU mount error. Every figure is returned as a plain
dict for the summary and dataset.json; `enforce` refuses with one line naming the rig key.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autolabel.errors import PoseCheckError
from autolabel.rig import Checks
from autolabel.sync.trajectory import rotate_rpy
from autolabel.transform import wrap_angle

__all__ = [
    "align_to_course",
    "clock_offsets",
    "describe_checks",
    "enforce",
    "gps_time_shift",
    "heading_check",
    "mixed_clocks",
    "tilt_check",
]

F64 = NDArray[np.float64]

WINDOW_S = 2.0
"""Seconds of fixes per course-over-ground sample (long enough to average GNSS noise)."""
STRAIGHT = math.radians(5.0)
"""A stretch is nearly straight when the heading source turns less than this over it."""
GPS_UTC_S = 18.0
"""GPS time runs this far ahead of UTC (leap seconds since 1980, as of 2017)."""


def _deg(a: float) -> float:
    return round(math.degrees(a), 4)


def heading_check(
    fix_ns: ArrayLike,
    fix_xyz: ArrayLike,
    heading_ns: ArrayLike,
    yaw: ArrayLike,
    min_speed: float,
    window_s: float = WINDOW_S,
    lever_arm: ArrayLike = (0.0, 0.0, 0.0),
    pitch: ArrayLike | None = None,
    roll: ArrayLike | None = None,
) -> dict[str, Any]:
    """Compare the base yaw with the course over ground of the fixes (local frame, radians).

    The fixes are moved to the base first (`lever_arm`, the antenna in the base frame) with
    the whole attitude (`pitch`, `roll` at `heading_ns`; NaN: level), as the trajectory does: an
    antenna 0.5 m ahead, turning 5 deg over a 2 s stretch, bends its course by 2.5 deg; one
    1.25 m up rolling 2.7 deg moves 6 cm across a 1 m stretch (3.4 deg), which only a long
    drive's median averages out.

    Returns samples (straight stretches used), reverse (of them, driven in reverse), and, with
    samples, median_offset_deg (course over ground minus base yaw, forwards), spread_deg (1.4826
    x the median absolute deviation) and min_speed_m_s.
    """
    t = np.asarray(fix_ns, dtype=np.int64)
    p = np.asarray(fix_xyz, dtype=np.float64).reshape(-1, 3)
    th = np.asarray(heading_ns, dtype=np.int64)
    y = np.unwrap(np.asarray(yaw, dtype=np.float64))
    out: dict[str, Any] = {"samples": 0, "reverse": 0, "min_speed_m_s": min_speed}
    if t.size < 2 or th.size < 2:
        return out
    lever = np.asarray(lever_arm, dtype=np.float64).reshape(3)
    if lever.any():
        # the base attitude at each fix (flat beyond the samples)
        r, q = (np.interp(t, th, np.nan_to_num(np.asarray(a, float) if a is not None else 0 * y))
                for a in (roll, pitch))  # fmt: skip
        p = p - rotate_rpy(r, q, np.interp(t, th, y), lever)
    i = np.arange(t.size)
    j = np.searchsorted(t, t + round(window_s * 1e9))
    ok = j < t.size
    i, j = i[ok], j[ok]
    dt = (t[j] - t[i]) / 1e9
    step = p[j, :2] - p[i, :2]
    fast = np.hypot(step[:, 0], step[:, 1]) > min_speed * dt
    covered = (t[i] >= th[0]) & (t[j] <= th[-1])
    turn = np.abs(np.interp(t[j], th, y) - np.interp(t[i], th, y))
    use = fast & covered & (turn < STRAIGHT)
    if not use.any():
        return out
    mid = t[i[use]] + (t[j[use]] - t[i[use]]) // 2
    cog = np.arctan2(step[use, 1], step[use, 0])
    d = wrap_angle(cog - np.interp(mid, th, y))
    # the dominant direction of travel relative to the heading: the axis of the offsets, on
    # the side that holds most of them
    axis = 0.5 * math.atan2(float(np.mean(np.sin(2 * d))), float(np.mean(np.cos(2 * d))))
    near = np.abs(wrap_angle(d - axis)) < math.pi / 2
    mode = axis if near.sum() * 2 >= d.size else axis + math.pi
    forward = np.abs(wrap_angle(d - mode)) < math.pi / 2
    rel = wrap_angle(d[forward] - mode)
    median = float(wrap_angle(mode + np.median(rel)))
    mad = float(np.median(np.abs(wrap_angle(d[forward] - median))))
    out.update(
        samples=int(d.size),
        reverse=int(d.size - forward.sum()),
        median_offset_deg=_deg(median),
        spread_deg=_deg(1.4826 * mad),
    )
    return out


def tilt_check(pitch: ArrayLike, roll: ArrayLike) -> dict[str, Any]:
    """Return the median |roll| and |pitch| (degrees) of the samples that measure them."""
    out: dict[str, Any] = {}
    for name, a in (("roll", roll), ("pitch", pitch)):
        v = np.asarray(a, dtype=np.float64)
        v = v[np.isfinite(v)]
        out[f"median_abs_{name}_deg"] = _deg(float(np.median(np.abs(v)))) if v.size else None
    return out


def clock_offsets(samples: dict[str, tuple[Sequence[int], Sequence[int]]]) -> dict[str, Any]:
    """Return per topic the median header - receive stamp offset (s) and what it looks like."""
    out: dict[str, Any] = {}
    for topic, (r, h) in samples.items():
        rr, hh = np.asarray(r, dtype=np.int64), np.asarray(h, dtype=np.int64)
        good = hh > 0
        if not good.any():
            out[topic] = {"offset_s": None, "looks_like": "no header stamps"}
            continue
        off = float(np.median(hh[good] - rr[good])) / 1e9
        looks = "receive clock"
        if abs(off - GPS_UTC_S) < 1.0:
            looks = "GPS time (18 s ahead of UTC)"
        elif abs(off) >= 2.0:
            looks = "another clock"
        out[topic] = {"offset_s": round(off, 6), "looks_like": looks}
    return out


def gps_time_shift(offsets: dict[str, Any], topic: str, image_topic: str | None) -> int:
    """Return the ns to add to `topic`'s header stamps when they are GPS time, else 0.

    A GNSS topic whose header stamps run 18 s (the leap seconds) ahead of the receive clock,
    while the camera's (when known) do not, is stamped in GPS time; it is corrected to UTC.
    """
    this = offsets.get(topic, {})
    if not str(this.get("looks_like", "")).startswith("GPS time"):
        return 0
    cam = offsets.get(image_topic or "", {}).get("offset_s")
    if cam is not None and abs(cam - GPS_UTC_S) < 1.0:
        return 0  # the camera is on GPS time too: the clocks agree
    return -round(GPS_UTC_S * 1e9)


def mixed_clocks(
    where: str, offsets: dict[str, Any], tolerance_s: float, reference: str | None = None
) -> str | None:
    """Return a note when header stamps of the topics come from different clocks, else None.

    Each topic is compared with the `reference` topic (the camera's), else with the topic
    closest to the receive clock. The auto clock never mixes them (it falls back to the
    receive clock); a forced `--clock header` is obeyed, and this note says what it mixes.
    """
    known = {t: c["offset_s"] for t, c in offsets.items() if c.get("offset_s") is not None}
    if len(known) < 2:
        return None
    closest = min(known.values(), key=abs)
    ref = known.get(reference or "", closest)
    against = reference if reference in known else "the closest topic"
    for topic, off in known.items():
        if abs(off - ref) > tolerance_s:
            return (
                f"{where}: --clock header mixes clocks: {topic} header stamps are {off:+.3f} s off "
                f"the receive clock ({offsets[topic]['looks_like']}), {against} {ref:+.3f} s; "
                "poses will be off by the difference: use --clock auto or receive"
            )
    return None


def align_to_course(
    where: str,
    topic: str,
    why: str,
    base: tuple[F64, F64, F64],
    checks: dict[str, Any],
    limits: Checks,
) -> tuple[tuple[F64, F64, F64], str]:
    """Turn a yaw that is not earth-referenced onto the course over ground by its median offset.

    Returns the shifted (yaw, pitch, roll) and a note; records `aligned_offset_deg` in `checks`.

    Raises:
        PoseCheckError: when no straight stretch was driven fast enough to measure the offset.
    """
    h = checks["heading"]
    if not h.get("samples"):
        raise PoseCheckError(
            f"{where}: the yaw of {topic} is not earth-referenced ({why}) and the robot never "
            f"drove straight faster than {limits.min_speed} m/s to align it with the course over "
            "ground; use a GNSS heading, --heading-topic none, or set "
            "[attitude].earth_referenced = true if it is"
        )
    offset = math.radians(float(h["median_offset_deg"]))
    checks["aligned_offset_deg"] = h["median_offset_deg"]
    note = (
        f"{where}: the yaw of {topic} is not earth-referenced ({why}): aligned to the course over "
        f"ground by {h['median_offset_deg']:+.1f} deg (spread {h['spread_deg']:.1f} deg)"
    )
    return (wrap_angle(base[0] + offset), base[1], base[2]), note


def _cause(offset_deg: float, spread_deg: float, baseline: bool) -> str:
    a = abs(offset_deg)
    if spread_deg > 20:
        return "a heading in the wrong convention (NED read as ENU) or not earth-referenced"
    if a > 150:
        what = (
            "the antenna baseline reversed (swapped antennas)" if baseline else "a reversed heading"
        )
        return f"{what}, or a drive made entirely in reverse"
    if 60 < a < 120:
        return "a baseline across the robot" if baseline else "a sensor mounted sideways"
    return "the antenna baseline direction" if baseline else "the sensor's mount"


def enforce(
    checks: dict[str, Any],
    limits: Checks,
    *,
    where: str,
    topic: str,
    baseline: bool,
    heading_offset_deg: float,
    accept_heading_offset: bool,
    accept_tilt: bool,
) -> None:
    """Refuse (PoseCheckError, one line) a heading or tilt that fails its check, unless accepted.

    `heading_offset_deg` is the rig's current `[gnss].heading_offset_deg`, for the fix.
    """
    # a wrong tilt makes the yaw meaningless too: it is named first
    t = checks.get("tilt", {})
    for name in ("roll", "pitch") if not (accept_tilt or limits.accept_tilt) else ():
        value = t.get(f"median_abs_{name}_deg")
        if value is not None and value > math.degrees(limits.max_tilt):
            raise PoseCheckError(
                f"{where}: the base's median |{name}| from {topic} is {value:.1f} deg; likely the "
                "IMU mount (the sensor frame is not the base frame): give [attitude].rpy_deg or "
                "from_tf = true, or pass --accept-tilt"
            )
    h = checks.get("heading", {})
    if h.get("samples") and not (accept_heading_offset or limits.accept_heading_offset):
        off, spread = float(h["median_offset_deg"]), float(h["spread_deg"])
        if abs(off) > math.degrees(limits.max_heading_offset):
            key = "[gnss].secondary_antenna_xyz" if baseline else "[attitude].rpy_deg"
            raise PoseCheckError(
                f"{where}: the heading from {topic} is {off:+.1f} deg off the course over ground "
                f"(median of {h['samples']} straight stretches, spread {spread:.1f} deg); likely "
                f"{_cause(off, spread, baseline)}: fix {key}, or set [gnss].heading_offset_deg = "
                f"{heading_offset_deg + off:.1f}, or pass --accept-heading-offset"
            )


def describe_checks(checks: dict[str, Any]) -> str:
    """Return the figures of one recording's checks (as dataset.json has them) as one line.

    The extract summary prints it and the contact sheet shows it, so a wrong mount or clock
    can be seen where the labels are looked at.
    """
    parts = []
    h = checks.get("heading", {})
    if h.get("samples"):
        parts.append(
            f"heading {h['median_offset_deg']:+.1f} deg off the course over ground "
            f"(spread {h['spread_deg']:.1f} deg, {h['samples']} stretches, {h['reverse']} reverse)"
        )
    elif h:
        parts.append("heading not checked (no straight stretch driven fast enough)")
    t = checks.get("tilt", {})
    tilt = [f"|{k}| {t[f'median_abs_{k}_deg']:.1f} deg" for k in ("roll", "pitch")
            if t.get(f"median_abs_{k}_deg") is not None]  # fmt: skip
    if tilt:
        parts.append("median " + ", ".join(tilt))
    offsets = [
        f"{topic} {c['offset_s']:+.3f} s" for topic, c in checks.get("clock_offsets", {}).items()
        if c.get("offset_s") is not None
    ]  # fmt: skip
    if offsets:
        parts.append("header - receive: " + ", ".join(offsets))
    return "; ".join(parts)
