"""The ground ahead of a frame, from what the recording holds: the drive's own track, a survey.

`track`: the robot drives over the ground it saw a few seconds earlier, so its own later base
positions (the base origin is on the ground, REP 103; RTK: ~3 cm vertical) trace the profile
along the row, and its roll on the row traces the cross-slope. For a frame, the stretch of
the same drive from 1 m behind the base to the look-ahead's end is taken, as long as it stays
within `corridor` of the row line through the base and heading within 45 degrees of it (a
turn ends it). The profile is the
least-squares polynomial of those heights in the along-row distance s, of the lowest degree
up to a cubic that the data need (a backwards F test against the noise the cubic leaves:
flat ground with RTK noise gets a flat profile, a real curve keeps its terms). A frame with
the usual 0.1-0.25 m spacing has 20-60 samples over 5 m, so 3 cm of RTK noise leaves ~1 cm
in a cubic, less in a line. The cross-slope is the least-squares line (or constant, or 0,
by the same test) of tan(roll) / cos(pitch) over the stretch (0 where no roll was
measured). A frame whose stretch does not reach `coverage` of the look-ahead
(the drive ends, or turns off the row) falls back to the plane, and says why.

`survey`: the surveyed centreline points' heights within the look-ahead (and the rows either
side), fitted by the same cubic in s plus a cross-slope line in s; a survey without heights
is an error, a frame with too few points near it falls back to the plane.

Both return a `Terrain` with its origin at the base and s along the given row direction in
the dataset's local frame, heights relative to the fitted ground under the base.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.field.terrain import Terrain

F64 = NDArray[np.float64]

GROUNDS = ("plane", "track", "survey")
BEHIND = 1.0
"""Metres of ground behind the base the surface is fitted over (and holds for)."""
BEYOND = 1.0
"""Metres past the look-ahead the surface holds for."""
F_CRIT = 10.0
"""A polynomial term stays only if it explains this many times the noise variance (F test:
white noise passes it 0.2-0.3 % of the time)."""
MIN_SAMPLES = 8
"""Fewer heights than this over the stretch: the plane."""


@dataclass(frozen=True)
class Fallback:
    """Why a frame's ground is the plane after all."""

    reason: str


@dataclass(frozen=True)
class DriveTrack:
    """One drive's base positions in time order (local frame, m; roll and pitch rad, NaN: none).

    `along` is the distance driven so far (m), for finding a frame's stretch quickly.
    """

    x: F64
    y: F64
    z: F64
    roll: F64
    pitch: F64
    along: F64

    @classmethod
    def of(cls, x: F64, y: F64, z: F64, roll: F64, pitch: F64) -> DriveTrack:
        """Return the track of samples already in time order; those without a height drop."""
        keep = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        x, y, z, roll, pitch = (np.asarray(a, np.float64)[keep] for a in (x, y, z, roll, pitch))
        steps = np.hypot(np.diff(x), np.diff(y))
        along = np.concatenate([[0.0], np.cumsum(steps)])
        return cls(x, y, z, roll, pitch, along)


def track_terrain(
    track: DriveTrack,
    index: int,
    heading: float,
    extent: float,
    *,
    corridor: float = 0.6,
    turn: float = math.radians(45.0),
    coverage: float = 0.9,
) -> Terrain | Fallback:
    """Return the ground ahead of the drive's base sample `index` along `heading` (rad).

    Args:
        track: The drive the frame belongs to.
        index: The frame's own sample in it (-1: the frame has no height).
        heading: The row direction at the base (local frame), rad.
        extent: The look-ahead, m.
        corridor: Samples further than this from the row line through the base end the
            stretch (a turn, or a curved row bending away), m.
        turn: So do samples where the drive heads further than this from the row, rad.
        coverage: The stretch must reach this fraction of the look-ahead.
    """
    n = len(track.x)
    if index < 0:
        return Fallback("the frame's base has no height")
    if n < MIN_SAMPLES:
        return Fallback(f"the drive has {n} positions with a height")
    cs, sn = math.cos(heading), math.sin(heading)
    dx, dy = track.x - track.x[index], track.y - track.y[index]
    near = int(index)
    here = track.along[near]
    lo = int(np.searchsorted(track.along, here - BEHIND - 1.0, "left"))
    hi = int(np.searchsorted(track.along, here + extent + BEYOND + 1.0, "right"))
    s = cs * dx[lo:hi] + sn * dy[lo:hi]
    lat = -sn * dx[lo:hi] + cs * dy[lo:hi]
    k = near - lo
    ds, dl = np.r_[0.0, np.diff(s)], np.r_[0.0, np.diff(lat)]
    moving = np.hypot(ds, dl) > 0.01
    heading_off = moving & (ds < math.cos(turn) * np.hypot(ds, dl))
    off = (np.abs(lat) > corridor) | heading_off
    after = np.flatnonzero(off[k:])
    end = k + (int(after[0]) if after.size else len(s) - k)
    before = np.flatnonzero(off[: k + 1][::-1])
    start = k + 1 - (int(before[0]) if before.size else k + 1)
    s, lat = s[start:end], lat[start:end]
    use = (s >= -BEHIND) & (s <= extent + BEYOND)
    reach = float(s[use].max()) if use.any() else 0.0
    if reach < coverage * extent:
        turned = after.size and k + int(after[0]) < len(off)
        why = "turns off the row" if turned else "ends"
        return Fallback(f"the drive {why} {reach:.1f} m ahead (look-ahead {extent:g} m)")
    if use.sum() < MIN_SAMPLES:
        return Fallback(f"{int(use.sum())} positions over the look-ahead")
    sl = slice(lo + start, lo + end)
    z = track.z[sl][use]
    roll, pitch = track.roll[sl][use], track.pitch[sl][use]
    measured = np.isfinite(roll)
    cross: tuple[float, ...] = (0.0,)
    if measured.sum() >= 3:
        b = np.tan(roll[measured]) / np.cos(np.nan_to_num(pitch[measured]))
        cross = _line(s[use][measured], b)
    # The samples lie off the line by up to `corridor`: their height less the cross-slope's
    # share is the profile's.
    z = z - np.polynomial.polynomial.polyval(s[use], cross) * lat[use]
    height = _profile(s[use], z)
    return Terrain((0.0, 0.0), heading, height, cross, (-BEHIND, extent + BEYOND), "track")


