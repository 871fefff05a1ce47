"""The terrain kernel's fast paths give the bits of its plain ones (the march is test_terrain's)."""

import math

import numpy as np
import pytest

from autolabel.field import newton, newton_loose
from autolabel.field.terrain import Terrain

# A crest ahead and a cross-slope growing with s, the row turned in the ground frame.
CREST = Terrain((0.1, -0.2), math.radians(10.0), (0.0, 0.08, -0.03, 0.002), (0.02, 0.004), (-1, 6))


def grazing_rays(seed, n):
    """Float32 unit rays from 3 deg above to 12 deg below the horizon, all round: the loose kind."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-math.pi, math.pi, n)
    dep = np.radians(rng.uniform(-3.0, 12.0, n))
    rays = np.column_stack([np.cos(dep) * np.cos(az), np.cos(dep) * np.sin(az), -np.sin(dep)])
    rays[:5] = np.nan  # rays outside the lens
    return [np.ascontiguousarray(rays[:, i], np.float32) for i in range(3)]


@pytest.mark.parametrize("lift", [0.0, 0.3])
def test_the_loose_rays_solved_together_are_the_one_by_one_loop_to_the_bit(lift):
    origin = np.array([0.4, 0.05, 0.9])
    axis, weights, base, s0 = CREST.polynomial(origin)
    frame = newton.ray_frame(np.eye(3), axis, weights)
    assert len(frame) == newton_loose.DEGREE + 3  # a cubic: the vectorised kind
    x, y, z = grazing_rays(3, 20000)
    _, _, loose = newton._compiled()
    got, want = (np.full((3, len(x)), -1.0, np.float32) for _ in range(2))
    coef = np.empty(len(frame) - 2)
    # Every ray marked loose: together (Newton steps, probes), then one by one (`_one_ray`).
    loose(x, y, z, frame, base - lift, s0, *CREST.span, False, coef, *got)
    loose(x, y, z, frame, base - lift, s0, *CREST.span, True, coef, *want)
    np.testing.assert_array_equal(got, want)  # hits and their offsets, NaN where they miss
    hit = np.isfinite(got[0])
    assert 2000 < hit.sum() < len(x) - 2000
    assert np.isnan(got[0, :5]).all()


def test_the_top_and_the_ground_as_a_pair_are_each_alone_to_the_bit():
    origin = np.array([0.4, 0.05, 0.9])
    x, y, z = grazing_rays(4, 20000)
    z -= np.float32(0.2)  # more of them down
    ground, top = (t.copy() for t in CREST.intersect_lifted(origin, x, y, z, (0.0, 0.3)))
    np.testing.assert_array_equal(ground, CREST.intersect_lifted(origin, x, y, z, (0.0,))[0])
    np.testing.assert_array_equal(top, CREST.intersect_lifted(origin, x, y, z, (0.3,))[0])
    assert np.isfinite(top).sum() > 10000
    both = np.isfinite(ground) & np.isfinite(top)
    assert (top[both] < ground[both]).all()


@pytest.mark.parametrize("n", [0, 1, 255, 256, 257, 100_003])
def test_the_loose_rays_are_found_as_flatnonzero_finds_them(n):
    newton._compiled()
    rng = np.random.default_rng(n)
    row = rng.uniform(0.0, 9.0, n).astype(np.float32)
    row[rng.random(n) < 0.1] = np.nan
    row[rng.random(n) < 0.01] = -1.0
    row[n - n // 10 :] = np.where(rng.random(n // 10) < 0.5, -1.0, row[n - n // 10 :])
    if n:
        row[-1] = -1.0
    np.testing.assert_array_equal(newton_loose._loose(row), np.flatnonzero(row < 0))
