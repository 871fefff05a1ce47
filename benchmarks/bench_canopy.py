"""`calibrate --canopy` on realistic demo scenes of known canopy height: estimates against truth.

For each demo folder (`autolabel demo OUT --scene realistic --canopy-height H --frames N
--no-video` writes one; made here when missing), a copy of its dataset is calibrated with the
canopy fit twice: holding the canopy fit at the calibrated mount (the default) and at the
measured mount (`--canopy-mount measured`; the demo's measured mount is the true one). It
prints the time, the mount's height change, and the canopy's estimates (mound: the plants'
height and width; box: the labeller's) against the truth: the scene's canopy height (the
plants' height in a row's middle before the +-12 % bushiness and the gaps) and each row's
mean traced width (left minus right outline, plants' leaves included, gaps left out) over
the arc lengths the frames see (first base to 5 m past the last), and as the frames see them
(`seen_widths`: each base's look-ahead weighted per view angle along the row, which is where
a side row's pixels are: near the robot).

    python benchmarks/bench_canopy.py DEMO [DEMO ...] [--frames 80] [--make H ...]
        [--mounts calibrated,measured] [--ground plane|track|survey] [--cue CUE]
    python benchmarks/bench_canopy.py --labels

`--make H ...` renders the missing DEMO folders with those canopy heights (one per DEMO);
`--ground` calibrates on that ground (default: the project stage's, the plane on a demo);
`--labels` times the canopy model's labelling alone, on the plane and on a terrain;
`--cue` is calibrate's (`masks:DIR` with the scene's true plant masks tells the colour
evidence's part from the model's).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from autolabel.dataset import Dataset  # noqa: E402
from autolabel.field.terrain import Terrain  # noqa: E402
from autolabel.refine.canopy_model import RowRays  # noqa: E402
from autolabel.refine.cues import Cue  # noqa: E402
from autolabel.stages.calibrate import calibrate_dataset  # noqa: E402
from autolabel.stages.runtime import dataset_field  # noqa: E402
from autolabel.stages.scene import SceneOptions  # noqa: E402
from autolabel.synth.raycast import outlines_of  # noqa: E402
from autolabel.synth.scene import FieldScene  # noqa: E402
from autolabel.synth.world import World  # noqa: E402


def scene_of(truth: dict) -> FieldScene:  # type: ignore[type-arg]
    """Rebuild the demo's scene from truth.json."""
    s = dict(truth["scene"])
    world = World(**s.pop("world"))
    s["origin"], s["plant_bgr"] = tuple(s["origin"]), tuple(s["plant_bgr"])
    return FieldScene(**s, world=world)


def true_widths(demo: Path) -> dict[int, float]:
    """Return each row k's mean traced width over the stretch the frames see."""
    truth = json.loads((demo / "truth" / "truth.json").read_text())
    scene = scene_of(truth)
    poses = pq.read_table(demo / "truth" / "poses.parquet")
    s, _ = scene.to_row(np.asarray(poses["x_m"]), np.asarray(poses["y_m"]))
    arc = np.arange(float(s.min()), float(s.max()) + float(truth["extent"]), 0.004)
    out = {}
    for k in range(-int(truth["rows_each_side"]), int(truth["rows_each_side"]) + 1):
        right, left, _ = outlines_of(scene).at(np.full(len(arc), k), arc)
        w = left - right
        out[k] = float(np.mean(w[w > 0.05]))
    return out


