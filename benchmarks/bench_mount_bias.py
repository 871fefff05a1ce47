"""The mount search at the true mount on one-cause scenes: what terrain does to `calibrate`.

Each scene is the demo's drive (80 frames of 640x480 unless `--frames`) over straight-edged
strips on flat ground with at most one terrain part (`flat`, `cross` a 1 % cross-slope,
`grade` a 1.5 % grade swing, `bumps` 1 cm bumps, `ruts` 2 cm wheel tracks), or the realistic
scene without its canopy (`realistic0`), rendered by `autolabel demo`'s pipeline into
OUT/<scene> (reused when there). A copy of each dataset is calibrated at the true mount with
`--ground plane` and `--attitude` (the demo's labels), and the correction found is printed with
its uncertainty: every correction is an error here. Where `calibrate` would refuse the
optimum as flat, the correction is printed with the refusal.

`--truth` calibrates a second copy whose frames carry the scene's true poses and whose cue is
the true plant masks (`--cue masks:DIR`), so only the search itself is left; `--starts CM ...`
also sets the copy's mount height off by those centimetres (the search's start: the roll it
finds should not depend on it).

    python benchmarks/bench_mount_bias.py OUT [--scenes flat ruts ...] [--truth] [--starts 1.4 -1.4]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

import autolabel.refine.calibrate as mount_search  # noqa: E402
from autolabel.errors import RefineError  # noqa: E402
from autolabel.field.ground import CROP  # noqa: E402
from autolabel.refine.cues import Cue  # noqa: E402
from autolabel.stages.calibrate import calibrate_dataset  # noqa: E402
from autolabel.stages.scene import SceneOptions  # noqa: E402
from autolabel.synth.demo import run_demo  # noqa: E402
from autolabel.synth.record import SynthConfig  # noqa: E402
from autolabel.synth.scene import FieldScene  # noqa: E402
from autolabel.synth.world import SCENES, World  # noqa: E402

SCENE_WORLDS = {
    "flat": World(),
    "cross": World(cross_slope_pct=1.0),
    "grade": World(grade_pct=1.5, grade_length_m=25.0),
    "bumps": World(bumps_m=0.01),
    "ruts": World(rut_depth_m=0.02),
    "realistic0": dataclasses.replace(SCENES["realistic"], canopy_height_m=0.0),
}
POSE_COLUMNS = ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")
REFUSED: list[str] = []
_check_flat = mount_search._check_flat


def _noted(*args: object) -> None:
    """Note where calibrate would refuse the optimum as flat, and go on: every figure counts."""
    try:
        _check_flat(*args)  # type: ignore[arg-type]
    except RefineError as err:
        REFUSED.append(str(err).split(";")[0])


mount_search._check_flat = _noted  # type: ignore[assignment]


def calibrate_copy(src: Path, dst: Path, frames: int, cue: Cue | None, dz: float) -> str:
    """Calibrate a copy of the dataset `src` (mount height set off by `dz` m); one line."""
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst)
    if dz:
        manifest = json.loads((dst / "dataset.json").read_text())
        manifest["camera"]["xyz"][2] += dz
        (dst / "dataset.json").write_text(json.dumps(manifest))
    scene = SceneOptions(ground="plane", attitude=True)
    rec = calibrate_dataset(dst, frames=frames, scene=scene, cue=cue, output=dst / "cal.json")
    d, u = rec["delta"], rec["uncertainty"]
    cells = [f"{k} {d[k]:+.3f} +-{u[k]:.3f}" for k in ("roll_deg", "pitch_deg", "yaw_deg")]
    z = f"z {100 * d['z_m']:+.2f} +-{100 * u['z_m']:.2f} cm"
    refused = f" (calibrate refuses it: {REFUSED.pop()})" if REFUSED else ""
    return f"{', '.join(cells)}, {z}; significant {rec['significant'] or 'none'}{refused}"


def with_truth(demo: Path, dst: Path) -> Cue:
    """Give the dataset copy `dst` the scene's true poses; return the true plant masks' cue."""
    table = pq.read_table(dst / "frames.parquet")
    truth = pq.read_table(demo / "truth" / "poses.parquet")
    for name in POSE_COLUMNS:
        i = table.schema.get_field_index(name)
        table = table.set_column(i, table.schema.field(i), truth.column(name).cast(pa.float64()))
    pq.write_table(table, dst / "frames.parquet")
    plants = demo / "plants"
    plants.mkdir(exist_ok=True)
    for mask in sorted((demo / "truth" / "masks").rglob("*.png")):
        labels = cv2.imread(str(mask), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(plants / mask.name), np.where(labels == CROP, 255, 0).astype(np.uint8))
    return Cue("masks", plants)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--scenes", nargs="+", default=list(SCENE_WORLDS), choices=SCENE_WORLDS)
    parser.add_argument("--frames", type=int, default=80)
    parser.add_argument("--truth", action="store_true")
    parser.add_argument("--starts", nargs="*", type=float, default=[], metavar="CM")
    args = parser.parse_args()
    for name in args.scenes:
        demo = args.out / name
        config = SynthConfig(scene=FieldScene(world=SCENE_WORLDS[name]), frames=args.frames)
        run_demo(demo, config, jobs=1, video=None)
        t = time.process_time()
        line = calibrate_copy(demo / "dataset", demo / "measured", args.frames, None, 0.0)
        print(f"{name}, measured poses, learned cue: {line} ({time.process_time() - t:.0f} s CPU)")
        if not (args.truth or args.starts):
            continue
        truth = demo / "truth_poses"
        shutil.rmtree(truth, ignore_errors=True)
        shutil.copytree(demo / "dataset", truth)
        cue = with_truth(demo, truth)
        for dz_cm in [0.0, *args.starts]:
            line = calibrate_copy(truth, demo / "truth_run", args.frames, cue, dz_cm / 100)
            print(f"{name}, true poses and masks, height {dz_cm:+g} cm: {line}", flush=True)


if __name__ == "__main__":
    main()
