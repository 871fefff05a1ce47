"""Refinement from the image: speed and accuracy on the demo, on one core.

1. Speed: one 640x480 demo frame's plain mask (decode, project, PNG encode: what the project
   stage does per frame) against the same plus `--refine`'s search (learned cue).
2. Calibration: the noise-free demo's dataset with its mount perturbed (pitch +1.5, roll -1,
   yaw +1 deg, height +5 cm), `calibrate` on up to 200 frames: time, the recovered mount
   against the truth, and the masks' IoU against the truth with the perturbed and the
   corrected mount.
3. `project --refine` on the noisy demo: mean IoU against the truth before and after, and the
   row-relative pose errors of the recorded and of the refined poses.

    python benchmarks/bench_refine.py CLEAN_DEMO NOISY_DEMO [--baseline SRC]
    python benchmarks/bench_refine.py --calibration-only CLEAN_DEMO [--size WxH] [--block PX]

CLEAN_DEMO and NOISY_DEMO are folders `autolabel demo OUT --no-noise` and `autolabel demo
OUT` wrote (made here, with --frames 200 and 100, when missing). `--scene
ideal|realistic|hilly` (any command) is the scene a missing folder is rendered with: `ideal`
by default, the labeller's own model, which every figure here had before the realistic scene
became the demo's default on 25 December. With `--baseline SRC` (a
source tree of another version, e.g. `git archive main | tar -x -C SRC`), the speed part is
also run on that version, alternately with this one, in the same run
(`--speed-only` runs only the speed part, `--refine-only NOISY_DEMO` only the third, which
also runs it with the map made from the survey smoothed over 2 m, `fieldmap --smooth-survey`).
`--calibration-only` runs only the calibration part; `--size` renders a missing CLEAN_DEMO
at that image size (the same scene), `--block` sets the calibration's block size in pixels
(default: about 20 000 blocks a frame, 4 px at 640x480).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import json  # noqa: E402
import math  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from autolabel.dataset import FRAMES, Dataset, encode_png, read_table  # noqa: E402
from autolabel.label.project import Projector  # noqa: E402
from autolabel.refine.cues import Cue  # noqa: E402
from autolabel.refine.search import SearchBox, grid_of, refine_image  # noqa: E402
from autolabel.stages.calibrate import CALIBRATION_SAMPLES, calibrate_dataset  # noqa: E402
from autolabel.stages.runtime import Pose, dataset_camera, dataset_field, ground_for  # noqa: E402
from autolabel.synth.perturb import perturbed_copy  # noqa: E402
from autolabel.synth.score import score  # noqa: E402
from autolabel.transform import Rigid  # noqa: E402

cv2.setNumThreads(1)


def autolabel_cmd() -> list[str]:
    """The command line of the autolabel this script imports (not just the one on PATH)."""
    return [sys.executable, "-m", "autolabel"]


def demo(folder: Path, *args: str) -> Path:
    """Return `folder`, where `autolabel demo` wrote the scene `--scene` (default ideal)."""
    scene = sys.argv[sys.argv.index("--scene") + 1] if "--scene" in sys.argv else "ideal"
    if not (folder / "dataset" / "dataset.json").is_file():
        cmd = [*autolabel_cmd(), "demo", str(folder), "--no-video", "-j", "1", "-q", *args]
        cmd += ["--scene", scene]
        subprocess.run(cmd, check=True)
    return folder


def project(ds: Path, *args: str, like: Path | None = None) -> None:
    """Run the project stage with the geometry and attitude the demo's run used (`like`'s)."""
    params = Dataset(like or ds).stage_params("project")
    same = ["--geometry", params["geometry"]] + (["--attitude"] if params["attitude"] else [])
    cmd = [*autolabel_cmd(), "project", str(ds), *same, *args, "--overwrite", "-q", "-j", "1"]
    subprocess.run(cmd, check=True)


def speed(clean: Path, repeat: int = 10) -> dict[str, float]:
    ds = Dataset(clean / "dataset")
    camera, mount, _ = dataset_camera(ds)
    params = ds.stage_params("project")
    fmap = dataset_field(ds.manifest(), ds.stored_path(params["field"]), "bench")
    row = ds.read(FRAMES).to_pylist()[len(ds.read(FRAMES)) // 2]
    pose = Pose(row["x_m"], row["y_m"], math.radians(row["yaw_deg"]))
    data = ds.path(row["image_path"]).read_bytes()
    projector = Projector(camera, mount)
    level = {**params, "attitude": False}

    def plain() -> None:
        cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        ground = ground_for(fmap, pose, level)
        encode_png(projector.label(ground.T_ground_base @ mount, ground.labeller))

    def refined() -> None:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        ground = ground_for(fmap, pose, level)
        box = SearchBox(0.064, math.radians(1.5))
        fit = refine_image(image, camera, mount, ground.T_ground_base, ground.labeller, Cue(), box)
        shifted = Rigid.from_xyz_rpy([0, fit.lateral, 0], [0, 0, fit.heading])
        encode_png(projector.label(ground.T_ground_base @ shifted @ mount, ground.labeller))

    grid_of(camera)
    out = {}
    for name, fn in (("plain mask", plain), ("mask + --refine (learned)", refined)):
        fn()
        t, cpu = time.perf_counter(), time.process_time()
        for _ in range(repeat):
            fn()
        wall, cpu = time.perf_counter() - t, time.process_time() - cpu
        out[name] = cpu / repeat
        print(
            f"  {name:28s} {wall * 1e3 / repeat:7.1f} ms wall, {cpu * 1e3 / repeat:7.1f} ms CPU "
            "/ frame"
        )
    ratio = out["mask + --refine (learned)"] / out["plain mask"]
    print(f"  --refine / plain mask (CPU): {ratio:.1f}x")
    return out


def baseline_speed(clean: Path, src: Path) -> None:
    """Run the speed part on the version in `src`, then on this one, twice each."""
    here = Path(__file__).resolve()
    for k in range(2):
        for name, path in (("baseline " + str(src), src), ("this version", here.parents[1])):
            print(f"speed, {name} (round {k + 1}):", flush=True)
            env = {**os.environ, "PYTHONPATH": str(path)}
            cmd = [sys.executable, str(here), "--speed-only", str(clean)]
            subprocess.run(cmd, check=True, env=env)


def calibration(clean: Path, tmp: Path, block: int | None = None) -> None:
    truth = json.loads((clean / "truth" / "truth.json").read_text())
    true_z = truth["camera_xyz"][2]
    true_rpy = np.degrees(truth["camera_rpy"])
    ds = perturbed_copy(clean / "dataset", tmp / "calibrated")
    size = int(truth["width"]) * int(truth["height"])
    samples = round(size / block**2) if block else CALIBRATION_SAMPLES
    t, cpu = time.perf_counter(), time.process_time()
    record = calibrate_dataset(ds, frames=200, apply=True, samples=samples)
    took, cpu = time.perf_counter() - t, time.process_time() - cpu
    err = np.asarray(record["camera"]["rpy_deg"]) - true_rpy
    dz = record["camera"]["xyz"][2] - true_z
    print(
        f"  calibrate, {len(record['frames'])} frames of {truth['width']}x{truth['height']} "
        f"px in {record['block_px']} px blocks: {took:.1f} s wall, {cpu:.1f} s CPU "
        "(one thread: the CPU time is what an idle core would take)"
    )
    print(
        f"  mount error after: roll {err[0]:+.3f}, pitch {err[1]:+.3f}, yaw {err[2]:+.3f} deg, "
        f"height {dz * 100:+.2f} cm"
    )
    for key in ("uncertainty", "uncertainty_jackknife"):
        u = record[key]
        print(
            f"  {key}: roll {u['roll_deg']:.3f}, pitch {u['pitch_deg']:.3f}, yaw "
            f"{u['yaw_deg']:.3f} deg, height {u['z_m'] * 100:.2f} cm"
        )
    project(ds)
    after = score(ds, clean / "truth").mean_iou
    # The same path with known mounts: the perturbed one, the true one (the comparison is
    # sound if it gives the noise-free demo's 0.9998), and the calibrated one with each
    # component's error alone (which component the IoU lost is in).
    alone = {"roll": err[0], "pitch": err[1], "yaw": err[2], "z": dz}
    cases = {"perturbed mount": None, "true mount": dict.fromkeys(alone, 0.0)}
    for key, value in alone.items():
        cases[f"only the {key} error left"] = {**dict.fromkeys(alone, 0.0), key: value}
    scores = {}
    for k, (name, error) in enumerate(cases.items()):
        copy = perturbed_copy(clean / "dataset", tmp / f"mount{k}", error)
        shutil.rmtree(copy / "masks")
        project(copy)
        scores[name] = score(copy, clean / "truth").mean_iou
        shutil.rmtree(copy)
    print(
        f"  mean IoU vs truth: calibrated {after:.4f}; "
        + ", ".join(f"{name} {value:.4f}" for name, value in scores.items())
    )


def refine(noisy: Path, tmp: Path) -> None:
    ds = tmp / "refined"
    shutil.copytree(noisy / "dataset", ds)
    before = score(ds, noisy / "truth").mean_iou
    shutil.rmtree(ds / "masks")
    t = time.perf_counter()
    project(ds, "--refine")
    took = time.perf_counter() - t
    after = score(ds, noisy / "truth").mean_iou
    frames = read_table(ds / FRAMES).to_pandas()
    want = read_table(noisy / "truth" / "poses.parquet").to_pandas()
    rms = lambda a: float(np.sqrt(np.nanmean(np.square(a))))  # noqa: E731
    lat = [
        rms(frames[c] - want.lateral_offset_m)
        for c in ("lateral_offset_m", "refined_lateral_offset_m")
    ]
    head = [
        rms(frames[c] - want.heading_error_deg)
        for c in ("heading_error_deg", "refined_heading_error_deg")
    ]
    status = frames.refine_status.value_counts().to_dict()
    print(f"  project --refine, {len(frames)} frames: {took:.1f} s; {status}")
    print(f"  mean IoU vs truth: recorded poses {before:.4f}, refined {after:.4f}")
    print(
        f"  lateral rms {lat[0] * 100:.2f} -> {lat[1] * 100:.2f} cm, "
        f"heading rms {head[0]:.3f} -> {head[1]:.3f} deg"
    )


def refine_smoothed(noisy: Path, tmp: Path, half: float = 2.0) -> None:
    """`refine` with the map made from the survey smoothed (`fieldmap --smooth-survey`)."""
    ds = tmp / "smoothed"
    shutil.copytree(noisy / "dataset", ds)
    field = ds / "field.geojson"
    cmd = [*autolabel_cmd(), "fieldmap", str(noisy / "centreline.csv"), "-o", str(field)]
    cmd += ["--dataset", str(ds), "--smooth-survey", str(half), "--overwrite", "-q"]
    subprocess.run(cmd, check=True)
    project(ds, like=noisy / "dataset")
    plain = score(ds, noisy / "truth").mean_iou
    t = time.perf_counter()
    project(ds, "--refine", like=noisy / "dataset")
    took = time.perf_counter() - t
    after = score(ds, noisy / "truth").mean_iou
    print(f"  survey smoothed over {half:g} m: project --refine {took:.1f} s")
    print(f"  mean IoU vs truth: recorded poses {plain:.4f}, refined {after:.4f}")


def main() -> None:
    args = sys.argv[1:]
    if args[0] == "--speed-only":
        import autolabel

        print(f"  ({autolabel.__file__})")
        speed(Path(args[1]))
        return
    if args[0] == "--calibration-only":
        size = args[args.index("--size") + 1] if "--size" in args else "640x480"
        block = int(args[args.index("--block") + 1]) if "--block" in args else None
        clean = demo(Path(args[1]), "--no-noise", "--frames", "200", "--size", size)
        print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared)")
        with tempfile.TemporaryDirectory() as tmp:
            print("calibration (noise-free demo, perturbed mount):")
            calibration(clean, Path(tmp), block)
        return
    if args[0] == "--refine-only":
        noisy = demo(Path(args[1]), "--frames", "100")
        print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared)")
        with tempfile.TemporaryDirectory() as tmp:
            print("per-frame refinement (noisy demo):")
            refine(noisy, Path(tmp))
            refine_smoothed(noisy, Path(tmp))
        return
    clean = demo(Path(args[0]), "--no-noise", "--frames", "200")
    noisy = demo(Path(args[1]), "--frames", "100")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared)")
    if "--baseline" in args:
        baseline_speed(clean, Path(args[args.index("--baseline") + 1]).resolve())
    else:
        print("speed (one 640x480 demo frame, one core):")
        speed(clean)
    with tempfile.TemporaryDirectory() as tmp:
        print("calibration (noise-free demo, perturbed mount):")
        calibration(clean, Path(tmp))
        print("per-frame refinement (noisy demo):")
        refine(noisy, Path(tmp))
        refine_smoothed(noisy, Path(tmp))


if __name__ == "__main__":
    main()