def seen_widths(demo: Path, camera_height: float = 1.0) -> dict[int, float]:
    """Return each row k's traced width weighted as the frames see it: per angle along the row.

    A fisheye samples view angles about evenly, so each base's view of row k (at lateral
    y_k = k * spacing, the camera `camera_height` above the ground) weights the row's width x
    metres ahead by the angle it subtends there, D / (D^2 + x^2) with D = hypot(height, y_k),
    over the look-ahead; the bases' views are averaged (gaps left out, as `true_widths`).
    """
    truth = json.loads((demo / "truth" / "truth.json").read_text())
    scene = scene_of(truth)
    poses = pq.read_table(demo / "truth" / "poses.parquet")
    s, _ = scene.to_row(np.asarray(poses["x_m"]), np.asarray(poses["y_m"]))
    ahead = np.arange(0.0, float(truth["extent"]), 0.01)
    out = {}
    for k in range(-int(truth["rows_each_side"]), int(truth["rows_each_side"]) + 1):
        d = float(np.hypot(camera_height, k * float(truth["scene"]["lane_spacing"])))
        weight = np.tile(d / (d * d + ahead**2), len(s))
        arc = (s[:, None] + ahead[None]).ravel()
        right, left, _ = outlines_of(scene).at(np.full(len(arc), k), arc)
        w = left - right
        ok = w > 0.05
        out[k] = float(np.sum(w[ok] * weight[ok]) / np.sum(weight[ok]))
    return out


def map_rows(demo: Path) -> dict[int, int]:
    """Return the dataset field map's row ids and their lane offsets from the surveyed row."""
    ds = Dataset(demo / "dataset")
    path = ds.stored_path(ds.stage_params("fieldmap")["field"])
    assert path is not None
    fmap = dataset_field(ds.manifest(), path, str(ds.manifest_path))
    return {r.id: r.offset for r in fmap.rows}


def run(
    demo: Path, frames: int, mount: str, tmp: Path, ground: str | None = None, cue: str = "learned"
) -> tuple[dict, float]:  # type: ignore[type-arg]
    ds = tmp / f"{demo.name}-{mount}"
    shutil.rmtree(ds, ignore_errors=True)
    shutil.copytree(demo / "dataset", ds)
    t = time.process_time()
    scene = SceneOptions(ground=ground) if ground else None
    record = calibrate_dataset(
        ds, frames=frames, canopy=True, canopy_mount=mount, scene=scene, cue=Cue.parse(cue)
    )
    return record, time.process_time() - t