@dataclass(frozen=True)
class SurveyHeights:
    """The surveyed points with heights, in the local frame (m)."""

    x: F64
    y: F64
    z: F64

    @classmethod
    def of(cls, xyz: Sequence[F64]) -> SurveyHeights:
        """Return the points of (N, 3) arrays, one per surveyed row."""
        pts = np.concatenate([np.asarray(p, np.float64).reshape(-1, 3) for p in xyz])
        return cls(pts[:, 0], pts[:, 1], pts[:, 2])


def survey_terrain(
    points: SurveyHeights,
    base: tuple[float, float],
    heading: float,
    extent: float,
    half_width: float,
) -> Terrain | Fallback:
    """Return the ground ahead of a base from the surveyed heights within `half_width` m."""
    cs, sn = math.cos(heading), math.sin(heading)
    dx, dy = points.x - base[0], points.y - base[1]
    s, lat = cs * dx + sn * dy, -sn * dx + cs * dy
    use = (s >= -BEHIND) & (s <= extent + BEYOND) & (np.abs(lat) <= half_width)
    if use.sum() < MIN_SAMPLES:
        return Fallback(f"{int(use.sum())} surveyed points over the look-ahead")
    s, lat, z = s[use], lat[use], points.z[use]
    across = np.ptp(lat) > 0.5
    basis = [np.ones_like(s), s, s**2, s**3] + ([lat, s * lat] if across else [])
    coef = np.linalg.lstsq(np.column_stack(basis), z, rcond=None)[0]
    height = (0.0, *(float(c) for c in coef[1:4]))
    cross = (float(coef[4]), float(coef[5])) if across else (0.0,)
    return Terrain((0.0, 0.0), heading, height, cross, (-BEHIND, extent + BEYOND), "survey")


def _significant(s: F64, v: F64, top: int, lowest: int) -> F64:
    """Return the least-squares polynomial of v in s of the lowest degree the data need.

    From `top` down: a degree's highest term is dropped while it does not reduce the squared
    residuals by more than `F_CRIT` times the noise variance left by the `top` fit (an F
    test, backwards), so flat ground with RTK noise gets a flat surface and a real curve
    keeps its terms. `lowest` -1 allows the zero polynomial.
    """
    n = len(s)
    top = min(top, n - 2)

    def fit(d: int) -> tuple[F64, float]:
        if d < 0:
            return np.zeros(1), float(np.sum(v**2))
        c = np.asarray(np.polynomial.polynomial.polyfit(s, v, d), np.float64)
        r = v - np.polynomial.polynomial.polyval(s, c)
        return c, float(np.sum(r**2))

    best, rss_top = fit(top)
    noise = max(rss_top / max(n - top - 1, 1), 1e-12)
    d, coef, rss = top, best, rss_top
    while d > lowest:
        lower, rss_lower = fit(d - 1)
        if (rss_lower - rss) > F_CRIT * noise:
            break
        d, coef, rss = d - 1, lower, rss_lower
    return coef


def _profile(s: F64, z: F64) -> tuple[float, ...]:
    """Return the profile h(s) of heights z (h(0) = 0): up to a cubic, as the data need."""
    top = 3 if np.ptp(s) >= 2.0 else 1
    coef = _significant(s, z, top, 0)
    return (0.0, *(float(c) for c in coef[1:]))


def _line(s: F64, b: F64) -> tuple[float, ...]:
    """Return the cross-slope c(s) of values b: a line, a constant or 0, as the data need."""
    top = 1 if np.ptp(s) >= 1.0 else 0
    return tuple(float(c) for c in _significant(s, b, top, -1))


def base_tilt(terrain: Terrain, yaw: float) -> tuple[float, float]:
    """Return the (roll, pitch) of a base with heading `yaw` standing on the terrain's origin.

    REP 103: positive pitch is nose down (so uphill ahead is negative), positive roll left
    side up. The base's z is the ground's normal there.
    """
    a = terrain.height[1] if len(terrain.height) > 1 else 0.0
    b = terrain.cross[0]
    d = yaw - terrain.heading
    ax = a * math.cos(d) + b * math.sin(d)
    ay = -a * math.sin(d) + b * math.cos(d)
    pitch = -math.atan(ax)
    return math.atan(ay * math.cos(pitch)), pitch
