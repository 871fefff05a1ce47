"""Evaluation speed: scoring 1920x1200 masks, and reading the row pose from them, on one core.

Per-frame figures are CPU time (best of a few runs), so a busy machine inflates them less;
the whole-dataset run prints wall and CPU time.

Times one frame's comparison (summed confusion matrix, boundary F1 at 2 and 5 px, the ignore
band) on masks in memory, against the per-class boolean counting the demo's score does,
and against a naive per-pixel Python loop (on a subsample, extrapolated); then a whole
`evaluate_dataset` run over a dataset of PNG masks on disk (decoding included), extrapolated
to 1,000 frames; then the pose fit of one mask.

    python benchmarks/bench_evaluate.py [FRAMES]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import math  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402

from autolabel.camera import OcamCamera  # noqa: E402
from autolabel.dataset import FRAMES, read_png, write_png, write_table  # noqa: E402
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


def main() -> None:
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 40
    camera = OcamCamera.fit_equidistant(W, H, 190.0)
    truth = label_image(camera, planar_pose(0.0, 0.05, math.radians(2.0)) @ MOUNT, ROWS)
    pred = label_image(camera, planar_pose(0.0, 0.08, math.radians(3.0)) @ MOUNT, ROWS)
    load = os.getloadavg()
    print(
        f"machine load (1, 5, 15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} "
        f"on {os.cpu_count()} cores"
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
        for jobs in (1, 2):
            t, c = time.perf_counter(), time.process_time()
            out = Path(tmp) / f"out{jobs}"
            report = evaluate_dataset(root, out, predictions=root / "pred", jobs=jobs)
            dt, dc = time.perf_counter() - t, time.process_time() - c
            print(
                f"evaluate_dataset   {frames} frames of PNG masks, {jobs} thread(s): {dt:.2f} s "
                f"wall, {dc:.2f} s CPU (PNG decoding and report included): 1,000 frames in "
                f"{1000 * dt / frames:.0f} s wall, {1000 * dc / frames:.0f} s CPU; "
                f"mIoU {report['miou']:.4f}"
            )
        t_png = best_ms(lambda: read_png(root / "pred" / "drive-000000.png"))
        print(f"PNG decode         {t_png:7.2f} ms/mask (two per frame)")

    fitter = PoseFitter(camera, MOUNT)
    ground = Ground(planar_pose(0.0, 0.05, math.radians(2.0)), ROWS)
    t_fit = best_ms(lambda: fitter.fit(pred, ground), repeat=2, number=2)
    fit = fitter.fit(pred, ground)
    print(
        f"pose fit           {t_fit:7.0f} ms/frame  (found {100 * fit.lateral:.2f} cm, "
        f"{math.degrees(fit.heading):.3f} deg; the prediction is 3.00 cm, 1.000 deg off)"
    )


if __name__ == "__main__":
    main()
