"""What the track and survey grounds recover of the terrain's cost, against a scene's truth.

The hilly demo's terrain costs its strip labels little in a drive's mean IoU, because its
outlines and canopy dominate (docs/project.md). This isolates the terrain: the demo's drive
over straight-edged strips on the hilly scene's terrain alone (its grade, cross-slope, bumps
and wheel ruts; no canopy, no ragged outlines), and over the same field made flat
(`World.with_terrain_grade(0)`: no grade, cross-slope or bumps; the ruts stay). Each is
rendered by `autolabel demo`'s pipeline into OUT/<name> (reused when there), its dataset
labelled on the plane (the demo's labels, `--attitude`) and on copies with `--ground track`
and `--ground survey`, and every labelling scored against the scene's truth masks. Printed:
the frames' mean of mean IoU (crop, lane), over the frames the track ground reaches (the
others fall back to the plane near the drive's end) and over all. `--world hilly` runs the
whole hilly scene instead (outlines and canopy too); `--no-noise` sets the sensor noise to 0;
`--grade PCT` sets the steepest grade (`World.with_terrain_grade`: the cross-slope and the
bumps scale with it; the scene's is 6 %), to see how the gain grows with the terrain's cost;
`--canopy-height M` labels every ground (the plane too) with that canopy.

    python benchmarks/bench_ground_gain.py OUT [--frames 80] [--world terrain|hilly] [--no-noise]
        [--grade PCT] [--canopy-height M]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import shutil  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
from bench_scenes import _config as config  # noqa: E402  (the demo's drive, its noise or none)

from autolabel.evaluate.run import evaluate_dataset  # noqa: E402
from autolabel.stages.project import project_dataset  # noqa: E402
from autolabel.stages.scene import SceneOptions  # noqa: E402
from autolabel.synth.demo import run_demo  # noqa: E402
from autolabel.synth.world import SCENES, World  # noqa: E402

TERRAIN = ("grade_pct", "grade_length_m", "cross_slope_pct", "bumps_m", "rut_depth_m")


def worlds(which: str, grade: float | None = None) -> dict[str, World]:
    """Return the scene (its grade set to `grade` %, when given) and its flat twin."""
    hilly = SCENES["hilly"]
    world = hilly if which == "hilly" else World(**{k: getattr(hilly, k) for k in TERRAIN})
    name = which
    if grade is not None and grade != world.grade_pct:
        world, name = world.with_terrain_grade(grade), f"{which} {grade:g} %"
    return {name: world, f"{which}, made flat": world.with_terrain_grade(0.0)}


def scores(dataset: Path, truth: Path, report: Path) -> dict[str, float]:
    """Return each frame's mean of crop and lane IoU against the truth masks."""
    shutil.rmtree(report, ignore_errors=True)
    evaluate_dataset(dataset, report, labels=truth)
    t = pq.read_table(report / "evaluation.parquet").to_pydict()
    return {
        f: 0.5 * (c + lane)
        for f, c, lane in zip(t["frame_id"], t["iou_crop"], t["iou_lane"], strict=True)
    }


def labelled(demo: Path, ground: str, jobs: int, canopy: float | None = None) -> Path:
    """Return a copy of the demo's dataset labelled on `ground` with `canopy` m of canopy.

    The demo's own labels (the plane, no canopy) are the dataset itself.
    """
    if ground == "plane" and canopy is None:
        return demo / "dataset"
    copy = demo / f"dataset_{ground}" if canopy is None else demo / f"dataset_{ground}_{canopy:g}"
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(demo / "dataset", copy)
    scene = SceneOptions(ground=ground, canopy_height=canopy)
    project_dataset(copy, scene, jobs=jobs, overwrite=True)
    return copy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--frames", type=int, default=80)
    parser.add_argument("--world", choices=("terrain", "hilly"), default="terrain")
    parser.add_argument("--no-noise", action="store_true")
    parser.add_argument("--grade", type=float, default=None, help="steepest grade, %%")
    parser.add_argument("--canopy-height", type=float, default=None, help="label with it, m")
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}, {time.strftime('%Y-%m-%d %H:%M')} UTC")
    results: dict[str, dict[str, dict[str, float]]] = {}
    reached: set[str] = set()
    for name, world in worlds(args.world, args.grade).items():
        demo = args.out / name.replace(", made ", "_").replace(" %", "pct").replace(" ", "_")
        t = time.process_time()
        run_demo(demo, config(world, args.frames, not args.no_noise), jobs=args.jobs, video=None)
        grounds = ("plane",) if "flat" in name else ("plane", "track", "survey")
        results[name] = {}
        for ground in grounds:
            ds = labelled(demo, ground, args.jobs, args.canopy_height)
            truth = demo / "truth" / "masks"
            results[name][ground] = scores(ds, truth, ds.with_name(f"report_{ds.name}"))
            if ground == "track":
                fr = pq.read_table(ds / "frames.parquet").to_pydict()
                pairs = zip(fr["frame_id"], fr["ground"], strict=True)
                reached = {f for f, g in pairs if g == ground}
        print(f"{name}: {time.process_time() - t:.0f} s CPU in this process", flush=True)
    every = set(next(iter(results.values()))["plane"])
    noise = "no" if args.no_noise else "default"
    canopy = "" if args.canopy_height is None else f", labels with a {args.canopy_height} m canopy"
    print(f"\n{args.frames} frames, {noise} noise{canopy}; mean IoU (crop, lane) of the frames")
    print(f"| labels | the {len(reached)} frames the track reaches | all {len(every)} frames |")
    print("|---|---|---|")
    for name, by_ground in results.items():
        for ground, per_frame in by_ground.items():
            near = np.mean([per_frame[f] for f in reached]) if reached else float("nan")
            every_mean = np.mean(list(per_frame.values()))
            print(f"| {name}, `--ground {ground}` | {near:.4f} | {every_mean:.4f} |")


if __name__ == "__main__":
    main()
