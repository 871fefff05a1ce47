"""The synthetic scenes against their own truth: how far the strip labels are from each world.

Runs the demo (the default sensor noise, `--frames` frames at 640x480) on the ideal,
realistic and hilly scenes, and on the hilly scene made flat (`--terrain-grade 0`), and
prints for each the labels' IoU against the scene's truth, where the wrong pixels lie (within
10 cm of a true row edge or elsewhere) and the CPU one frame takes to render. Targets (issue
25): the realistic scene's strip labels in the range real frames score against hand labels
(crop IoU ~0.80-0.90); the hilly one shows the terrain's cost against its flat twin; the ideal
one stays >= 0.999 without noise (see `--no-noise`). `--figure PNG` writes a frame of the
realistic and the hilly scene beside its truth and its strip labels; `--ablate` prints what
each departure from the strip model costs alone, at the true poses.

    python benchmarks/bench_scenes.py [--frames N] [--jobs J] [--out DIR] [--figure PNG] [--ablate]
"""

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from autolabel.cli.common import default_jobs
from autolabel.dataset import FRAMES, Dataset, read_png
from autolabel.synth.demo import run_demo
from autolabel.synth.record import SynthConfig
from autolabel.synth.render import Renderer
from autolabel.synth.scene import FieldScene
from autolabel.synth.world import SCENES, World
from autolabel.transform import Rigid, camera_mount

TINT = np.array([[0, 0, 0], [60, 220, 60], [220, 60, 220]], np.uint8)  # BGR: crop, lane


def _config(world, frames, noise):
    scale = 1.0 if noise else 0.0
    base = SynthConfig()
    return SynthConfig(
        frames=frames,
        scene=FieldScene(world=world),
        position_noise=scale * base.position_noise,
        heading_noise=scale * base.heading_noise,
        survey_noise=scale * base.survey_noise,
    )


def _render_cpu(config):
    """CPU seconds of one 640x480 frame (image, truth and edges from one cast)."""
    scene = config.field_scene()
    renderer = Renderer(scene, config.camera())
    pose = config.drive.poses(scene, np.array([4.0]))
    T = pose.rigid(0) @ camera_mount(config.camera_xyz, config.camera_rpy)
    renderer.frame(T, pose.rigid(0), 1, 5.0)  # warm the scene's tables
    t = time.process_time()
    renderer.frame(T, pose.rigid(0), 1, 5.0)
    return time.process_time() - t


def ablation(world, frames=10, size=(320, 240)):
    """Return crop and lane IoU of strip labels at the true poses, each departure alone.

    The strips are the ideal scene's truth rendered from the true pose moved onto a level
    plane through the base (what the labeller assumes, with the attitude applied), so the
    figures are each departure's own cost, without pose noise.
    """
    base = SynthConfig(width=size[0], height=size[1])
    mount = camera_mount(base.camera_xyz, base.camera_rpy)
    flat = {"grade_pct": 0.0, "cross_slope_pct": 0.0, "bumps_m": 0.0}
    parts = {
        "all": world,
        "outlines alone": dataclasses.replace(world, canopy_height_m=0.0, rut_depth_m=0.0, **flat),
        "canopy alone": World(canopy_height_m=world.canopy_height_m),
        "terrain alone": dataclasses.replace(
            World(),
            **{k: getattr(world, k) for k in ("grade_pct", "grade_length_m", "cross_slope_pct")},
            bumps_m=world.bumps_m,
        ),
        "wheel tracks alone": World(rut_depth_m=world.rut_depth_m),
        "all but terrain": world.with_terrain_grade(0.0),
        "all but canopy": dataclasses.replace(world, canopy_height_m=0.0),
        "all but canopy and terrain": dataclasses.replace(
            world.with_terrain_grade(0.0), canopy_height_m=0.0
        ),
    }
    out = {}
    for name, w in parts.items():
        config = dataclasses.replace(base, scene=FieldScene(world=w))
        scene = config.field_scene()
        real = Renderer(scene, config.camera())
        strips = Renderer(dataclasses.replace(scene, world=World()), config.camera())
        poses = config.drive.poses(scene, np.linspace(1.0, 19.0, frames))
        inter, union = np.zeros(3), np.zeros(3)
        for i in range(frames):
            T_base = poses.rigid(i)
            level = Rigid(T_base.rotation, T_base.translation * np.array([1.0, 1.0, 0.0]))
            want = real.truth(T_base @ mount, T_base, 1, 5.0)
            got = strips.truth(level @ mount, level, 1, 5.0)
            for k in (1, 2):
                inter[k] += np.count_nonzero((got == k) & (want == k))
                union[k] += np.count_nonzero((got == k) | (want == k))
        out[name] = (inter[1] / union[1], inter[2] / union[2])
    return out