def bench_labels(repeat: int = 5) -> None:
    """Time `RowRays.labels` (10 candidates, 15,000 rays) on the plane and on a terrain."""
    rng = np.random.default_rng(1)
    d = rng.normal(size=(15000, 3))
    d[:, 0] = np.abs(d[:, 0]) * 2.0
    d[:, 2] = -np.abs(d[:, 2]) - 0.05
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    terrain = Terrain((0.3, -0.2), 0.15, (0.0, 0.02, -0.004, 0.0004), (0.03, 0.003), (-4.0, 15.0))
    hs, ws = np.linspace(0.0, 0.3, 10), np.linspace(0.5, 0.7, 10)
    origin = np.array([0.2, -0.07, 1.0])
    for name, ground in (("plane", None), ("terrain", terrain)):
        rays = RowRays(origin, d, 1.25, 1, 5.0, 0.01, ground)
        rays.labels(hs, ws)
        t = time.process_time()
        for _ in range(repeat):
            rays.labels(hs, ws)
        ms = (time.process_time() - t) / repeat * 1000
        print(f"  RowRays.labels on the {name}: {ms:.1f} ms CPU (10 candidates, 15,000 rays)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("demos", nargs="*", type=Path)
    ap.add_argument("--labels", action="store_true", help="time the canopy model's labels only")
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--make", nargs="*", type=float, default=[])
    ap.add_argument("--mounts", default="calibrated,measured")
    ap.add_argument("--ground", choices=("plane", "track", "survey"), default=None)
    ap.add_argument("--cue", default="learned", help="calibrate's --cue (masks:DIR: plant masks)")
    args = ap.parse_args()
    if args.labels:
        print(f"load {os.getloadavg()[0]:.2f}; {time.strftime('%Y-%m-%d %H:%M')}")
        bench_labels()
        return
    for demo, height in zip(args.demos, args.make, strict=False):
        if not (demo / "dataset").is_dir():
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "autolabel",
                    "demo",
                    str(demo),
                    "--scene",
                    "realistic",
                    "--canopy-height",
                    str(height),
                    "--frames",
                    str(args.frames),
                    "--no-video",
                    "-j",
                    "1",
                    "-q",
                ],
                check=True,
            )
    print(
        f"load {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}; {time.strftime('%Y-%m-%d %H:%M')}"
    )
    with tempfile.TemporaryDirectory() as t:
        for demo in args.demos:
            truth = json.loads((demo / "truth" / "truth.json").read_text())
            h_true = float(truth["scene"]["world"]["canopy_height_m"])
            widths = true_widths(demo)
            w_true = float(np.mean(list(widths.values())))
            rows = ", ".join(f"k={k}: {w:.3f}" for k, w in widths.items())
            print(f"{demo}: canopy {h_true:.3f} m; true mean widths {rows} (mean {w_true:.3f})")
            seen = ", ".join(f"k={k}: {w:.3f}" for k, w in seen_widths(demo).items())
            print(f"  widths as seen (weighted per view angle along the row): {seen}")
            print(f"  map rows (id: k): {map_rows(demo)}")
            for mount in args.mounts.split(","):
                r, cpu = run(demo, args.frames, mount, Path(t), args.ground, args.cue)
                box, dz = r["labeller"], r["delta"]["z_m"] * 100
                print(
                    f"  mount {mount:10s} ground {r['ground']} ({r['ground_frames']} frames) "
                    f"cpu {cpu:5.0f} s  mount dz {dz:+.1f} cm; mound H "
                    f"{r['canopy_height_m']:.3f} +- {r['canopy_height_uncertainty_m']:.3f} "
                    f"(err {r['canopy_height_m'] - h_true:+.3f})"
                    f", W {r['crop_width_m']:.3f} +- {r['crop_width_uncertainty_m']:.3f} "
                    f"(err {r['crop_width_m'] - w_true:+.3f}); box H {box['canopy_height_m']:.3f} "
                    f"+- {box['canopy_height_uncertainty_m']:.3f}, W {box['crop_width_m']:.3f}; "
                    f"agreement flat {r['canopy_score_flat']:.4f} mound "
                    f"{r['canopy_score_after']:.4f} box {box['score_after']:.4f}"
                )
                print(
                    f"    held camera height +- {r['camera_height_sd_m'] * 100:.1f} cm: mound "
                    f"dH/dz {r['canopy_height_per_camera_height']:+.2f}, dW/dz "
                    f"{r['crop_width_per_camera_height']:+.2f}; H +- fit "
                    f"{r['canopy_height_uncertainty_fit_m']:.3f}, camera "
                    f"{r['canopy_height_uncertainty_camera_m']:.3f}; significant "
                    f"{r['canopy_significant']}; box dH/dz "
                    f"{box['canopy_height_per_camera_height']:+.2f}, dW/dz "
                    f"{box['crop_width_per_camera_height']:+.2f}, significant {box['significant']}"
                )
                for i, rd in enumerate(r.get("canopy_rounds", [])):
                    print(
                        f"    round {i}: mount dz {rd['delta']['z_m'] * 100:+.1f} cm, pitch "
                        f"{rd['delta']['pitch_deg']:+.3f} deg; mound H {rd['canopy_height_m']:.3f}"
                        f", W {rd['crop_width_m']:.3f}; rows' W {rd.get('row_crop_width_m')}"
                    )
                if "canopy_rounds" in r:
                    print(
                        f"    converged {r['canopy_converged']}; final pitch "
                        f"{r['delta']['pitch_deg']:+.3f} deg +- {r['uncertainty']['pitch_deg']:.3f}"
                        f", dz +- {r['uncertainty']['z_m'] * 100:.1f} cm"
                    )
                cr = r["canopy_rows"]
                for i, rid in enumerate(cr["row"]):
                    print(
                        f"    row {rid}: H {cr['canopy_height_m'][i]:.3f} +- "
                        f"{cr['canopy_height_uncertainty_m'][i]:.3f}, W {cr['crop_width_m'][i]:.3f}"
                        f" +- {cr['crop_width_uncertainty_m'][i]:.3f}; dH/dz "
                        f"{cr['canopy_height_per_camera_height'][i]:+.2f}, dW/dz "
                        f"{cr['crop_width_per_camera_height'][i]:+.2f}"
                    )


if __name__ == "__main__":
    main()
