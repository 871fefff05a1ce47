"""The demo's speed: rendering one synthetic frame, and the whole `autolabel demo`.

Target (issue 7): the demo (100 frames at 640x480, every stage, the score) in under 2 minutes
on 2 cores. The renderer (ray cast + procedural texture + true mask) is compared with a naive
per-pixel Python loop doing the same ray-ground intersection and row lookup, timed on a
subsample and extrapolated.

    python benchmarks/bench_demo.py [--frames N] [--jobs J]
"""

import argparse
import itertools
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from timing import best_ms

from autolabel.camera import pixel_grid
from autolabel.cli.common import default_jobs
from autolabel.synth.demo import run_demo
from autolabel.synth.record import SynthConfig
from autolabel.synth.render import Renderer
from autolabel.transform import camera_mount

SUBSAMPLE = 3000


def naive_truth(scene, camera, T, T_base, n_pixels):
    """Per pixel: ray, ground hit, row coordinates, label, in plain Python."""
    uv = pixel_grid(camera.width, camera.height)[:: (camera.width * camera.height) // n_pixels]
    R, c = T.rotation.tolist(), T.translation.tolist()
    yaw = T_base.rpy()[2]
    bx, by = T_base.translation[:2]
    out = []
    for u, v in uv:
        ray = camera.pixel_to_ray(np.array([[u, v]]))[0]
        if not math.isfinite(ray[0]):
            out.append(0)
            continue
        d = [sum(R[i][j] * ray[j] for j in range(3)) for i in range(3)]
        if d[2] >= 0:
            out.append(0)
            continue
        lam = -c[2] / d[2]
        x, y = c[0] + lam * d[0], c[1] + lam * d[1]
        s, lat = scene.to_row(np.array(x), np.array(y))
        ahead = (x - bx) * math.cos(yaw) + (y - by) * math.sin(yaw)
        keep = 0 <= ahead <= 5.0 and 0 <= s <= scene.row_length
        k = round(float(lat) / scene.lane_spacing)
        crop = keep and abs(lat - k * scene.lane_spacing) <= scene.crop_width / 2 and abs(k) <= 1
        out.append(1 if crop else (2 if keep and abs(lat) < scene.lane_spacing else 0))
    return len(uv)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=None)
    args = parser.parse_args()

    config = SynthConfig(frames=args.frames)
    scene, camera = config.field_scene(), config.camera()
    renderer = Renderer(scene, camera)
    mount = camera_mount(config.camera_xyz, config.camera_rpy)
    poses = config.drive.poses(scene, np.array([3.0]))
    T_base = poses.rigid(0)
    T = T_base @ mount
    render = best_ms(lambda: renderer.render(T))
    truth = best_ms(lambda: renderer.truth(T, T_base, 1, 5.0))
    t = time.perf_counter()
    n = naive_truth(scene, camera, T, T_base, SUBSAMPLE)
    naive = (time.perf_counter() - t) / n * camera.width * camera.height * 1e3
    print(f"render {camera.width}x{camera.height}: {render:.1f} ms/frame")
    print(
        f"true mask: {truth:.1f} ms/frame; naive per-pixel loop {naive:.0f} ms/frame "
        f"(extrapolated from {n} px): {naive / truth:.0f}x faster"
    )

    jobs = default_jobs(args.jobs)
    stamps = {"start": time.perf_counter()}
    with tempfile.TemporaryDirectory() as tmp:
        run_demo(
            Path(tmp) / "demo",
            config,
            jobs=jobs,
            on_stage=lambda name, s: stamps.__setitem__(name, time.perf_counter()),
        )
    stamps["end"] = time.perf_counter()
    names = list(stamps)
    parts = [f"{b} {stamps[b] - stamps[a]:.1f} s" for a, b in itertools.pairwise(names)]
    total = stamps["end"] - stamps["start"]
    print(
        f"demo, {args.frames} frames, {jobs} jobs: {total:.1f} s (target < 120 s): "
        + ", ".join(parts)
    )


if __name__ == "__main__":
    main()
