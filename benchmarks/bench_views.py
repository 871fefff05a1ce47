"""Virtual-view speed: one 640x480 view of a 1920x1200 fisheye frame on one core.

Times the map (stereographic table, and exact `ray_to_pixel`), the bilinear image remap and
the exact mask, excluding PNG encoding (timed separately), and compares views/s with a naive
per-pixel Python loop (on a subsample, extrapolated) measured in the same run.

    python benchmarks/bench_views.py
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import math  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import timing  # noqa: E402

from autolabel.camera import OcamCamera  # noqa: E402
from autolabel.dataset import encode_png  # noqa: E402
from autolabel.field.ground import StraightRows, planar_pose  # noqa: E402
from autolabel.label.views import StereoTable, View, ViewCutter  # noqa: E402
from autolabel.transform import camera_mount  # noqa: E402

cv2.setNumThreads(1)
ROWS = StraightRows(1.25, 0.6125, 1, 5.0)
MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.5, 0.0]))
GROUND = planar_pose(0.0, 0.05, math.radians(3.0))


def best_ms(fn, repeat=5, number=20):
    return timing.best_ms(fn, repeat, number)


def one_view(cutter, frame, view):
    maps, valid = cutter.map(view)
    return cutter.image(frame, maps), cutter.mask(view, GROUND, ROWS, valid)


def naive(cutter, frame, view, pixels):
    """Per pixel: rotate the ray, project it with the camera model, sample bilinearly, label."""
    R = MOUNT.rotation.T @ cutter.T_base_view(view).rotation
    T = GROUND @ cutter.T_base_view(view)
    cam = cutter.camera
    for u, v in pixels:
        ray = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
        x, y = cutter.fisheye.ray_to_pixel((R @ ray)[None])[0]
        if np.isfinite(x):
            i, j = int(y), int(x)
            a, b = y - i, x - j
            _ = (1 - a) * ((1 - b) * frame[i, j] + b * frame[i, j + 1]) + a * (
                (1 - b) * frame[i + 1, j] + b * frame[i + 1, j + 1]
            )
        d = T.rotation @ ray
        if d[2] < 0:
            p = T.translation - T.translation[2] / d[2] * d
            ROWS.label(p[None, :2])


def main():
    fisheye = OcamCamera.fit_equidistant(1920, 1200, 190.0)
    frame = np.random.default_rng(0).integers(0, 256, (1200, 1920, 3), dtype=np.uint8)
    t = time.perf_counter()
    table = StereoTable(fisheye)
    t_table = time.perf_counter() - t
    cutter = ViewCutter(fisheye, MOUNT, 640, 480, math.radians(60), table=table)
    exact = ViewCutter(fisheye, MOUNT, 640, 480, math.radians(60), exact=True)
    rng = np.random.default_rng(2)
    views = [View(*np.radians([y, 10.0, 0.0])) for y in rng.uniform(-15, 15, 16)]
    it = iter(views * 10000)
    ms_map = best_ms(lambda: cutter.map(next(it)))
    maps, valid = cutter.map(views[0])
    ms_image = best_ms(lambda: cutter.image(frame, maps))
    ms_mask = best_ms(lambda: cutter.mask(views[0], GROUND, ROWS, valid))
    ms_view = best_ms(lambda: one_view(cutter, frame, next(it)))
    ms_exact = best_ms(lambda: one_view(exact, frame, next(it)), repeat=3, number=5)
    image, mask = one_view(cutter, frame, views[0])
    ms_png = best_ms(lambda: (encode_png(image), encode_png(mask)), repeat=3, number=5)
    (ma, va), (mb, _) = cutter.map(views[0]), exact.map(views[0])
    err = float(np.abs(ma[va] - mb[va]).max())
    sample = np.column_stack([rng.integers(0, 640, 2000), rng.integers(0, 480, 2000)])
    t = time.perf_counter()
    naive(cutter, frame, views[0], sample)
    ms_naive = (time.perf_counter() - t) / len(sample) * 640 * 480 * 1e3

    print("640x480 view (60 deg) of a 1920x1200 fisheye frame, one core")
    print(f"  stereographic table (once per camera): {t_table * 1e3:7.0f} ms, {table.size}^2 nodes")
    print(f"  map from the table:     {ms_map:6.2f} ms  (max {err:.3f} px from exact)")
    print(f"  image remap (bilinear): {ms_image:6.2f} ms")
    print(f"  exact mask:             {ms_mask:6.2f} ms")
    print(f"  one view, all three:    {ms_view:6.2f} ms  = {1e3 / ms_view:5.0f} views/s")
    print(f"  ... with exact maps:    {ms_exact:6.2f} ms  = {1e3 / ms_exact:5.0f} views/s")
    print(f"  PNG encoding (excluded): {ms_png:5.2f} ms  (image and mask)")
    print(
        f"  naive per-pixel loop:   {ms_naive:6.0f} ms  = {1e3 / ms_naive:7.3f} views/s (extrap.)"
    )
    print(f"  speed-up vs naive:      {ms_naive / ms_view:6.0f}x")


if __name__ == "__main__":
    main()
