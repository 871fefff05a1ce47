"""The outlines of a synthetic field's plant rows, as tables along each row.

Each row k (centred at lat = k * lane_spacing in the scene's row coordinates) is, at arc
length s, the band of plants between its right and left edge, standing `height` tall in its
middle. The edges are the model's strip moved by everything `World` names: the plants' line
wandering off the centreline, the width swinging along the row and differing between rows,
ragged leaf edges, single leaves reaching into the lane, dents and gaps. They are tabulated
every `STEP` metres along every row from one seeded generator and read back by linear
interpolation, so the renderer, the true mask and any test see the same outline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.synth.world import World

F64 = NDArray[np.float64]
STEP = 0.004
"""Spacing of the tables along the rows, metres."""
_MARGIN = 0.48
"""An edge stays within this share of the lane spacing of its row's centre."""


def smooth_noise(rng: np.random.Generator, n: int, s: F64, length: float) -> F64:
    """Return (n, len(s)) smooth noise of unit standard deviation, correlated over `length` m.

    Gaussian values at knots `length` apart, joined by a cubic (Catmull-Rom) curve.
    """
    k0 = math.floor(float(s[0]) / length) - 2
    k1 = math.ceil(float(s[-1]) / length) + 3
    knots = rng.normal(0.0, 1.0, (n, k1 - k0))
    x = s / length - k0
    i = np.clip(np.floor(x).astype(np.int64), 1, k1 - k0 - 3)
    t = x - i
    p0, p1, p2, p3 = (knots[:, i + d] for d in (-1, 0, 1, 2))
    out: F64 = 0.5 * (
        2 * p1
        + (-p0 + p2) * t
        + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
        + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3
    )
    return out / 0.81  # a Catmull-Rom curve through unit Gaussians has std ~0.81 between knots


def _events(
    rng: np.random.Generator, n: int, s: F64, rate: float, width: float, depth: float, low: float
) -> F64:
    """Return (n, len(s)) cosine bumps `width` m either side of Poisson positions (`rate` /m).

    Each bump is `depth` times a uniform draw from [low, 1] high; overlapping bumps take the
    larger.
    """
    out = np.zeros((n, s.size))
    if rate <= 0:
        return out
    span = float(s[-1] - s[0]) + 2 * width
    for r in range(n):
        count = rng.poisson(rate * span)
        centres = s[0] - width + rng.uniform(0.0, span, count)
        sizes = depth * rng.uniform(low, 1.0, count)
        for c, a in zip(centres, sizes, strict=True):
            lo, hi = np.searchsorted(s, [c - width, c + width])
            u = (s[lo:hi] - c) / width
            out[r, lo:hi] = np.maximum(out[r, lo:hi], a * 0.5 * (1 + np.cos(np.pi * u)))
    return out


def _leaves(rng: np.random.Generator, n: int, s: F64, w: World) -> F64:
    """Return (n, len(s)) how far single leaves reach past the edge (rounded tips), m."""
    out = np.zeros((n, s.size))
    if w.leaf_reach_m <= 0:
        return out
    for r in range(n):
        centres = np.arange(float(s[0]), float(s[-1]), w.leaf_spacing_m)
        centres = centres + rng.uniform(-0.4, 0.4, centres.size) * w.leaf_spacing_m
        reach = w.leaf_reach_m * rng.uniform(0.2, 1.0, centres.size)
        reach[rng.uniform(size=centres.size) < 0.35] = 0.0  # not every plant leans out
        half = rng.uniform(0.02, 0.045, centres.size)
        for c, a, h in zip(centres, reach, half, strict=True):
            if a == 0:
                continue
            lo, hi = np.searchsorted(s, [c - h, c + h])
            u = (s[lo:hi] - c) / h
            out[r, lo:hi] = np.maximum(out[r, lo:hi], a * np.sqrt(np.clip(1 - u * u, 0, 1)))
    return out