def _panel(root, index):
    """Return the frame `index` of a demo folder: image | truth | the dataset's strip labels."""
    ds = Dataset(root / "dataset")
    row = ds.read(FRAMES).to_pylist()[index]
    image = cv2.imread(str(ds.path(row["image_path"])))
    truth = read_png(root / "truth" / "masks" / row["recording"] / f"{row['frame_id']}.png")
    strips = read_png(ds.path(row["mask_path"]))

    def tint(mask):
        out = image.copy()
        m = mask > 0
        out[m] = (0.45 * image[m] + 0.55 * TINT[mask[m]]).astype(np.uint8)
        return out

    return np.concatenate([image, tint(truth), tint(strips)], axis=1)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--no-noise", action="store_true", help="no GNSS, attitude, survey noise")
    parser.add_argument("--out", type=Path, default=None, help="keep (and reuse) the demos here")
    parser.add_argument("--figure", type=Path, default=None)
    parser.add_argument("--ablate", action="store_true", help="each departure's cost alone")
    parser.add_argument("--ablate-only", action="store_true", help="only that (no demos)")
    args = parser.parse_args()
    jobs = default_jobs(args.jobs)
    runs = {
        "ideal": SCENES["ideal"],
        "realistic": SCENES["realistic"],
        "hilly": SCENES["hilly"],
        "hilly, made flat": SCENES["hilly"].with_terrain_grade(0.0),
    }
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        print(
            f"{args.frames} frames at 640x480, {'no' if args.no_noise else 'default'} noise, "
            f"{jobs} jobs; load average {os.getloadavg()[0]:.1f}"
        )
        print(
            "| scene | crop IoU | lane IoU | fwIoU | wrong px within 10 cm of an edge | "
            "pose error (rms) | render CPU a frame | demo wall time |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for name, world in runs.items() if not args.ablate_only else ():
            config = _config(world, args.frames, not args.no_noise)
            folder = out / name.replace(", made ", "_")
            t = time.perf_counter()
            result = run_demo(folder, config, jobs=jobs, video=None)
            wall = time.perf_counter() - t
            s = result.score
            print(
                f"| {name} | {s.iou_crop:.4f} | {s.iou_lane:.4f} | {s.fwiou:.4f} | "
                f"{100 * s.near_edge_share:.0f} % | {100 * s.lateral_rms_m:.1f} cm, "
                f"{s.heading_rms_deg:.2f} deg | {_render_cpu(config):.2f} s | "
                f"{wall:.0f} s{' (reused)' if result.reused_recording else ''} |"
            )
        if args.ablate or args.ablate_only:
            for name in ("realistic", "hilly"):
                print(f"\n{name}: strip labels at the true poses, each departure alone (320x240)")
                print("| departure | crop IoU | lane IoU |\n|---|---|---|")
                for part, (crop, lane) in ablation(SCENES[name]).items():
                    print(f"| {part} | {crop:.3f} | {lane:.3f} |")
        if args.figure:
            middle = args.frames // 2
            rows = [_panel(out / n, middle) for n in ("realistic", "hilly")]
            args.figure.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(args.figure), np.concatenate(rows, axis=0))
            print(f"figure: {args.figure} (frame {middle}: image | truth | strip labels)")


if __name__ == "__main__":
    main()
