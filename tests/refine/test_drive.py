import math

import numpy as np

from autolabel.refine.drive import (
    DriveRefine,
    smooth_along,
    smoothed_attitude,
    smoothed_corrections,
)
from autolabel.refine.search import REFINED, WEAK, PoseFit


def test_smoothing_divides_independent_errors_by_its_variance_factor():
    rng = np.random.default_rng(1)
    t = np.arange(400) / 5.0
    truth = 0.1 * np.sin(2 * np.pi * t / 12.0)  # the demo's slalom
    ok = np.ones(len(t), bool)
    errors, factors = [], []
    for _ in range(20):
        noisy = truth + rng.normal(0.0, 0.015, len(t))
        smooth, factor = smooth_along(t, ["a"] * len(t), noisy, ok, 3.0)
        errors.append((smooth - truth)[20:-20])
        factors.append(factor[20:-20])
    predicted = 0.015 * np.sqrt(np.mean(factors))
    assert abs(np.std(errors) / predicted - 1) < 0.1  # the factor is the variance ratio
    assert 0.05 < np.mean(factors) < 0.5
    _, none = smooth_along(t, ["a"] * len(t), truth, ok, 0.0)
    assert np.all(none == 1.0)


def test_fused_poses_beat_fixes_and_images_and_weak_frames_keep_theirs():
    rng = np.random.default_rng(2)
    n = 300
    t = np.arange(n) / 5.0
    true_y = 0.1 * np.sin(2 * np.pi * t / 12.0)
    true_h = np.radians(3.0) * np.cos(2 * np.pi * t / 12.0)
    rec_y = true_y + rng.normal(0.0, 0.02, n)
    rec_h = true_h + rng.normal(0.0, math.radians(0.5), n)
    settings = DriveRefine(image_lateral_std_m=0.01, image_heading_std_deg=0.3)
    img_y = true_y + rng.normal(0.0, 0.01, n)
    img_h = true_h + rng.normal(0.0, math.radians(0.3), n)
    fits = [
        PoseFit(a - b, c - d, 0.1, 0.2, 1.0, REFINED)
        for a, b, c, d in zip(img_y, rec_y, img_h, rec_h, strict=True)
    ]
    fits[50] = PoseFit(0.0, 0.0, 0.1, 0.1, 0.0, WEAK)
    fits[51] = None
    dy, dh = smoothed_corrections(t, ["a"] * n, rec_y, rec_h, fits, settings, np.full(n, 0.02))
    assert dy[50] == dh[50] == dy[51] == dh[51] == 0.0
    keep = np.ones(n, bool)
    keep[[50, 51]] = False
    rms = lambda a: float(np.sqrt(np.mean(a[keep] ** 2)))  # noqa: E731
    fused_y, fused_h = rec_y + dy - true_y, rec_h + dh - true_h
    assert rms(fused_y) < 0.8 * min(rms(rec_y - true_y), rms(img_y - true_y))
    assert rms(fused_h) < 0.8 * min(rms(rec_h - true_h), rms(img_h - true_h))


def test_smoothed_attitude_halves_the_receivers_noise_and_leaves_weak_frames_alone():
    rng = np.random.default_rng(3)
    n = 300
    t = np.arange(n) / 5.0
    true_r = np.radians(1.0) * np.sin(2 * np.pi * t / 7.0)  # bumps: about 1 deg/s at most
    true_p = np.radians(0.7) * np.cos(2 * np.pi * t / 9.0)
    roll = true_r + rng.normal(0.0, math.radians(0.3), n)
    pitch = true_p + rng.normal(0.0, math.radians(0.3), n)
    roll[60] = np.nan  # not measured
    fits: list[PoseFit | None] = [PoseFit(0.0, 0.0, 0.1, 0.2, 1.0, REFINED)] * n
    fits[50] = PoseFit(0.0, 0.0, 0.1, 0.1, 0.0, WEAK)
    fits[51] = None
    dr, dp = smoothed_attitude(t, ["a"] * n, roll, pitch, fits, DriveRefine())
    assert dr[50] == dp[50] == dr[51] == dp[51] == dr[60] == 0.0
    inner = np.zeros(n, bool)
    inner[20:-20] = True
    inner[[50, 51, 60]] = False
    rms = lambda a: float(np.sqrt(np.mean(a[inner] ** 2)))  # noqa: E731
    assert rms(roll + dr - true_r) < 0.6 * rms(roll - true_r)
    assert rms(pitch + dp - true_p) < 0.6 * rms(pitch - true_p)
    off, _ = smoothed_attitude(t, ["a"] * n, roll, pitch, fits, DriveRefine(window_s=0.0))
    assert np.all(off == 0.0)
