"""Evaluation speed: scoring 1920x1200 masks, and reading the row pose from them, on one core.

Per-frame figures are CPU time (best of a few runs), so a busy machine inflates them less;
the whole-dataset runs print CPU time and wall-clock frames/s.

Times one frame's comparison (summed confusion matrix, boundary F1 at 2 and 5 px, the ignore
band) on masks in memory, against the per-class boolean counting the demo's score does,
and against a naive per-pixel Python loop (on a subsample, extrapolated); the decoding of one
mask by each decoder; then, in each checkout: one frame's score, one mask's read and one pose
fit, and whole `evaluate_dataset` runs over a dataset of PNG masks on disk (decoding and report
included; the median frame's step, and the fixed rest), extrapolated to 1,000 frames.

With `--baseline DIR` (another checkout's root, e.g. `git worktree add /tmp/base main`) every
checkout runs in its own process on the same files, runs interleaved, so the before/after
ratios come from one run on one machine load. Without pyspng installed there is no
"no spng" row.

Then whole runs over a demo of 1920x1200 frames (`--pose-frames`, the demo's GNSS noise)
with its true masks as predictions: with the project stage's geometry in the dataset these
read the pose (Table III) too, and print its errors, which must not grow.

    python benchmarks/bench_evaluate.py [FRAMES] [--baseline DIR] [--repeat N] [--pose-frames N]
        [--pose-demo DIR] [--pose-only]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import timing  # noqa: E402

from autolabel.camera import OcamCamera  # noqa: E402
from autolabel.dataset import FRAMES, write_png, write_table  # noqa: E402

try:
    from autolabel.evaluate import decode
except ImportError:  # a baseline checkout from before the fast decoders (--worker runs only)
    decode = None  # type: ignore[assignment]
from autolabel.evaluate.metrics import confusion  # noqa: E402
from autolabel.evaluate.pose import PoseFitter  # noqa: E402
from autolabel.evaluate.run import evaluate_dataset  # noqa: E402
from autolabel.evaluate.tally import Tally  # noqa: E402
from autolabel.field.ground import Ground, StraightRows, planar_pose  # noqa: E402
from autolabel.label.project import label_image  # noqa: E402
from autolabel.transform import camera_mount  # noqa: E402

cv2.setNumThreads(1)
W, H = 1920, 1200
ROWS = StraightRows(1.25, 0.6125, 1, 5.0)
MOUNT = camera_mount([0.3, 0.0, 1.0], np.radians([0.0, 22.5, 0.0]))


def best_ms(fn, repeat=3, number=5):
    """Best CPU time per call (single-threaded work: not inflated by waiting on a busy machine)."""
    return timing.best_ms(fn, repeat, number, clock=time.process_time)


def per_class(ref, got):
    """The demo's score: boolean masks per class, intersection and union counted apart."""
    return [
        (np.count_nonzero((ref == k) & (got == k)), np.count_nonzero((ref == k) | (got == k)))
        for k in (0, 1, 2)
    ]


def naive_ms(ref, got, n=20_000):
    """Per pixel in Python, on n pixels, extrapolated to the frame."""
    a, b = ref.reshape(-1)[:n].tolist(), got.reshape(-1)[:n].tolist()
    cm = [[0] * 3 for _ in range(3)]
    t = time.process_time()
    for x, y in zip(a, b, strict=True):
        cm[x][y] += 1
    return (time.process_time() - t) * 1e3 * ref.size / n


