"""End-to-end throughput of `autolabel run` against its own I/O ceiling, measured in one run.

Writes (with the project's bag writer, `write_synthetic`) a recording of N 1920x1200 JPEG
frames with fixes, a dual-antenna attitude and a curved surveyed row; its rig asks `run` for
the curved map (`geometry = "map"`), the measured attitude and three 60 deg views per frame.
Then, in child processes so each has its own peak RSS:

- `run` with `--jobs 1` and `--jobs 2` into fresh datasets: frames/s, each stage's share, CPU
  seconds per frame (all processes), peak RSS of the main process and of any worker; both
  with project and views as one pass (`run`'s way, `stages.label_pass`) and as two separate
  passes, one after the other (unless `--fused-only`);
- `run` again on the complete `--jobs 2` dataset (the resume cost);
- the ceiling, timed in this process on the same frames: JPEG decode + the frame's ground +
  one mask + three views (image and mask) + the PNG encodes of those seven images, one frame
  after another on one core (before and after the runs; the faster is kept).

The ratio to the ceiling is run's frames/s over the ceiling's frames/s times the cores used
(meaningful on a quiet machine), and by CPU: the ceiling's CPU seconds a frame over run's (all
processes), which a loaded machine disturbs less.
Images are rendered at a quarter of the size and upsampled (the full-size ray cast takes
seconds a frame; only the recording's content matters here) and the truth masks are blank.

With `--rss-frames N`, `run --jobs 2` also labels a recording of N frames, and the peak RSS
of both lengths is printed side by side (memory should not grow with the recording).

    python benchmarks/bench_e2e.py [--frames 60] [--jobs 1 2] [--workdir DIR] [--against TREE]
        [--rss-frames 120] [--fused-only] [--ground track]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from timing import best_ms

W, H = 1920, 1200


class QuickRenderer:
    """The synthetic renderer at a quarter of the size, upsampled; blank truth masks."""

    def __init__(self, scene: Any, camera: Any) -> None:
        from autolabel.camera import OcamCamera, pixel_grid
        from autolabel.synth.render import Renderer

        small = OcamCamera.fit_equidistant(camera.width // 4, camera.height // 4, 190.0)
        self._small = Renderer(scene, small)
        self.size = (camera.width, camera.height)
        self.valid = np.isfinite(camera.pixel_to_ray(pixel_grid(*self.size))[:, 0])

    def render(self, T: Any) -> np.ndarray:
        return cv2.resize(self._small.render(T), self.size, interpolation=cv2.INTER_LINEAR)

    def truth(self, *args: Any) -> np.ndarray:
        return np.zeros(self.size[::-1], np.uint8)

    def frame(self, T: Any, *args: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The image, a blank truth and no edge distances (`Renderer.frame`'s shape)."""
        return self.render(T), self.truth(), np.full(self.size[::-1], np.inf)


def recording(workdir: Path, frames: int) -> Any:
    """Return the benchmark's recording in `workdir`, writing it when missing."""
    import autolabel.synth.record as record

    config = record.SynthConfig(frames=frames, width=W, height=H)
    root = workdir / f"recording-{frames}"
    found = record.existing_synthetic(root, config)
    if found is not None:
        return found
    shutil.rmtree(root, ignore_errors=True)
    import autolabel.synth.frames as rendering  # where write_synthetic's frames are rendered

    saved = rendering.Renderer
    rendering.Renderer = QuickRenderer  # type: ignore[misc,assignment]
    try:
        t = time.perf_counter()
        rec = record.write_synthetic(root, config)  # one process: the patched renderer
        print(f"wrote {frames} frames to {root} in {time.perf_counter() - t:.0f} s", flush=True)
        return rec
    finally:
        rendering.Renderer = saved


