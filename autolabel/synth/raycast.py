"""Rays against a synthetic field's geometry: the ground's heightfield and the plants on it.

`cast(scene, origin, rays)` returns the first surface every ray meets. The ground is found by
stepping along each ray on a geometric grid (0.05 m to `REACH`, 48 steps) to the first sample
below the ground, then closing that bracket by the Illinois method (a safeguarded secant) to
well under a millimetre. The canopy can only be met while the ray is within the plants' full
height of the ground: that stretch, from where the ray comes down to that height to where it
meets the ground, is sampled at `CANOPY_STEPS` points and the first sample inside a plant is
closed by bisection. Everything runs over all rays at once, in chunks; no call reaches into
autolabel's labelling code.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from autolabel.synth.outline import Outlines
from autolabel.synth.terrain import Terrain

if TYPE_CHECKING:
    from autolabel.synth.scene import FieldScene

F64 = NDArray[np.float64]
REACH = 200.0
"""Farthest ground a ray is followed to, metres."""
CANOPY_STEPS = 32
_GRID = 0.05 * (REACH / 0.05) ** (np.arange(48) / 47.0)
_CHUNK = 32768
NONE, GROUND, CANOPY = 0, 1, 2
"""What a ray met first (`Hits.kind`)."""


@functools.lru_cache(maxsize=8)
def outlines_of(scene: FieldScene) -> Outlines:
    """Return the tabulated row outlines of a scene (built once per scene)."""
    return Outlines.build(
        scene.world,
        rows=scene.rows,
        lane_spacing=scene.lane_spacing,
        crop_width=scene.crop_width,
        row_length=scene.row_length,
        seed=scene.seed,
    )


@functools.lru_cache(maxsize=8)
def terrain_of(scene: FieldScene) -> Terrain:
    """Return the ground of a scene (built once per scene)."""
    return Terrain.build(scene.world, scene.row_length, scene.seed)


@dataclass(frozen=True)
class Hits:
    """What each ray met first; arrays of one length, NaN where it met nothing."""

    kind: NDArray[np.uint8]
    """`NONE`, `GROUND` or `CANOPY`."""
    xyz: F64
    """(N, 3) field coordinates of the hit."""
    s: F64
    lat: F64
    """Row coordinates of the hit."""
    distance: F64
    """Distance from the ray's origin, m."""
    row: NDArray[np.int64]
    """The row whose plant a canopy hit met (the nearest row for other hits)."""


def _illinois(
    f: Callable[[F64], F64], lo: F64, hi: F64, f_lo: F64, f_hi: F64, n: int, above: bool = False
) -> F64:
    """Return a root of f in each bracket [lo, hi] (f_lo > 0 >= f_hi), by the Illinois method.

    The root is the bracket's end at or below zero after `n` steps, or with `above` its end
    above zero (a point short of the root).
    """
    lo, hi, f_lo, f_hi = lo.copy(), hi.copy(), f_lo.copy(), f_hi.copy()
    side = np.zeros(lo.shape, dtype=np.int8)
    for _ in range(n):
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(f_lo != f_hi, (lo * f_hi - hi * f_lo) / (f_hi - f_lo), 0.5 * (lo + hi))
        x = np.clip(x, np.minimum(lo, hi), np.maximum(lo, hi))
        fx = f(x)
        below = fx <= 0
        hi, f_hi = np.where(below, x, hi), np.where(below, fx, f_hi)
        lo, f_lo = np.where(below, lo, x), np.where(below, f_lo, fx)
        # Illinois: halve the function value kept twice on the same side.
        f_lo = np.where(below & (side == 1), 0.5 * f_lo, f_lo)
        f_hi = np.where(~below & (side == -1), 0.5 * f_hi, f_hi)
        side = np.where(below, 1, -1).astype(np.int8)
    return lo if above else hi


def _probe(scene: FieldScene, origin: F64, d: F64, lam: F64) -> tuple[F64, F64, F64]:
    """Return (s, lat) and the height (m) above the ground of points `lam` along rays `d`."""
    p = origin + lam[:, None] * d
    s, lat = scene.to_row(p[:, 0], p[:, 1])
    return s, lat, p[:, 2] - terrain_of(scene).height(s, lat)


def cast(scene: FieldScene, origin: F64, rays: F64) -> Hits:
    """Return the first ground or plant surface met by rays (N, 3) from `origin` (3,)."""
    n = rays.shape[0]
    kind = np.zeros(n, dtype=np.uint8)
    dist = np.full(n, np.nan)
    row = np.zeros(n, dtype=np.int64)
    for a in range(0, n, _CHUNK):
        b = min(n, a + _CHUNK)
        kind[a:b], dist[a:b], row[a:b] = _cast_chunk(scene, origin, rays[a:b])
    xyz = origin + dist[:, None] * rays
    s, lat = scene.to_row(xyz[:, 0], xyz[:, 1])
    ground = kind == GROUND
    row[ground] = outlines_of(scene).row_of(lat[ground])
    return Hits(kind, xyz, s, lat, dist, row)