@dataclass(frozen=True)
class Outlines:
    """Tabulated right edge, left edge and canopy height of every row of a scene."""

    s0: float
    """Arc length of the tables' first entry, m."""
    rows: int
    """Rows on each side of the surveyed one; the tables hold rows -rows .. rows."""
    lane_spacing: float
    row_length: float
    right: F64
    """(2 * rows + 1, n) lateral coordinate of each row's right edge, m."""
    left: F64
    """(2 * rows + 1, n) lateral coordinate of each row's left edge, m."""
    height: F64
    """(2 * rows + 1, n) canopy height in the row's middle, m."""

    @classmethod
    def build(
        cls,
        world: World,
        *,
        rows: int,
        lane_spacing: float,
        crop_width: float,
        row_length: float,
        seed: int,
    ) -> Outlines:
        """Tabulate the outlines of rows -rows .. rows over the row length (plus a margin)."""
        rng = np.random.default_rng([seed, 0x0071])
        s = np.arange(-1.0, row_length + 1.0 + STEP, STEP)
        n = 2 * rows + 1
        k = np.arange(-rows, rows + 1, dtype=np.float64)[:, None]
        half = 0.5 * crop_width * (1 + world.row_width_spread * rng.uniform(-1, 1, (n, 1)))
        swing = np.clip(smooth_noise(rng, n, s, world.width_length_m) / 2.0, -1, 1)
        half = half * (1 + world.width_variation * swing)
        centre = k * lane_spacing + world.centre_wander_m * np.clip(
            smooth_noise(rng, n, s, 2.0) / 2.0, -1, 1
        )
        sides = []
        for _ in range(2):
            ragged = world.ragged_m * smooth_noise(rng, n, s, world.ragged_length_m)
            dent = _events(rng, n, s, world.dent_rate_per_m, 0.15, world.dent_depth_m, 0.5)
            sides.append(half + ragged - dent + _leaves(rng, n, s, world))
        gap = 1.0 - _events(rng, n, s, world.gap_rate_per_m, world.gap_length_m, 1.0, 1.0)
        gap = np.where(gap < 0.5, 0.0, gap)  # a gap is empty in its middle
        lim = _MARGIN * lane_spacing
        r_half = np.clip(sides[0] * gap, 0.0, lim)
        l_half = np.clip(sides[1] * gap, 0.0, lim)
        c = np.clip(centre, k * lane_spacing - lim + r_half, k * lane_spacing + lim - l_half)
        bushy = 1 + 0.12 * np.clip(smooth_noise(rng, n, s, 0.6), -2, 2)
        tall = np.full((n, 1), world.canopy_height_m)
        for row, h in world.row_heights_m:
            if abs(row) <= rows:
                tall[row + rows] = h
        height = tall * gap * bushy
        return cls(float(s[0]), rows, lane_spacing, row_length, c - r_half, c + l_half, height)

    def at(self, k: NDArray[np.int64], s: F64) -> tuple[F64, F64, F64]:
        """Return (right edge, left edge, height) of rows `k` at arc lengths `s`.

        Rows beyond the tables, and arc lengths off the row, get an empty band (NaN edges).
        """
        x = (s - self.s0) / STEP
        n = self.right.shape[1]
        ok = (np.abs(k) <= self.rows) & (s >= 0.0) & (s <= self.row_length) & np.isfinite(x)
        i = np.clip(np.floor(np.where(ok, x, 0.0)).astype(np.int64), 0, n - 2)
        t = np.where(ok, x, 0.0) - i
        r = np.where(ok, k, 0) + self.rows
        out = []
        for table in (self.right, self.left, self.height):
            v = table[r, i] * (1 - t) + table[r, i + 1] * t
            out.append(np.where(ok, v, np.nan))
        return out[0], out[1], out[2]

    def row_of(self, lat: F64) -> NDArray[np.int64]:
        """Return the index of the row whose centre is nearest each lateral coordinate."""
        with np.errstate(invalid="ignore"):
            return np.rint(np.nan_to_num(lat / self.lane_spacing)).astype(np.int64)

    def inside(self, s: F64, lat: F64) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        """Return whether ground points lie inside a row's outline, and that row."""
        k = self.row_of(lat)
        right, left, _ = self.at(k, s)
        with np.errstate(invalid="ignore"):
            return (lat >= right) & (lat <= left), k

    def edge_distance(self, s: F64, lat: F64) -> F64:
        """Return the lateral distance (m) of points to the nearest row edge (inf: none)."""
        k = self.row_of(lat)
        best = np.full(np.shape(s), np.inf)
        for dk in (-1, 0, 1):
            right, left, _ = self.at(k + dk, s)
            with np.errstate(invalid="ignore"):
                d = np.fmin(np.abs(lat - right), np.abs(lat - left))
            best = np.fmin(best, np.where(np.isfinite(d), d, np.inf))
        return best

    def canopy(self, k: NDArray[np.int64], s: F64, lat: F64, shape: str) -> F64:
        """Return the canopy's height (m) over ground points of rows `k` (0 outside)."""
        right, left, height = self.at(k, s)
        with np.errstate(invalid="ignore"):
            half = 0.5 * (left - right)
            u = (lat - 0.5 * (left + right)) / np.where(half > 0, half, np.inf)
            inside = np.abs(u) <= 1.0
            profile = np.sqrt(np.clip(1.0 - u * u, 0.0, 1.0)) if shape == "mound" else 1.0
            return np.where(inside, height * profile, 0.0)