def run_chain(
    rig_path: str, rec: str, out: str, jobs: int, separate: bool = False
) -> dict[str, Any]:
    """Run `autolabel run` once (in this process) and return its timings and peak RSS.

    With `separate`, the views stage runs after the project stage as its own pass (`run`
    up to project, then `run` of views and preview), as `run` did before the fused pass.
    """
    import dataclasses

    from autolabel.rig import load_rig
    from autolabel.stages.pipeline import rig_options, run

    rig = load_rig(rig_path)
    options = dataclasses.replace(rig_options(rig), jobs=jobs)
    ground = os.environ.get("BENCH_E2E_GROUND")
    if ground:  # --ground: the project stage's (and so the views') ground surface
        stage = {**options.stage, "project": {**options.of("project"), "ground": ground}}
        options = dataclasses.replace(options, stage=stage)
    parts = [options]
    if separate:
        first = tuple(s for s in options.stages if s not in ("views", "preview"))
        rest = tuple(s for s in options.stages if s in ("views", "preview"))
        parts = [
            dataclasses.replace(options, stages=first),
            dataclasses.replace(options, stages=rest),
        ]
    stamps = [("start", time.perf_counter())]
    cpu0 = os.times()
    for part in parts:
        run(rig, [rec], out, part, on_stage=lambda n, s: stamps.append((n, time.perf_counter())))
    cpu1 = os.times()
    if not separate and "views" in options.stages:  # one pass: `run` reports both at its end
        stamps = [("project+views", t) if n == "project" else (n, t) for n, t in stamps]
        stamps = [(n, t) for n, t in stamps if n != "views"]
    cpu = sum(getattr(cpu1, k) - getattr(cpu0, k) for k in ("user", "system"))
    cpu += sum(getattr(cpu1, k) - getattr(cpu0, k) for k in ("children_user", "children_system"))
    stages = {b[0]: b[1] - a[1] for a, b in itertools.pairwise(stamps)}
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    workers = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {
        "wall": stamps[-1][1] - stamps[0][1],
        "cpu": cpu,
        "stages": stages,
        "rss_mb": rss,
        "worker_rss_mb": workers,
    }