def _cast_chunk(
    scene: FieldScene, origin: F64, d: F64
) -> tuple[NDArray[np.uint8], F64, NDArray[np.int64]]:
    terrain, outlines = terrain_of(scene), outlines_of(scene)

    def above(idx: NDArray[np.intp], lam: F64) -> F64:
        """Height (m) above the ground of the points at `lam` along rays `idx`."""
        return _probe(scene, origin, d[idx], lam)[2]

    n = d.shape[0]
    everyone = np.arange(n)
    f0 = above(everyone[:1], np.zeros(1))[0]
    if f0 <= 0:
        raise ValueError(f"camera below the ground at {origin.round(3).tolist()}")
    top = float(np.nanmax(outlines.height)) if scene.world.standing else 0.0
    lo, f_lo = np.zeros(n), np.full(n, np.inf)
    hi, f_hi = np.full(n, np.nan), np.full(n, np.nan)
    t_lo, t_flo = np.zeros(n), np.full(n, np.inf)  # the bracket of the plants' top height
    t_hi, t_fhi = np.full(n, np.nan), np.full(n, np.nan)
    f_lo[:], t_flo[:] = f0, f0 - top
    # Rays that climb faster than the ground can rise never meet it: not followed.
    h, c = terrain.bounds()
    _, lat0 = scene.to_row(origin[:1], origin[1:2])
    if origin[2] - top > h + c * abs(float(lat0[0])):
        live = everyone[d[:, 2] < c * np.hypot(d[:, 0], d[:, 1])]
    else:
        live = everyone
    for lam in _GRID:
        if live.size == 0:
            break
        f = above(live, np.full(live.size, lam))
        new_top = np.isnan(t_hi[live]) & (f - top <= 0)
        i = live[new_top]
        t_hi[i], t_fhi[i] = lam, f[new_top] - top
        i = live[~new_top & np.isnan(t_hi[live])]
        t_lo[i], t_flo[i] = lam, f[~new_top & np.isnan(t_hi[live])] - top
        down = f <= 0
        i = live[down]
        hi[i], f_hi[i] = lam, f[down]
        i = live[~down]
        lo[i], f_lo[i] = lam, f[~down]
        live = live[~down]
    met = np.flatnonzero(np.isfinite(hi))
    kind = np.zeros(n, dtype=np.uint8)
    dist = np.full(n, np.nan)
    row = np.zeros(n, dtype=np.int64)
    if met.size == 0:
        return kind, dist, row

    def f_ground(x: F64) -> F64:
        return above(met, x)

    dist[met] = _illinois(f_ground, lo[met], hi[met], f_lo[met], f_hi[met], 16)
    kind[met] = GROUND
    if top > 0:
        _canopy(scene, origin, d, met, (t_lo, t_hi, t_flo, t_fhi), dist, kind, row, top)
    return kind, dist, row


def _canopy(
    scene: FieldScene,
    origin: F64,
    d: F64,
    met: NDArray[np.intp],
    top_bracket: tuple[F64, F64, F64, F64],
    dist: F64,
    kind: NDArray[np.uint8],
    row: NDArray[np.int64],
    top: float,
) -> None:
    """Move the hits of rays `met` to the first plant they meet before the ground."""
    outlines, shape = outlines_of(scene), scene.world.canopy_shape
    t_lo, t_hi, t_flo, t_fhi = (a[met] for a in top_bracket)
    ok = np.isfinite(t_hi)
    idx = met[ok]
    if idx.size == 0:
        return

    def f_top(x: F64) -> F64:
        return _probe(scene, origin, d[idx], x)[2] - top

    start = _illinois(f_top, t_lo[ok], t_hi[ok], t_flo[ok], t_fhi[ok], 4, above=True)
    end = dist[idx]
    start = np.minimum(start, end)

    def inside(j: NDArray[np.intp], lam: F64) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        """Whether the points at `lam` along rays `j` are in a plant, and the nearest row."""
        s, lat, a = _probe(scene, origin, d[j], lam)
        k = outlines.row_of(lat)
        h = outlines.canopy(k, s, lat, shape)
        return (h > 0) & (a <= h), k

    t = np.linspace(0.0, 1.0, CANOPY_STEPS + 1)[1:]
    first = np.full(idx.size, -1)
    for m, u in enumerate(t):
        todo = np.flatnonzero(first < 0)
        if todo.size == 0:
            break
        lam = start[todo] + u * (end[todo] - start[todo])
        hit, _ = inside(idx[todo], lam)
        first[todo[hit]] = m
    got = np.flatnonzero(first >= 0)
    if got.size == 0:
        return
    j = idx[got]
    span = end[got] - start[got]
    hi = start[got] + t[first[got]] * span
    lo = start[got] + np.where(first[got] > 0, t[np.maximum(first[got] - 1, 0)], 0.0) * span
    for _ in range(10):
        mid = 0.5 * (lo + hi)
        hit, _ = inside(j, mid)
        hi, lo = np.where(hit, mid, hi), np.where(hit, lo, mid)
    hit, k = inside(j, hi)
    # A last sample on the ground itself is the ground's, not a plant's.
    plant = hit & (hi < end[got] - 1e-6)
    dist[j[plant]], kind[j[plant]], row[j[plant]] = hi[plant], CANOPY, k[plant]
