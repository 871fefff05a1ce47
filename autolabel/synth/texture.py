"""Procedural textures of the synthetic field, evaluated at ground points in row coordinates.

Everything is vectorised over the points: value noise from a 32-bit integer hash of lattice
points (seeded), fractal sums of it, plants as lobed rosettes on a jittered grid along each
row, straw streaks in the lanes, grass beyond the field, and far ground faded to its mean
(which would otherwise alias) and into haze. Colours are BGR, as OpenCV writes them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from autolabel.synth.scene import FieldScene

F64 = NDArray[np.float64]

_SOIL = np.array([52.0, 78.0, 112.0])  # BGR, moist loam
_STRAW = np.array([92.0, 168.0, 196.0])
_GRASS = np.array([60.0, 120.0, 92.0])
_HAZE = np.array([205.0, 200.0, 190.0])
_ZENITH = np.array([200.0, 130.0, 70.0])


def _hash(ix: NDArray[np.int64], iy: NDArray[np.int64], seed: int) -> F64:
    """Return pseudo-random values in [0, 1) of integer lattice points (a 32-bit mix)."""
    h = ix.astype(np.uint32) * np.uint32(374761393) + iy.astype(np.uint32) * np.uint32(668265263)
    h = h + np.uint32((seed * 2654435761) & 0xFFFFFFFF)
    h = (h ^ (h >> np.uint32(13))) * np.uint32(1274126177)
    h = h ^ (h >> np.uint32(16))
    out: F64 = h.astype(np.float64)
    return out / 4294967296.0


def value_noise(x: F64, y: F64, seed: int) -> F64:
    """Return smooth noise in [0, 1) at points (x, y) (lattice spacing 1)."""
    fx, fy = np.floor(x), np.floor(y)
    ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    tx, ty = x - fx, y - fy
    tx, ty = tx * tx * (3 - 2 * tx), ty * ty * (3 - 2 * ty)
    a, b = _hash(ix, iy, seed), _hash(ix + 1, iy, seed)
    c, d = _hash(ix, iy + 1, seed), _hash(ix + 1, iy + 1, seed)
    return (a + (b - a) * tx) * (1 - ty) + (c + (d - c) * tx) * ty


def _fbm(x: F64, y: F64, seed: int, octaves: int = 3) -> F64:
    total, amp, norm = np.zeros_like(x), 1.0, 0.0
    for o in range(octaves):
        total += amp * value_noise(x * 2**o, y * 2**o, seed + 17 * o)
        norm += amp
        amp *= 0.5
    return total / norm


def _plants(scene: FieldScene, s: F64, lat: F64) -> tuple[F64, F64]:
    """Return plant cover in [0, 1] and a shade factor at ground points near crop centrelines.

    Plants sit every 0.24 m along each row with random size, jitter and about one gap in eight;
    each is a lobed rosette no wider than the crop row.
    """
    pitch, half = 0.24, 0.5 * scene.crop_width
    k = np.rint(lat / scene.lane_spacing)
    d_lat = lat - k * scene.lane_spacing
    cover = np.zeros_like(s)
    base = np.floor(s / pitch).astype(np.int64)
    ik = k.astype(np.int64) * 7919
    for di in (-1, 0, 1):
        cell = base + di
        present = _hash(cell, ik, scene.seed + 1) > 0.12
        size = half * (0.6 + 0.5 * _hash(cell, ik, scene.seed + 2))
        cs = (cell + 0.5 + 0.3 * (_hash(cell, ik, scene.seed + 3) - 0.5)) * pitch
        cl = 0.25 * half * (_hash(cell, ik, scene.seed + 4) - 0.5)
        ds, dl = s - cs, d_lat - cl
        rho = np.hypot(ds, dl)
        phase = 6.283 * _hash(cell, ik, scene.seed + 5)
        lobes = 0.75 + 0.25 * np.cos(6.0 * np.arctan2(dl, ds) + phase)
        inside = present & (rho < size * lobes)
        cover = np.maximum(cover, inside * (1.0 - 0.45 * (rho / size) ** 2))
    cover[np.abs(d_lat) > half] = 0.0
    return cover, _fbm(s * 18.0, lat * 18.0, scene.seed + 6, octaves=2)


def ground_colour(scene: FieldScene, s: F64, lat: F64, distance: F64) -> F64:
    """Return BGR colours (N, 3) of ground points in row coordinates seen from `distance` m."""
    n_rows = scene.rows
    in_field = (s >= -0.5) & (s <= scene.row_length + 0.5)
    in_field &= np.abs(lat) <= (n_rows + 0.5) * scene.lane_spacing
    grain = _fbm(s * 6.0, lat * 6.0, scene.seed + 10)
    fine = value_noise(s * 35.0, lat * 35.0, scene.seed + 11)
    soil = _SOIL * (0.75 + 0.35 * grain[:, None] + 0.15 * fine[:, None])
    # Straw mulch in the lanes: streaks stretched along the rows.
    straw = value_noise(s * 4.0, lat * 30.0, scene.seed + 12)
    k = np.rint(lat / scene.lane_spacing)
    in_lane = np.abs(lat - k * scene.lane_spacing) > 0.5 * scene.crop_width
    mulch = (in_lane & (straw > 0.55))[:, None] * (straw[:, None] - 0.55) * 2.2
    colour = soil * (1 - mulch) + _STRAW * mulch * (0.8 + 0.3 * fine[:, None])
    cover, shade = _plants(scene, s, lat)
    plant = np.asarray(scene.plant_bgr) * (0.65 + 0.5 * shade[:, None])
    colour = colour * (1 - cover[:, None]) + plant * cover[:, None]
    grass = _GRASS * (0.7 + 0.5 * _fbm(s * 3.0, lat * 3.0, scene.seed + 13)[:, None])
    colour = np.where(in_field[:, None], colour, grass)
    # Far ground: fade the detail (which would alias) to its mean, then into haze.
    far = np.clip((distance - 12.0) / 25.0, 0.0, 1.0)[:, None]
    mean = np.where(in_field[:, None], 0.6 * _SOIL + 0.4 * np.asarray(scene.plant_bgr), _GRASS)
    colour = colour * (1 - far) + mean * far
    haze = (1.0 - np.exp(-distance / 120.0))[:, None]
    out: F64 = colour * (1 - haze) + _HAZE * haze
    return out


def sky_colour(rays: F64, seed: int) -> F64:
    """Return BGR colours (N, 3) of the sky along field-frame rays (N, 3)."""
    up = np.clip(rays[:, 2], 0.0, 1.0)[:, None]
    colour = _HAZE * (1 - up**0.5) + _ZENITH * up**0.5
    # Clouds on a plane 1 km up.
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = 1000.0 / np.maximum(rays[:, 2], 1e-3)
    cloud = _fbm(rays[:, 0] * scale / 400.0, rays[:, 1] * scale / 400.0, seed + 20)
    cloud = np.clip((cloud - 0.5) * 2.5, 0.0, 1.0)[:, None] * np.clip((up - 0.08) * 5, 0, 1)
    out: F64 = colour * (1 - cloud) + 245.0 * cloud
    return out