def child(
    rig: str, rec: str, out: str, jobs: int, tree: Path | None = None, separate: bool = False
) -> dict[str, Any]:
    """Run the chain in a fresh interpreter (own peak RSS) and return its figures.

    With `tree`, the autolabel package of that source tree runs (a baseline checkout); with
    `separate`, project and views run as two passes.
    """
    here = str(Path(__file__).parent)
    code = (
        f"import json, sys; sys.path.insert(0, {here!r}); import bench_e2e as b; "
        f"print(json.dumps(b.run_chain({rig!r}, {rec!r}, {out!r}, {jobs}, {separate})))"
    )
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    # Run outside any source tree: `python -c` would import the autolabel of its working folder.
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=Path(out).parent
    )
    if done.returncode:
        sys.exit(f"run failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def ceiling(dataset: Path, n: int, encode: Any) -> tuple[float, float]:
    """Return wall and CPU seconds per frame of the ideal work (one core).

    The work: decode, the frame's ground, its mask, three views (image and mask), the encodes.
    """
    from autolabel.dataset import FRAMES, Dataset, FramePoses
    from autolabel.label.project import Projector
    from autolabel.label.views import StereoTable, ViewCutter
    from autolabel.stages.project import frame_mask
    from autolabel.stages.runtime import Pose, dataset_camera, dataset_field, ground_for
    from autolabel.stages.sampling import preset

    cv2.setNumThreads(1)
    ds = Dataset(dataset)
    camera, mount, _ = dataset_camera(ds)
    params = ds.stage_params("project")
    fmap = dataset_field(ds.manifest(), ds.stored_path(params["field"]), "bench")
    table = ds.read(FRAMES)
    poses = FramePoses.of(table)
    images = table.column("image_path").to_pylist()
    sampling = preset("ranges-60")
    projector = Projector(camera, mount)
    cutter = ViewCutter(
        camera,
        mount,
        sampling.width,
        sampling.height,
        math.radians(sampling.fov_deg),
        table=StereoTable(camera),
    )
    rows = np.flatnonzero(poses.posed)[:n]
    data = [np.fromfile(ds.path(images[i]), np.uint8) for i in rows]
    t, cpu = time.perf_counter(), time.process_time()
    for i, jpeg in zip(rows, data, strict=True):
        frame = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
        pose = Pose(*(float(a[i]) for a in (poses.x, poses.y, poses.yaw, poses.roll, poses.pitch)))
        ground = ground_for(fmap, pose, params)
        encode(frame_mask(projector, mount, fmap, pose, params))
        for view in sampling.draw(f"bench/{i}"):
            maps, valid = cutter.map(view)
            encode(cutter.image(frame, maps))
            encode(cutter.mask(view, ground.T_ground_base, ground.labeller, valid))
    return (time.perf_counter() - t) / len(rows), (time.process_time() - cpu) / len(rows)


def encoders(dataset: Path) -> None:
    """Compare lossless PNG encoders on one of the dataset's masks and one view image."""
    from autolabel.dataset import read_png
    from autolabel.png import BACKENDS

    mask = read_png(next(iter(sorted((dataset / "masks").rglob("*.png")))))
    view = read_png(next(iter(sorted((dataset / "views" / "images").rglob("*.png")))))
    candidates: list[tuple[str, Any]] = [
        ("OpenCV imencode (the old writer)", lambda im: cv2.imencode(".png", im)[1]),
    ]
    for name in BACKENDS:
        for level in (1, 4, 9):
            candidates.append((f"autolabel.png {name}, level {level}", _ours(name, level)))
    try:
        import imagecodecs

        def codecs(im: np.ndarray) -> bytes:
            rgb = np.ascontiguousarray(im[..., ::-1]) if im.ndim == 3 else im
            return bytes(imagecodecs.png_encode(rgb, level=1))

        candidates.append(("imagecodecs png_encode, level 1", codecs))
    except ImportError:
        print("  (imagecodecs not installed: pip install imagecodecs to compare it)")
    print(
        f"PNG encoders, one core: a {mask.shape[1]}x{mask.shape[0]} mask, "
        f"a {view.shape[1]}x{view.shape[0]} view image"
    )
    for label, fn in candidates:
        cells = []
        for image in (mask, view):
            ms = best_ms(lambda im=image, f=fn: f(im))
            cells.append(f"{ms:7.2f} ms {len(fn(image)) / 1e3:7.1f} kB")
        print(f"  {label:42s} mask {cells[0]}   view {cells[1]}")


def _ours(backend: str, level: int) -> Any:
    from autolabel.png import encode_png

    return lambda im: encode_png(im, level, backend)


def memory(work: Path, frames: int, jobs: int, reference: dict[str, Any], n: int) -> None:
    """Run `run --jobs J` on a recording of `frames` frames; print both lengths' peak RSS."""
    rec = recording(work, frames)
    out = work / f"dataset-rss-{frames}"
    shutil.rmtree(out, ignore_errors=True)
    other = child(str(rec.rig), str(rec.recording), str(out), jobs)
    print(f"peak RSS against recording length (--jobs {jobs}):")
    for length, r in sorted([(n, reference), (frames, other)]):
        print(
            f"  {length:5d} frames: {r['rss_mb']:.0f} MB main, {r['worker_rss_mb']:.0f} MB "
            f"worker ({length / r['wall']:.2f} frames/s)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--ceiling-frames", type=int, default=15)
    parser.add_argument("--workdir", type=Path, help="keep the recording here (reused)")
    parser.add_argument(
        "--against",
        type=Path,
        help="a baseline source tree (e.g. `git worktree add /tmp/base main`): each run is "
        "also done with its autolabel, interleaved with this tree's",
    )
    parser.add_argument(
        "--fused-only",
        action="store_true",
        help="skip the runs with project and views as separate passes",
    )
    parser.add_argument(
        "--ground",
        choices=("plane", "track"),
        help="run's ground surface (the ceiling stays the plane's)",
    )
    parser.add_argument(
        "--rss-frames",
        type=int,
        help="also run --jobs 2 on a recording of this many frames: peak RSS of both lengths",
    )
    args = parser.parse_args()
    if args.ground:
        os.environ["BENCH_E2E_GROUND"] = args.ground  # for the child processes' runs
    sys.path.insert(0, str(Path(__file__).parent))
    from autolabel.png import encode_png

    tmp = tempfile.TemporaryDirectory()
    work = args.workdir or Path(tmp.name)
    work.mkdir(parents=True, exist_ok=True)
    rec = recording(work, args.frames)
    rig, recording_ = str(rec.rig), str(rec.recording)
    n = args.frames
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f} at start", flush=True)
    results: dict[str, dict[str, Any]] = {}
    ceilings = []
    trees: list[tuple[str, Path | None, bool]] = [("", None, False)]
    if not args.fused_only:
        trees.insert(0, ("separate passes ", None, True))
    if args.against:
        trees.insert(0, ("baseline ", args.against, False))
    for jobs in args.jobs:
        for name, tree, separate in trees:
            out = work / f"dataset-{name.strip().replace(' ', '-') or 'this'}-j{jobs}"
            shutil.rmtree(out, ignore_errors=True)
            results[f"{name}--jobs {jobs}"] = r = child(
                rig, recording_, str(out), jobs, tree, separate
            )
            note = f"{name}--jobs {jobs}: {r['wall']:.1f} s wall, {r['cpu']:.1f} s CPU"
            print(f"  ({note})", flush=True)
        ceilings.append(ceiling(work / f"dataset-this-j{jobs}", args.ceiling_frames, encode_png))
    resumes = {}
    for name, tree, separate in trees:
        out = work / f"dataset-{name.strip().replace(' ', '-') or 'this'}-j{args.jobs[-1]}"
        resumes[name] = child(rig, recording_, str(out), args.jobs[-1], tree, separate)
    wall, cpu = min(c[0] for c in ceilings), min(c[1] for c in ceilings)
    print(
        "ceiling (decode + ground + mask + 3 views + 7 PNG encodes, one core): "
        f"{1 / wall:.1f} frames/s wall, {cpu * 1e3:.0f} ms CPU a frame"
    )
    print(f"{n} frames of {W}x{H}, curved map, attitude, three 60 deg views each")
    for label, r in results.items():
        jobs = int(label.split()[-1])
        fps = n / r["wall"]
        cores = min(jobs, os.cpu_count() or 1)
        shares = ", ".join(f"{k} {100 * v / r['wall']:.0f} %" for k, v in r["stages"].items())
        print(
            f"  {label}: {fps:5.2f} frames/s ({r['wall']:.1f} s) = "
            f"{fps * wall / cores:.2f}x the ceiling on {cores} core(s); "
            f"CPU {r['cpu'] / n * 1e3:.0f} ms a frame = {cpu / (r['cpu'] / n):.2f}x the ceiling "
            f"by CPU; peak RSS {r['rss_mb']:.0f} MB main, {r['worker_rss_mb']:.0f} MB worker"
        )
        print(f"      stages (share of wall time): {shares}")
    for jobs in args.jobs:
        one, two = results.get(f"--jobs {jobs}"), results.get(f"separate passes --jobs {jobs}")
        if one and two:
            print(
                f"  one pass against two, --jobs {jobs}: {two['wall'] / one['wall']:.2f}x the "
                f"frames/s, {two['cpu'] / one['cpu']:.2f}x less CPU"
            )
    for name, resume in resumes.items():
        fresh = results[f"{name}--jobs {args.jobs[-1]}"]["wall"]
        print(
            f"  {name}resume of the complete dataset: {resume['wall']:.1f} s = "
            f"{100 * resume['wall'] / fresh:.1f} % of the fresh run (goal < 2 %), "
            f"CPU {resume['cpu']:.1f} s"
        )
    if args.rss_frames:
        memory(work, args.rss_frames, args.jobs[-1], results[f"--jobs {args.jobs[-1]}"], n)
    encoders(work / f"dataset-this-j{args.jobs[0]}")
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
