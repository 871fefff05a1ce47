"""Colours of a realistic synthetic field at the surfaces rays met (`raycast.Hits`).

Plants are leaf mass in the scene's plant colour, darker towards the ground (the lower
leaves lie in the shade of the upper ones) and with straw showing through small holes;
inside a row's outline that is crop whatever shows. Lanes are soil under patchy straw mulch
with weeds: green like the plants but yellower, in small clumps, and lane. Beyond the field
is grass; far ground fades into haze as in `texture.ground_colour`.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from autolabel.synth.raycast import CANOPY, Hits, outlines_of, terrain_of
from autolabel.synth.texture import _GRASS, _HAZE, _SOIL, _STRAW, _fbm, value_noise

if TYPE_CHECKING:
    from autolabel.synth.scene import FieldScene

F64 = NDArray[np.float64]
_WEED = np.array([40.0, 165.0, 120.0])  # BGR: a yellower green than the crop


@functools.lru_cache(maxsize=16)
def _weed_cut(seed: int, cover: float) -> float:
    """Return the clump-noise level above which a lane point is weed (`cover` of the lanes)."""
    rng = np.random.default_rng(0)
    s, lat = rng.uniform(0, 40, 20000), rng.uniform(-8, 8, 20000)
    return float(np.quantile(_fbm(s * 9.0, lat * 9.0, seed + 15, octaves=2), 1.0 - cover))


def field_colour(scene: FieldScene, hits: Hits, met: NDArray[np.bool_]) -> F64:
    """Return BGR colours (M, 3) of the hits `met` (a mask over the hits) of one frame."""
    s, lat, dist = hits.s[met], hits.lat[met], hits.distance[met]
    seed, sp = scene.seed, scene.lane_spacing
    outlines = outlines_of(scene)
    in_row, k = outlines.inside(s, lat)
    plant = in_row | (hits.kind[met] == CANOPY)
    in_field = (s >= -0.5) & (s <= scene.row_length + 0.5)
    in_field &= np.abs(lat) <= (scene.rows + 0.5) * sp
    fine = value_noise(s * 35.0, lat * 35.0, seed + 11)
    grain = _fbm(s * 6.0, lat * 6.0, seed + 10)
    soil = _SOIL * (0.7 + 0.4 * grain[:, None] + 0.15 * fine[:, None])
    # Straw mulch in streaks along the rows, thinner in patches.
    patch = _fbm(s * 0.7, lat * 1.5, seed + 14)
    straw = value_noise(s * 4.0, lat * 30.0, seed + 12)
    cover = np.clip((straw - 0.75 + 0.5 * patch) * 2.5, 0.0, 1.0)[:, None]
    colour = soil * (1 - cover) + _STRAW * cover * (0.75 + 0.35 * fine[:, None])
    if scene.world.weed_cover > 0:
        clumps = _fbm(s * 9.0, lat * 9.0, seed + 15, octaves=2)
        weed = ((clumps > _weed_cut(seed, scene.world.weed_cover)) & ~plant)[:, None]
        colour = np.where(weed, _WEED * (0.7 + 0.5 * fine[:, None]), colour)
    # Leaves: a coarse shade pattern, darker low in the canopy, straw through small holes.
    _, _, height = outlines.at(k, s)
    rel = np.ones_like(s)
    if scene.world.standing:
        z = hits.xyz[met, 2]
        ground = terrain_of(scene).height(s, lat)
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.clip(np.nan_to_num((z - ground) / height, nan=0.0), 0.0, 1.0)
    leaf = _fbm(s * 22.0, lat * 22.0, seed + 16)
    leaves = np.asarray(scene.plant_bgr) * (0.45 + 0.35 * rel + 0.45 * leaf)[:, None]
    holes = (value_noise(s * 60.0, lat * 60.0, seed + 17) > 0.86)[:, None]
    leaves = np.where(holes, _STRAW * 0.55, leaves)
    colour = np.where(plant[:, None], leaves, colour)
    grass = _GRASS * (0.7 + 0.5 * _fbm(s * 3.0, lat * 3.0, seed + 13)[:, None])
    colour = np.where(in_field[:, None], colour, grass)
    far = np.clip((dist - 12.0) / 25.0, 0.0, 1.0)[:, None]
    mean = np.where(in_field[:, None], 0.6 * _SOIL + 0.4 * np.asarray(scene.plant_bgr), _GRASS)
    colour = colour * (1 - far) + mean * far
    haze = (1.0 - np.exp(-dist / 120.0))[:, None]
    out: F64 = colour * (1 - haze) + _HAZE * haze
    return out
