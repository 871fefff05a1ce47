"""The ground ahead from a drive's own track: smoothing, cross-slope, stretch and fallbacks."""

import math

import numpy as np

from autolabel.field.terrain_fit import DriveTrack, Fallback, base_tilt, track_terrain


def straight_drive(height, roll=None, step=0.1, length=20.0, heading=0.6, noise=0.0, seed=0):
    a = np.arange(0.0, length + 1e-9, step)
    rng = np.random.default_rng(seed)
    x, y = a * math.cos(heading), a * math.sin(heading)
    z = height(a) + rng.normal(0.0, noise, len(a)) if noise else height(a)
    r = np.full(len(a), np.nan) if roll is None else roll(a)
    return DriveTrack.of(x, y, z, r, np.zeros(len(a))), a


def test_flat_ground_with_rtk_noise_gives_a_flat_surface():
    track, _ = straight_drive(lambda a: 0.0 * a, noise=0.03)
    fits = [track_terrain(track, k, 0.6, 5.0) for k in range(0, 100, 7)]
    assert all(not isinstance(f, Fallback) for f in fits)
    flat = sum(all(c == 0.0 for c in f.height) for f in fits)
    assert flat >= 0.8 * len(fits)  # the F test keeps noise out of most frames' ground
    worst = max(
        float(np.abs(f.height_at(np.linspace(0, 5, 11), 0 * np.linspace(0, 5, 11))).max())
        for f in fits
    )
    assert worst < 0.03


def test_a_curved_profile_and_the_cross_slope_are_recovered():
    def h(a):
        return 0.15 * np.sin(2 * np.pi * a / 14.0) + 0.02 * a

    def roll(a):
        return np.full_like(a, math.atan(0.03))

    track, a = straight_drive(h, roll, noise=0.005)
    k = 40  # 4 m along
    fit = track_terrain(track, k, 0.6, 5.0)
    assert not isinstance(fit, Fallback)
    assert len(fit.height) == 4  # the curve needs its cubic
    s = np.linspace(0.0, 5.0, 11)
    got = fit.height_at(s * math.cos(0.6), s * math.sin(0.6))
    want = h(a[k] + s) - h(a[k])
    assert np.abs(got - want).max() < 0.01
    assert abs(fit.cross[0] - 0.03) < 1e-3
    # The robot standing there: nose up on the rise (negative pitch), left side up.
    roll_b, pitch_b = base_tilt(fit, 0.6)
    assert pitch_b < 0
    assert roll_b > 0


def test_the_end_of_a_drive_and_a_turn_fall_back():
    track, _ = straight_drive(lambda a: 0.0 * a, length=10.0)
    end = track_terrain(track, 80, 0.6, 5.0)  # 8 m of 10: 2 m left
    assert isinstance(end, Fallback)
    assert "ends 2.0 m ahead" in end.reason
    # A drive that turns 90 degrees after 3 m.
    a = np.arange(0.0, 3.0, 0.1)
    x = np.r_[a, np.full(30, 3.0)]
    y = np.r_[np.zeros(30), 0.1 * np.arange(1, 31)]
    turning = DriveTrack.of(x, y, np.zeros(60), np.zeros(60), np.zeros(60))
    fit = track_terrain(turning, 0, 0.0, 5.0)
    assert isinstance(fit, Fallback)
    assert "turns off the row" in fit.reason
    assert isinstance(track_terrain(turning, -1, 0.0, 5.0), Fallback)