def worker(dataset: str, out: str, jobs: int, predictions: str) -> None:
    """Run one `evaluate_dataset` in this process; print its times as JSON.

    The progress callback marks the CPU and wall clocks at every frame done, so the per-frame
    cost is the median step in one thread (robust to a busy machine's stalls; the mean step
    in threads, which finish frames in bursts) and the rest is fixed cost.
    """
    import autolabel

    marks: list[tuple[float, float]] = []

    @contextlib.contextmanager
    def progress(name, total):
        def step(n=1):
            marks.append((time.process_time(), time.perf_counter()))

        yield step

    import resource

    def children() -> float:
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    c, t, k = time.process_time(), time.perf_counter(), children()
    report = evaluate_dataset(dataset, out, predictions=predictions, jobs=jobs, progress=progress)
    dc, dt = time.process_time() - c, time.perf_counter() - t
    # Worker processes have been joined by now: their CPU is the children's.
    total_cpu = dc + children() - k
    steps = np.diff(np.array([(c, t), *marks]), axis=0)
    # Threads and workers finish frames in bursts: there the mean step after the first
    # result (the pool's start is fixed cost), in one thread the median.
    if jobs == 1:
        cpu, wall = np.median(steps, axis=0)
    else:
        cpu, wall = np.mean(steps[1:], axis=0) if len(steps) > 1 else steps[0]
    bf1 = report["boundary_f1"]
    print(
        json.dumps(
            {
                "cpu": float(cpu),
                "wall": float(wall),
                "fixed_cpu": dc - len(marks) * float(cpu),
                "fixed_wall": dt - len(marks) * float(wall),
                "total_cpu": total_cpu,
                "total_wall": dt,
                "frames": len(marks),
                "miou": report["miou"],
                "bf1": bf1,
                "pose": report["pose"],
                "from": autolabel.__file__,
            }
        )
    )


def parts_worker() -> None:
    """Print the best CPU ms of one frame's score, one mask's read and one pose fit, as JSON."""
    from autolabel.evaluate.formats.png import read_index_mask

    camera = OcamCamera.fit_equidistant(W, H, 190.0)
    truth = label_image(camera, planar_pose(0.0, 0.05, math.radians(2.0)) @ MOUNT, ROWS)
    pred = label_image(camera, planar_pose(0.0, 0.08, math.radians(3.0)) @ MOUNT, ROWS)
    score = best_ms(lambda: Tally(band_px=2.0).score(truth, pred))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mask.png"
        write_png(path, pred)
        read = best_ms(lambda: read_index_mask(path))
    fitter = PoseFitter(camera, MOUNT)
    ground = Ground(planar_pose(0.0, 0.05, math.radians(2.0)), ROWS)
    ms = best_ms(lambda: fitter.fit(pred, ground), repeat=3, number=1)
    fit = fitter.fit(pred, ground)
    out = {"score": score, "read": read, "pose": ms}
    print(json.dumps({**out, "cm": 100 * fit.lateral, "deg": math.degrees(fit.heading)}))


def fits_worker(dataset: str, pred: str) -> None:
    """Print the best CPU ms of fitting every demo frame's mask, and the fits, as JSON.

    The fits alone (Table III's search on the dataset's curved map), without the scoring
    or the reading of the masks.
    """
    from autolabel.dataset import Dataset, FramePoses
    from autolabel.evaluate.formats.png import read_index_mask
    from autolabel.evaluate.geometry import DatasetGeometry

    ds = Dataset(dataset)
    geometry = DatasetGeometry.of(ds.root)
    fitter = geometry.fitter()
    table = ds.read(FRAMES)
    ids = table.column("frame_id").to_pylist()
    masks = [read_index_mask(Path(pred) / f"{i}.png") for i in ids]
    if hasattr(geometry, "poses"):  # each frame's pose with the ground the project gave it
        poses = geometry.poses(table)
    else:  # a baseline from before the scene (24ef76d and older): plain pose tuples
        p = FramePoses.of(table)
        poses = [tuple(map(float, q)) for q in zip(p.x, p.y, p.yaw, p.roll, p.pitch, strict=True)]

    def fit_all():
        return [geometry.fit(fitter, m, q) for m, q in zip(masks, poses, strict=True)]

    ms = best_ms(fit_all, repeat=3, number=1) / len(masks)
    fits = [(f.lateral, f.heading, f.agreement) for f in fit_all()]
    kind = geometry.scene.geometry if hasattr(geometry, "scene") else geometry.geometry
    print(json.dumps({"ms": ms, "fits": fits, "geometry": kind}))


