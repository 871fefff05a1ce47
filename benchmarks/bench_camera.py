"""Camera-model speed on one core: every pixel's ray, and 1M rays to pixels.

Targets (issue 2): rays for every pixel of a 1920x1200 OcamCalib camera <= 100 ms;
`ray_to_pixel` of 1M rays <= 100 ms. Each is compared with a naive per-point baseline (the
published C formulas, one point at a time in Python) timed on a subsample and extrapolated.

    python benchmarks/bench_camera.py
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import dataclasses  # noqa: E402
import functools  # noqa: E402
import math  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import timing  # noqa: E402

from autolabel.camera import OcamCamera, PinholeCamera, pixel_grid  # noqa: E402

cv2.setNumThreads(1)
best_ms = functools.partial(timing.best_ms, repeat=7)
W, H = 1920, 1200
N_RAYS = 1_000_000
SUBSAMPLE = 20_000


def naive_pixel_to_ray(cam, uv):
    """cam2world of ocam_functions.c, one pixel at a time."""
    inv_det = 1 / (cam.c - cam.d * cam.e)
    out = []
    for u, v in uv:
        r0, c0 = v - cam.xc, u - cam.yc
        xp = inv_det * (r0 - cam.d * c0)
        yp = inv_det * (-cam.e * r0 + cam.c * c0)
        r = math.sqrt(xp * xp + yp * yp)
        zp, ri = cam.pol[0], 1.0
        for a in cam.pol[1:]:
            ri *= r
            zp += a * ri
        n = math.sqrt(xp * xp + yp * yp + zp * zp)
        out.append((yp / n, xp / n, -zp / n))
    return out


def naive_ray_to_pixel(cam, rays):
    """world2cam refined against pol, one ray at a time (bisection-free scalar Newton)."""
    out = []
    pol = cam.pol
    dpol = [k * a for k, a in enumerate(pol)][1:]
    for x, y, z in rays:
        s = math.hypot(x, y)
        rho = math.atan2(s, z) * -pol[0]
        for _ in range(8):
            p = sum(a * rho**k for k, a in enumerate(pol))
            dp = sum(a * rho**k for k, a in enumerate(dpol))
            rho -= (rho * z + p * s) / (z + dp * s)
        k = rho / s if s > 0 else 0.0
        xp, yp = y * k, x * k
        out.append((xp * cam.e + yp + cam.yc, xp * cam.c + yp * cam.d + cam.xc))
    return out


def main():
    fitted = OcamCamera.fit_equidistant(W, H, 190.0, degree=4)
    cam = dataclasses.replace(fitted, c=1.0012, d=-0.0008, e=0.0003, xc=601.3, yc=957.8)
    uv = pixel_grid(W, H)
    rng = np.random.default_rng(0)
    # rays spread evenly over the lens' 190 deg field of view
    cos_a = rng.uniform(math.cos(cam.max_incidence), 1.0, N_RAYS)
    phi = rng.uniform(0, 2 * math.pi, N_RAYS)
    sin_a = np.sqrt(1 - cos_a**2)
    rays = np.stack([sin_a * np.cos(phi), sin_a * np.sin(phi), cos_a], axis=1)

    rows = []
    ours = best_ms(lambda: cam.pixel_to_ray(uv))
    sub = uv[rng.choice(len(uv), SUBSAMPLE, replace=False)]
    naive_px = best_ms(lambda: naive_pixel_to_ray(cam, sub), repeat=1) * len(uv) / SUBSAMPLE
    rows.append(("ocam pixel_to_ray, every pixel (5-term pol)", len(uv), ours, naive_px, 100.0))
    ours = best_ms(lambda: cam.ray_to_pixel(rays))
    sub = rays[:SUBSAMPLE]
    naive = best_ms(lambda: naive_ray_to_pixel(cam, sub), repeat=1) * N_RAYS / SUBSAMPLE
    rows.append(("ocam ray_to_pixel, 1M rays (5-term pol)", N_RAYS, ours, naive, 100.0))
    long_pol = OcamCamera.fit_equidistant(W, H, 190.0, tol_px=1e-4)  # more terms: slower
    name = f"  same, {len(long_pol.pol)}-term pol"
    ms = best_ms(lambda: long_pol.pixel_to_ray(uv))
    rows.append((name + " pixel_to_ray", len(uv), ms, math.nan, 100.0))
    ms = best_ms(lambda: long_pol.ray_to_pixel(rays))
    rows.append((name + " ray_to_pixel", N_RAYS, ms, math.nan, 100.0))

    pin = PinholeCamera(
        1000.0, 1000.0, 959.5, 599.5, W, H, "plumb_bob", (-0.2, 0.05, 1e-3, -5e-4, 0)
    )
    k = np.array([[1000.0, 0, 959.5], [0, 1000.0, 599.5], [0, 0, 1]])
    d = np.array(pin.coeffs)
    ours = best_ms(lambda: pin.pixel_to_ray(uv), repeat=3)
    ref = best_ms(lambda: cv2.undistortPoints(uv.reshape(-1, 1, 2), k, d), repeat=3)
    rows.append(("pinhole plumb_bob pixel_to_ray (vs cv2)", len(uv), ours, ref, None))
    front = rays[rays[:, 2] > 0.5]
    ours = best_ms(lambda: pin.ray_to_pixel(front), repeat=3)
    ref = best_ms(lambda: cv2.projectPoints(front, np.zeros(3), np.zeros(3), k, d), repeat=3)
    rows.append(("pinhole plumb_bob ray_to_pixel (vs cv2)", len(front), ours, ref, None))

    print(
        f"{'operation':<46} {'N':>9} {'ours ms':>9} {'baseline ms':>12} {'ratio':>8} {'target':>8}"
    )
    for name, n, ms, base, target in rows:
        verdict = "" if target is None else f"{'<=' if ms <= target else '> '}{target:g} ms"
        ratio = f"{base / ms:.1f}x" if math.isfinite(base) else "-"
        print(f"{name:<46} {n:>9} {ms:>9.1f} {base:>12.1f} {ratio:>8} {verdict:>8}")
    print("baseline: per-point Python (ocam, extrapolated from a subsample), or OpenCV (pinhole)")


if __name__ == "__main__":
    main()
