"""How well `--boundary image` draws crop/lane edges: against hand labels and known truths.

1. The real strawberry frame `../shared/data/sintef/straight.png` at its documented pose
   (camera 0.9 m up, 0.033 m left, 22.15 deg down; rows 1.25 m apart, crop 0.49 of that,
   one row each side, 5 m), scored against its hand label `straight_hand.png` inside the
   region whose rays meet the ground 0-5 m ahead (255 elsewhere): crop, lane and fwIoU (crop
   and lane IoU weighted by their hand-label pixels), for `strips` and `image`, and for the
   image mode over a few bands and working grids (the defaults are not chosen on this frame).
2. Painted fisheye frames of known labels (rows 0.6125 m as the map says, 0.80 m, 0.45 m,
   and 0.6125 +- 0.2 m along the row): crop IoU against the truth.
3. With `--demo OUT` (a folder `autolabel demo OUT --scene S` wrote, truth masks in
   OUT/truth/masks): the demo dataset re-projected with `--boundary strips` and `image`,
   each scored against the truth by `autolabel evaluate`. Give it once per scene.

    python benchmarks/bench_boundary.py [--demo OUT ...] [--figure docs/images/boundary.png]

`--figure` draws straight.png's strips and image boundaries side by side, with the hand label.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from autolabel.camera import OcamCamera
from autolabel.camera.formats import load_camera
from autolabel.field.ground import CROP, LANE, StraightRows, planar_pose
from autolabel.label.project import label_image
from autolabel.refine import boundary as bnd
from autolabel.refine.boundary import Boundary, frame_band, work_grid
from autolabel.refine.redraw import redraw
from autolabel.synth.painted import MAP, WavyRows, paint
from autolabel.transform import camera_mount

SINTEF = Path(__file__).resolve().parents[2] / "shared" / "data" / "sintef"


def scores(mask, hand):
    """Return crop IoU, lane IoU and fwIoU of `mask` against `hand` where hand != 255."""
    ok = hand != 255
    iou, n = {}, {}
    for k in (CROP, LANE):
        a, b = (mask == k) & ok, (hand == k) & ok
        iou[k], n[k] = (a & b).sum() / max((a | b).sum(), 1), b.sum()
    fw = (iou[CROP] * n[CROP] + iou[LANE] * n[LANE]) / (n[CROP] + n[LANE])
    return iou[CROP], iou[LANE], fw


def image_mode(image, strips, camera, T, T_base, rows, options, pixels=bnd.WORK_PIXELS):
    grid = work_grid(camera, pixels)
    lane = rows.lane_spacing - rows.crop_width
    band = frame_band(grid, T, T_base, rows, options.fitted(rows.crop_width, lane))
    return redraw(strips, grid.coarse(image), band, options, rows.crop_width)


def straight(figure=None):
    camera = load_camera(SINTEF / "realsense_model.xml")
    image = cv2.imread(str(SINTEF / "straight.png"))
    hand = cv2.imread(str(SINTEF / "straight_hand.png"), cv2.IMREAD_GRAYSCALE)
    rows = StraightRows(1.25, 0.49 * 1.25, 1, 5.0)
    T_base = planar_pose(0.0, 0.0, 0.0)
    T = T_base @ camera_mount([0.0, 0.033, 0.9], [0.0, math.radians(22.15), 0.0])
    strips = label_image(camera, T, rows)
    out = image_mode(image, strips, camera, T, T_base, rows, Boundary("image"))
    print("straight.png against straight_hand.png, inside 5 m (crop, lane, fwIoU)")
    for name, mask in (("strips:          ", strips), ("image (defaults):", out.mask)):
        c, lane, fw = scores(mask, hand)
        print(f"  {name} crop {c:.3f}  lane {lane:.3f}  fwIoU {fw:.3f}")
    print(f"    separation {out.separation:.2f}, moved {out.moved:.1%} of crop and lane")
    print("    crop_width_fit_m, rows left to right, 1 m sections:", out.widths)
    if figure is not None:
        draw(figure, image, strips, out.mask, hand)
    print("  sensitivity (image mode, fwIoU):")
    for band in (0.10, 0.15, 0.20):
        line = []
        for pixels in (20_000, 40_000, 80_000, 320_000):
            o = image_mode(image, strips, camera, T, T_base, rows, Boundary("image", band), pixels)
            line.append(f"{pixels // 1000}k {scores(o.mask, hand)[2]:.3f}")
        print(f"    band {band:.2f} m: grid " + ", ".join(line))
    return out


def draw(path, image, strips, redrawn, hand):
    """Write the figure: strips | image mode, crop/lane outlines over the frame; the hand
    label's outline (white, thin) on both."""
    from autolabel.label.draw import outline

    panels = []
    for mask, title in ((strips, "--boundary strips"), (redrawn, "--boundary image")):
        pic = outline(image, mask)
        edge = cv2.morphologyEx(
            np.where(hand == 255, 0, hand).astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((2, 2))
        )
        pic[(edge > 0) & (hand != 255)] = (255, 255, 255)
        cv2.putText(pic, title, (10, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2)
        panels.append(pic)
    cv2.imwrite(str(path), np.hstack(panels))
    print(f"  figure -> {path}")


def painted():
    print("painted 190-deg fisheye frames of known labels, map rows 0.6125 m (crop IoU)")
    mount = camera_mount([0.3, 0.05, 1.0], np.radians([1.0, 22.5, -2.0]))
    T_base = planar_pose(0.0, 0.07, math.radians(2.0))
    T = T_base @ mount
    for size in ((640, 480), (1920, 1200)):
        camera = OcamCamera.fit_equidistant(*size, 190.0)
        strips = label_image(camera, T, MAP)
        line = []
        for name, rows in (
            ("as the map", WavyRows(0.6125)),
            ("0.80 m", WavyRows(0.80)),
            ("0.45 m", WavyRows(0.45)),
            ("0.6125 +- 0.2 m", WavyRows(0.6125, 0.2)),
        ):
            truth = label_image(camera, T, rows)
            frame = paint(truth, seed=0)
            out = image_mode(frame, strips, camera, T, T_base, MAP, Boundary("image"))
            a, b = scores(strips, truth)[0], scores(out.mask, truth)[0]
            line.append(f"{name}: {a:.3f} -> {b:.3f}")
        print(f"  {size[0]}x{size[1]}: " + "; ".join(line))


def demo(folder: Path):
    """Re-project a demo dataset with strips and image, each scored against the truth."""
    print(f"demo {folder}: the dataset re-projected, scored against {folder}/truth/masks")
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("strips", "image"):
            ds = Path(tmp) / f"ds_{mode}"
            shutil.copytree(folder / "dataset", ds, ignore=shutil.ignore_patterns("views"))
            run = [sys.executable, "-m", "autolabel", "project", str(ds), "-q", "--overwrite"]
            subprocess.run([*run, "--boundary", mode], check=True)
            report = Path(tmp) / f"report_{mode}"
            subprocess.run(
                [sys.executable, "-m", "autolabel", "evaluate", str(ds), "--labels",
                 str(folder / "truth" / "masks"), "-o", str(report), "-q"],
                check=True,
            )  # fmt: skip
            r = json.loads((report / "report.json").read_text())
            print(f"  {mode:6s}: {_summary(r)}")


def _summary(report):
    r = report.get("auto_labels") or report
    c = r["classes"]
    return (
        f"crop IoU {c['crop']['iou']:.4f}, lane IoU {c['lane']['iou']:.4f}, "
        f"fwIoU {r['fwiou']:.4f} ({r['frames']} frames)"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", type=Path, action="append", default=[])
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if SINTEF.is_dir():
        straight(args.figure)
    else:
        print(f"{SINTEF} is absent: the real frame is skipped")
    painted()
    for folder in args.demo:
        demo(folder)


if __name__ == "__main__":
    main()
