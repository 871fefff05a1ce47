"""Evaluation speed: scoring 1920x1200 masks, and reading the row pose from them, on one core.

Per-frame figures are CPU time (best of a few runs), so a busy machine inflates them less;
the whole-dataset run prints wall and CPU time.

Times one frame's comparison (summed confusion matrix, boundary F1 at 2 and 5 px, the ignore
band) on masks in memory, against the per-class boolean counting the demo's score does,
and against a naive per-pixel Python loop (on a subsample, extrapolated); the decoding of one
mask by each decoder; then whole `evaluate_dataset` runs over a dataset of PNG masks on disk
(decoding and report included), extrapolated to 1,000 frames; then the pose fit of one mask.

With `--baseline DIR` (another checkout's root, e.g. `git worktree add /tmp/base main`) the
whole runs alternate between that checkout and this one, each in its own process on the same
files, so the before/after ratio comes from one run on one machine load.

    python benchmarks/bench_evaluate.py [FRAMES] [--baseline DIR] [--repeat N]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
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
SMALL = 8
"""Frames of the short run that measures the fixed cost (the contact sheet's frames)."""
MOUNT = camera_mount([0.3, 0.0, 1.0], np.radians([0.0, 22.5, 0.0]))


def best_ms(fn, repeat=3, number=5):
    """Best CPU time per call (single-threaded work: not inflated by waiting on a busy machine)."""
    fn()
    best = math.inf
    for _ in range(repeat):
        t = time.process_time()
        for _ in range(number):
            fn()
        best = min(best, (time.process_time() - t) / number)
    return best * 1e3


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


def worker(dataset: str, out: str, jobs: int, spng: bool) -> None:
    """Run one `evaluate_dataset` in this process and print its wall and CPU seconds as JSON."""
    import autolabel

    if not spng and decode is not None:
        decode.BACKENDS.pop("spng", None)
    t, c = time.perf_counter(), time.process_time()
    report = evaluate_dataset(dataset, out, predictions=Path(dataset) / "pred", jobs=jobs)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    bf1 = report["boundary_f1"]
    print(
        json.dumps(
            {"wall": dt, "cpu": dc, "miou": report["miou"], "bf1": bf1, "from": autolabel.__file__}
        )
    )


def run_in(checkout: Path, root: Path, out: Path, jobs: int, spng: bool = True) -> dict:
    """Run `worker` with `checkout`'s autolabel first on the path; return its figures."""
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    cmd = [sys.executable, __file__, "--worker", str(root), str(out), str(jobs)]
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
        root, small = Path(tmp) / "ds", Path(tmp) / "small"
        write_dataset(root, truth, pred, frames)
        write_dataset(small, truth, pred, SMALL)
        t_dec = decoders(root / "pred" / "drive-000000.png")
        line = ", ".join(f"{k} {v:.2f}" for k, v in t_dec.items())
        print(f"PNG decode         ms/mask (two per frame): {line}")
        runs: list[tuple[str, Path, bool]] = [("this", here, True)]
        decoder = {"this": next(iter(decode.BACKENDS), "opencv"), "baseline": "opencv"}
        if "spng" in decode.BACKENDS:
            runs.append(("this, no spng", here, False))
            decoder["this, no spng"] = "isal"
        if args.baseline is not None:
            runs.insert(0, ("baseline", args.baseline.resolve(), True))
        print(
            f"evaluate_dataset over {frames} and {SMALL} frames (the difference: the per-frame "
            f"cost; the {SMALL}-frame run less it: the fixed cost, report and contact sheet), "
            f"best of {args.repeat}, each checkout in its own process, runs interleaved:"
        )
        for jobs in (1, 2):
            got: dict[str, list[tuple[dict, dict]]] = {name: [] for name, _, _ in runs}
            for _rep in range(args.repeat):  # interleaved: each checkout sees the same load
                for k, (name, checkout, spng) in enumerate(runs):
                    out = Path(tmp) / f"out-{k}-{len(got[name])}-{jobs}"
                    big = run_in(checkout, root, out, jobs, spng)
                    few = run_in(checkout, small, out.with_name(out.name + "s"), jobs, spng)
                    got[name].append((big, few))
            base = None
            for name, _, _ in runs:
                cpu = [min(r[i]["cpu"] for r in got[name]) for i in (0, 1)]
                wall = [min(r[i]["wall"] for r in got[name]) for i in (0, 1)]
                per_cpu = (cpu[0] - cpu[1]) / (frames - SMALL)
                per_wall = (wall[0] - wall[1]) / (frames - SMALL)
                fixed = cpu[1] - SMALL * per_cpu
                base = base or per_cpu
                first = got[name][0][0]
                same = first["miou"] == got[runs[0][0]][0][0]["miou"] and (
                    first["bf1"] == got[runs[0][0]][0][0]["bf1"]
                )
                dec = decoder[name]
                print(
                    f"  {name:>14}, {jobs} thread(s): {1e3 * per_cpu:5.1f} ms CPU/frame "
                    f"({base / per_cpu:.2f}x {runs[0][0]}), {1 / per_wall:5.1f} frames/s wall; "
                    f"1,000 frames: {1000 * per_cpu + fixed:5.1f} CPU-s, "
                    f"{1000 * per_wall + wall[1] - SMALL * per_wall:5.1f} s wall "
                    f"(fixed {fixed:.1f} CPU-s); decoding ({dec}) "
                    f"{100 * 2 * t_dec[dec] / 1e3 / per_cpu:.0f}% of a frame's CPU; "
                    f"mIoU {first['miou']:.6f}, BF1 2/5 px {first['bf1']['2px']:.6f} "
                    f"{first['bf1']['5px']:.6f}{'' if same else ' (DIFFERS from the first)'}"
                )

    print("pose fit of one 1920x1200 mask (CPU, best of 3), each checkout in its own process:")
    for name, checkout, _ in runs:
        fit = json.loads(
            subprocess.run(
                [sys.executable, __file__, "--pose"],
                env={**os.environ, "PYTHONPATH": str(checkout)},
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
        )
        print(
            f"  {name:>14}: {fit['ms']:5.0f} ms/frame (found {fit['cm']:.4f} cm, "
            f"{fit['deg']:.5f} deg; the prediction is 3.00 cm, 1.000 deg off)"
        )


def pose_worker() -> None:
    """Print the best CPU ms of one pose fit and what it found, as JSON."""
    camera = OcamCamera.fit_equidistant(W, H, 190.0)
    pred = label_image(camera, planar_pose(0.0, 0.08, math.radians(3.0)) @ MOUNT, ROWS)
    fitter = PoseFitter(camera, MOUNT)
    ground = Ground(planar_pose(0.0, 0.05, math.radians(2.0)), ROWS)
    ms = best_ms(lambda: fitter.fit(pred, ground), repeat=3, number=1)
    fit = fitter.fit(pred, ground)
    print(json.dumps({"ms": ms, "cm": 100 * fit.lateral, "deg": math.degrees(fit.heading)}))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--pose"]:
        pose_worker()
    elif len(sys.argv) > 1 and sys.argv[1] == "--worker":
        worker(sys.argv[2], sys.argv[3], int(sys.argv[4]), "--no-spng" not in sys.argv)
    else:
        main()