def run_in(
    checkout: Path, root: Path, out: Path, jobs: int, spng: bool = True, pred: Path | None = None
) -> dict:
    """Run `worker` with `checkout`'s autolabel first on the path; return its figures."""
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    pred = root / "pred" if pred is None else pred
    cmd = [sys.executable, __file__, "--worker", str(root), str(out), str(jobs), str(pred)]
    cmd += [] if spng else ["--no-spng"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def write_dataset(root: Path, truth: np.ndarray, pred: np.ndarray, frames: int) -> None:
    """Write a dataset of `frames` frames: its masks, predictions, a few images, the table."""
    rows = []
    for i in range(frames):
        fid = f"drive-{i:06d}"
        write_png(root / f"masks/drive/{fid}.png", truth)
        write_png(root / f"pred/{fid}.png", pred)
        if i < 8:  # the contact sheet's frames
            write_png(root / f"frames/drive/{fid}.png", np.full((H, W, 3), 80, np.uint8))
        rows.append(
            {
                "frame_id": fid,
                "recording": "drive",
                "image_path": f"frames/drive/{fid}.png",
                "width": W,
                "height": H,
                "mask_path": f"masks/drive/{fid}.png",
            }
        )
    write_table(root / FRAMES, pa.Table.from_pylist(rows))


def write_demo(root: Path, frames: int) -> Path:
    """Write a demo of `frames` 1920x1200 frames (the demo's noise); return its dataset folder.

    Its true masks, named like the frames, stand in for a network's predictions: with the
    project stage's geometry in the dataset, evaluating them reads the pose (Table III).
    """
    import shutil

    import pyarrow.parquet as pq

    from autolabel.synth.demo import run_demo
    from autolabel.synth.record import SynthConfig

    run_demo(root, SynthConfig(frames=frames, width=W, height=H), video=None)
    truth = pq.read_table(root / "truth" / "poses.parquet").to_pylist()
    by_stamp = {r["stamp_ns"]: r["mask_path"] for r in truth}
    (root / "pred").mkdir()
    for row in pq.read_table(root / "dataset" / FRAMES).to_pylist():
        mask = root / "truth" / by_stamp[row["stamp_ns"]]
        shutil.copy(mask, root / "pred" / f"{row['frame_id']}.png")
    return root / "dataset"


def decoders(path: Path) -> dict[str, float]:
    """Return ms per decode of one mask file by each decoder (the file's bytes in memory)."""
    data = path.read_bytes()
    buf = np.frombuffer(data, np.uint8)
    out = {"opencv": best_ms(lambda: cv2.imdecode(buf, cv2.IMREAD_UNCHANGED))}
    for name in decode.BACKENDS:
        out[name] = best_ms(lambda name=name: decode.decode_png(data, (name,)))
    try:
        import io

        from PIL import Image

        out["pillow"] = best_ms(lambda: np.asarray(Image.open(io.BytesIO(data))))
    except ImportError:
        pass
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("frames", nargs="?", type=int, default=40)
    parser.add_argument("--baseline", type=Path, help="another checkout to compare with")
    parser.add_argument("--repeat", type=int, default=2, help="whole runs per checkout")
    parser.add_argument(
        "--pose-frames", type=int, default=12, help="frames of the demo read for the pose (0: no)"
    )
    parser.add_argument(
        "--pose-demo",
        type=Path,
        help="a demo folder an earlier run made (dataset/, pred/) to read the pose of instead",
    )
    parser.add_argument("--pose-only", action="store_true", help="only the pose runs")
    args = parser.parse_args()
    frames = args.frames
    here = Path(__file__).resolve().parents[1]
    camera = OcamCamera.fit_equidistant(W, H, 190.0)
    truth = label_image(camera, planar_pose(0.0, 0.05, math.radians(2.0)) @ MOUNT, ROWS)
    pred = label_image(camera, planar_pose(0.0, 0.08, math.radians(3.0)) @ MOUNT, ROWS)
    load = os.getloadavg()
    print(
        f"machine load (1, 5, 15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} "
        f"on {os.cpu_count()} cores; fast decoders: {', '.join(decode.BACKENDS) or 'none'}"
    )
    t_cm = best_ms(lambda: confusion(truth, pred))
    t_pc = best_ms(lambda: per_class(truth, pred))
    t_full = best_ms(lambda: Tally(band_px=2.0).score(truth, pred))
    t_naive = naive_ms(truth, pred)
    print(f"confusion matrix   {t_cm:7.2f} ms/frame  ({t_pc / t_cm:.1f}x the per-class counting)")
    print(f"per-class counting {t_pc:7.2f} ms/frame  (the demo's score)")
    print(f"naive Python loop  {t_naive:7.0f} ms/frame  (extrapolated)")
    print(
        f"full frame score   {t_full:7.2f} ms/frame  (confusion, boundary F1 2/5 px, band): "
        f"{t_naive / t_full:.0f}x the naive loop; 1,000 frames in {t_full:.1f} s"
    )

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        write_dataset(root, truth, pred, frames)
        t_dec = decoders(root / "pred" / "drive-000000.png")
        line = ", ".join(f"{k} {v:.2f}" for k, v in t_dec.items())
        print(f"PNG decode         ms/mask (two per frame): {line}")
        runs: list[tuple[str, Path, bool]] = [("this", here, True)]
        if "spng" in decode.BACKENDS:
            runs.append(("this, no spng", here, False))
        if args.baseline is not None:
            runs.insert(0, ("baseline", args.baseline.resolve(), True))
        first = runs[0][0]
        print(f"each checkout in its own process, best of {args.repeat}, runs interleaved:")
        parts: dict[str, list[dict]] = {name: [] for name, _, _ in runs}
        for _rep in range(args.repeat):
            for name, checkout, spng in runs:
                cmd = [sys.executable, __file__, "--parts"] + ([] if spng else ["--no-spng"])
                env = {**os.environ, "PYTHONPATH": str(checkout)}
                done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                parts[name].append(json.loads(done.stdout.strip().splitlines()[-1]))
        best = {name: {k: min(r[k] for r in parts[name]) for k in parts[name][0]} for name in parts}
        for name, _, _ in runs:
            b = best[name]
            print(
                f"  {name:>14}: frame score {b['score']:5.2f} ms "
                f"({best[first]['score'] / b['score']:.2f}x {first}), mask read "
                f"{b['read']:5.2f} ms ({best[first]['read'] / b['read']:.2f}x), pose fit "
                f"{b['pose']:4.0f} ms ({best[first]['pose'] / b['pose']:.2f}x; found "
                f"{b['cm']:.4f} cm, {b['deg']:.5f} deg of 3 cm, 1 deg)"
            )
        print(
            f"evaluate_dataset over {frames} frames of PNG masks, scores only (no pose table), "
            "best of the runs, interleaved:"
        )
        # Without pyspng only in this process: workers import it afresh, so no 2-job runs.
        with_spng = [r for r in runs if r[2]]
        if not args.pose_only:
            whole_runs(with_spng, root, root / "pred", Path(tmp) / "out", args.repeat, best)
        if args.pose_frames or args.pose_demo:
            pose_runs(runs, Path(tmp), args.pose_frames, args.repeat, args.pose_demo)


def thousand(one: dict, two: dict) -> tuple[float, float, float, float]:
    """Return 1,000 frames' (CPU-s, wall-s) in 1 job and in 2, from runs of a few frames.

    1 job: the median frame's step times 1,000, plus the rest of the run (fixed). 2 jobs: wall
    is the mean step after the first result times 1,000, plus the rest (the workers' start
    included); CPU is that of threads' mean step when the run had no worker processes, else
    the 1-job CPU plus the CPU the worker run spent beyond the 1-job run (the workers' start,
    the same for any number of frames: a frame costs the same in a worker).
    """
    cpu1 = 1000 * one["cpu"] + one["fixed_cpu"]
    wall1 = 1000 * one["wall"] + one["total_wall"] - one["frames"] * one["wall"]
    wall2 = 1000 * two["wall"] + two["total_wall"] - two["frames"] * two["wall"]
    if two["total_cpu"] - two["fixed_cpu"] - two["frames"] * two["cpu"] > 0.1:  # workers
        cpu2 = cpu1 + two["total_cpu"] - one["total_cpu"]
    else:
        cpu2 = 1000 * two["cpu"] + two["fixed_cpu"]
    return cpu1, wall1, cpu2, wall2


def whole_runs(
    runs: list[tuple[str, Path, bool]],
    dataset: Path,
    pred: Path,
    out: Path,
    repeat: int,
    parts: dict[str, dict] | None = None,
) -> None:
    """Run `evaluate_dataset` in 1 and 2 jobs in each checkout, interleaved; print 1,000 frames."""
    got: dict[tuple[str, int], list[dict]] = {}
    for rep in range(repeat):  # interleaved: each checkout sees the same load
        for jobs in (1, 2):
            for k, (name, checkout, spng) in enumerate(runs):
                where = out / f"{k}-{jobs}-{rep}"
                got.setdefault((name, jobs), []).append(
                    run_in(checkout, dataset, where, jobs, spng, pred)
                )
    first = runs[0][0]
    for name, _, _ in runs:
        one, two = (
            {
                key: min(x[key] for x in got[name, jobs])
                for key in got[name, jobs][0]
                if key in ("cpu", "wall", "fixed_cpu", "total_cpu", "total_wall", "frames")
            }
            for jobs in (1, 2)
        )
        cpu1, wall1, cpu2, wall2 = thousand(one, two)
        base = min(x["cpu"] for x in got[first, 1])
        r = got[name, 1][0]
        same = all(
            (x["miou"], x["bf1"], x["pose"]) == (r["miou"], r["bf1"], r["pose"])
            for x in got[name, 1] + got[name, 2] + got[first, 1]
        )
        read = (
            f"; reading masks {100 * 2 * parts[name]['read'] / 1e3 / one['cpu']:.0f}% of a "
            "frame's CPU"
            if parts
            else ""
        )
        print(
            f"  {name:>14}: 1 job {1e3 * one['cpu']:5.1f} ms CPU/frame "
            f"({base / one['cpu']:.2f}x {first}), {1 / one['wall']:5.1f} frames/s; 2 jobs "
            f"{1 / two['wall']:5.1f} frames/s ({one['wall'] / two['wall']:.2f}x 1 job){read}"
        )
        print(
            f"  {'':>14}  1,000 frames: 1 job {cpu1:6.1f} CPU-s, {wall1:6.1f} wall-s; "
            f"2 jobs {cpu2:6.1f} CPU-s, {wall2:6.1f} wall-s"
        )
        pose = r["pose"]
        scores = (
            f"mIoU {r['miou']:.6f}, BF1 2/5 px {r['bf1']['2px']:.6f} {r['bf1']['5px']:.6f}"
            if r["miou"] is not None
            else ""
        )
        if pose is not None:
            scores += (
                f"; pose of {pose['frames']} frames: heading MAE {pose['heading_mae_deg']:.4f} "
                f"deg, RMS {pose['heading_rms_deg']:.4f}; lateral MAE "
                f"{100 * pose['lateral_mae_m']:.3f} cm, RMS {100 * pose['lateral_rms_m']:.3f}"
            )
        print(f"  {'':>14}  {scores}{'' if same else ' (DIFFERS between runs or checkouts)'}")


def pose_runs(
    runs: list[tuple[str, Path, bool]],
    tmp: Path,
    frames: int,
    repeat: int,
    demo: Path | None = None,
) -> None:
    """Time whole runs that read the pose from predictions (Table III), in each checkout."""
    t = time.perf_counter()
    if demo is None:
        demo = tmp / "demo"
        write_demo(demo, frames)
    dataset, pred = demo / "dataset", demo / "pred"
    frames = len(list(pred.glob("*.png")))
    made = time.perf_counter() - t
    print(
        f"evaluate_dataset over a demo of {frames} frames (noisy GNSS, {made:.0f} s to make), "
        "its true masks as predictions: scores and the pose (Table III), best of the runs, "
        "interleaved:"
    )
    fits: dict[str, list[dict]] = {name: [] for name, _, spng in runs if spng}
    for _rep in range(repeat):
        for name, checkout, spng in runs:
            if spng:
                env = {**os.environ, "PYTHONPATH": str(checkout)}
                cmd = [sys.executable, __file__, "--fits", str(dataset), str(pred)]
                done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                fits[name].append(json.loads(done.stdout.strip().splitlines()[-1]))
    first = runs[0][0]
    base = min(x["ms"] for x in fits[first])
    for name, got in fits.items():
        ms = min(x["ms"] for x in got)
        same = all(x["fits"] == fits[first][0]["fits"] for x in got)
        print(
            f"  {name:>14}: one pose fit on the curved map ({got[0]['geometry']}), CPU "
            f"{ms:6.1f} ms ({base / ms:.2f}x {first}), best of {repeat} x {frames} frames; "
            f"fits {'identical to' if same else 'DIFFER from'} the {first}'s"
        )
    whole_runs([r for r in runs if r[2]], dataset, pred, tmp / "pose", repeat)


if __name__ == "__main__":
    if "--no-spng" in sys.argv and decode is not None:
        decode.BACKENDS.pop("spng", None)
    if sys.argv[1:2] == ["--parts"]:
        parts_worker()
    elif sys.argv[1:2] == ["--fits"]:
        fits_worker(sys.argv[2], sys.argv[3])
    elif len(sys.argv) > 1 and sys.argv[1] == "--worker":
        worker(sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5])
    else:
        main()
