"""Base poses at frame stamps: interpolation between fixes and heading samples, never beyond.

A `Trajectory` holds the primary antenna's positions in the local frame and the base's
attitude samples. `pose_at(stamps)` interpolates positions linearly and angles along the
shortest arc, then moves from the antenna to the base: `p_base = p_antenna - R @ lever`,
with `R = Rz(yaw) Ry(pitch) Rx(roll)` and the lever arm the antenna's position in the base
frame. A stamp outside the coverage of fixes or headings, or farther than the allowed gap
from a sample on either side, gets no pose, and the reason is returned with it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autolabel.errors import SyncError
from autolabel.transform import wrap_angle

__all__ = [
    "DROP_REASONS",
    "Poses",
    "Trajectory",
    "course_over_ground",
    "sort_unique",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

OUTSIDE_FIXES = "outside_gnss"
FIX_GAP = "fix_gap"
OUTSIDE_HEADING = "outside_heading"
HEADING_GAP = "heading_gap"
DROP_REASONS = (OUTSIDE_FIXES, FIX_GAP, OUTSIDE_HEADING, HEADING_GAP)
"""Why `pose_at` gives no pose, in the order they are tested."""

COG_MIN_SPEED = 0.3
"""m/s: below this, consecutive fixes give no course over ground (noise would dominate)."""


class Poses(NamedTuple):
    """Base poses at a batch of stamps; rows with a non-empty `reason` have no pose (NaN)."""

    xyz: F64
    """(N, 3) base position in the local frame, m."""
    roll: F64
    """(N,) radians; NaN where the heading source does not measure roll."""
    pitch: F64
    """(N,) radians, REP 103 (positive = nose down); NaN where not measured."""
    yaw: F64
    """(N,) radians, local frame (0 = x/east, counter-clockwise)."""
    gap_s: F64
    """(N,) the larger time (s) to the fixes on either side; 0 on a fix."""
    heading_gap_s: F64
    """(N,) the same for the heading samples."""
    fix_status: NDArray[np.int64]
    """(N,) the worse (lower) NavSatStatus of the two fixes used."""
    horizontal_std: F64
    """(N,) the worse (larger) horizontal standard deviation (m) of the two fixes used."""
    reason: NDArray[np.str_]
    """(N,) '' for a pose, else one of `DROP_REASONS`."""

    @property
    def valid(self) -> NDArray[np.bool_]:
        """(N,) True where a pose was interpolated."""
        valid: NDArray[np.bool_] = np.char.str_len(self.reason) == 0
        return valid


def sort_unique(stamps_ns: ArrayLike) -> tuple[I64, int]:
    """Return indices that order `stamps_ns` with repeated stamps dropped, and how many were."""
    t = np.asarray(stamps_ns, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = np.diff(t[order]) != 0
    return order[keep], int(order.size - keep.sum())


def course_over_ground(
    stamps_ns: ArrayLike, xyz: ArrayLike, min_speed: float = COG_MIN_SPEED
) -> tuple[I64, F64]:
    """Return (stamps, yaw) of the direction of travel between consecutive fixes while moving.

    Each sample sits midway between two fixes at least `min_speed` apart per second; its yaw
    (local frame, radians) is the direction of the step. This is the base's yaw only while it
    drives forwards.
    """
    t = np.asarray(stamps_ns, dtype=np.int64)
    p = np.asarray(xyz, dtype=np.float64)
    if t.size < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    step = np.diff(p[:, :2], axis=0)
    dt = np.diff(t) / 1e9
    moving = np.hypot(step[:, 0], step[:, 1]) >= min_speed * dt
    mid = t[:-1] + (t[1:] - t[:-1]) // 2
    return mid[moving], np.arctan2(step[moving, 1], step[moving, 0])


def _bracket(ts: I64, t: I64) -> tuple[I64, F64, F64, NDArray[np.bool_]]:
    """Return (left index, weight, gap s, inside) of stamps `t` among sorted samples `ts`."""
    inside = (t >= ts[0]) & (t <= ts[-1])
    if ts.size == 1:
        zero = np.zeros(t.size, dtype=np.int64)
        return zero, np.zeros(t.size), np.where(inside, 0.0, np.inf), inside
    j = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2)
    a, b = ts[j], ts[j + 1]
    w = (t - a).astype(np.float64) / (b - a).astype(np.float64)
    on_sample = (t == a) | (t == b)
    gap = np.where(on_sample, 0.0, np.maximum(t - a, b - t) / 1e9)
    return j, w, gap, inside


def _lerp_angle(a: F64, b: F64, w: F64) -> F64:
    return wrap_angle(a + w * wrap_angle(b - a))


def rotate_rpy(roll: F64, pitch: F64, yaw: F64, v: F64) -> F64:
    """Return (N, 3) R(roll, pitch, yaw) @ v for one vector v (3,), R = Rz Ry Rx."""
    x, y, z = (float(c) for c in v)
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    y1, z1 = cr * y - sr * z, sr * y + cr * z
    x2, z2 = cp * x + sp * z1, -sp * x + cp * z1
    return np.stack([cy * x2 - sy * y1, sy * x2 + cy * y1, z2], axis=-1)


class Trajectory:
    """Antenna positions and base attitude over time, interpolated on demand.

    Args:
        fix_ns: (N,) strictly increasing fix stamps, ns (N >= 2).
        antenna_xyz: (N, 3) primary antenna positions in the local frame, m.
        heading_ns: (M,) strictly increasing attitude stamps, ns (M >= 1).
        yaw: (M,) base yaw in the local frame, radians.
        pitch: (M,) base pitch (REP 103), radians, NaN where not measured.
        roll: (M,) base roll, radians, NaN where not measured.
        lever_arm: The primary antenna's position in the base frame, m.
        fix_status: (N,) NavSatStatus per fix (default 0).
        horizontal_std: (N,) horizontal standard deviation per fix, m (default NaN).
        max_gap: Largest time (s) from a frame to the fix on either side.
        max_heading_gap: Largest time (s) from a frame to the heading sample on either side.
        heading_source: What the attitude came from, for the output tables.
    """

    def __init__(
        self,
        fix_ns: ArrayLike,
        antenna_xyz: ArrayLike,
        heading_ns: ArrayLike,
        yaw: ArrayLike,
        pitch: ArrayLike | None = None,
        roll: ArrayLike | None = None,
        *,
        lever_arm: ArrayLike = (0.0, 0.0, 0.0),
        fix_status: ArrayLike | None = None,
        horizontal_std: ArrayLike | None = None,
        max_gap: float = 0.3,
        max_heading_gap: float = 1.0,
        heading_source: str = "",
    ) -> None:
        self.fix_ns = np.asarray(fix_ns, dtype=np.int64)
        self.antenna_xyz = np.asarray(antenna_xyz, dtype=np.float64).reshape(-1, 3)
        self.heading_ns = np.asarray(heading_ns, dtype=np.int64)
        self.yaw = np.asarray(yaw, dtype=np.float64)
        m = self.yaw.shape
        self.pitch = np.full(m, np.nan) if pitch is None else np.asarray(pitch, dtype=np.float64)
        self.roll = np.full(m, np.nan) if roll is None else np.asarray(roll, dtype=np.float64)
        n = self.fix_ns.shape
        self.fix_status = (
            np.zeros(n, np.int64) if fix_status is None else np.asarray(fix_status, np.int64)
        )
        self.horizontal_std = (
            np.full(n, np.nan) if horizontal_std is None else np.asarray(horizontal_std, float)
        )
        self.lever_arm = np.asarray(lever_arm, dtype=np.float64).reshape(3)
        self.max_gap = float(max_gap)
        self.max_heading_gap = float(max_heading_gap)
        self.heading_source = heading_source
        if self.fix_ns.size < 2:
            raise SyncError(f"{self.fix_ns.size} usable GNSS fix(es): at least 2 are needed")
        if self.heading_ns.size < 1:
            raise SyncError("no usable heading samples")
        for name, t in (("fix", self.fix_ns), ("heading", self.heading_ns)):
            if np.any(np.diff(t) <= 0):
                raise ValueError(f"{name} stamps must be strictly increasing (use sort_unique)")
        if self.antenna_xyz.shape[0] != self.fix_ns.size:
            raise ValueError("antenna_xyz must have one row per fix")
        if not (self.pitch.shape == self.roll.shape == m == self.heading_ns.shape):
            raise ValueError("yaw, pitch and roll must have one value per heading stamp")
        # A NaN sample would interpolate into poses marked valid: refuse it here, naming it.
        for what, values, allow_nan in (
            ("antenna position", self.antenna_xyz, False),
            ("yaw", self.yaw, False),
            ("pitch", self.pitch, True),
            ("roll", self.roll, True),
        ):
            bad = ~np.isfinite(values) & ~(allow_nan & np.isnan(values))
            if bad.any():
                i = int(np.flatnonzero(bad.reshape(len(values), -1).any(axis=1))[0])
                raise SyncError(
                    f"{what} of sample {i} is not finite ({values[i]}); drop such samples "
                    "first (sync.track.read_track filters them)"
                )

    def pose_at(self, stamps_ns: ArrayLike) -> Poses:
        """Return the base poses at `stamps_ns` (ns); see `Poses` for the rows without one."""
        t = np.atleast_1d(np.asarray(stamps_ns, dtype=np.int64))
        j, w, gap, inside = _bracket(self.fix_ns, t)
        k = np.minimum(j + 1, self.fix_ns.size - 1)
        a, b = self.antenna_xyz[j], self.antenna_xyz[k]
        antenna = (1.0 - w)[:, None] * a + w[:, None] * b  # exact at both ends
        hj, hw, hgap, hinside = _bracket(self.heading_ns, t)
        hk = np.minimum(hj + 1, self.heading_ns.size - 1)
        yaw = _lerp_angle(self.yaw[hj], self.yaw[hk], hw)
        pitch = _lerp_angle(self.pitch[hj], self.pitch[hk], hw)
        roll = _lerp_angle(self.roll[hj], self.roll[hk], hw)

        reason = np.full(t.shape, "", dtype="<U16")
        checks = (
            (~inside, OUTSIDE_FIXES),
            (gap > self.max_gap, FIX_GAP),
            (~hinside, OUTSIDE_HEADING),
            (hgap > self.max_heading_gap, HEADING_GAP),
        )
        for bad, why in reversed(checks):  # the first failing check wins
            reason[bad] = why
        lever = rotate_rpy(np.nan_to_num(roll), np.nan_to_num(pitch), yaw, self.lever_arm)
        base = antenna - lever
        bad = reason != ""
        base[bad] = np.nan
        for arr in (yaw, pitch, roll):
            arr[bad] = np.nan
        # on a fix only that fix counts; between two, the worse of them
        sj, sk = self.fix_status[j], self.fix_status[k]
        dj, dk = self.horizontal_std[j], self.horizontal_std[k]
        status = np.where(w == 0, sj, np.where(w == 1, sk, np.minimum(sj, sk)))
        std = np.where(w == 0, dj, np.where(w == 1, dk, np.fmax(dj, dk)))
        return Poses(base, roll, pitch, yaw, gap, hgap, status, std, reason)
