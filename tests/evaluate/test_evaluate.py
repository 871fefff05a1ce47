"""`autolabel evaluate` on a noise-free demo dataset: against its truth, the pose, the CLI, docs."""

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import FRAMES, VIEWS, Dataset, FramePoses, read_png, write_png
from autolabel.errors import EvaluateError
from autolabel.evaluate.geometry import DatasetGeometry
from autolabel.evaluate.pose import PoseFitter, Search
from autolabel.evaluate.run import evaluate_dataset
from autolabel.evaluate.truth import write_truth_labelme
from autolabel.stages.runtime import Pose
from autolabel.synth.demo import run_demo
from autolabel.synth.record import SynthConfig
from autolabel.synth.score import Score

ROOT = Path(__file__).resolve().parents[2]


class Demo(NamedTuple):
    score: Score
    labels: Path


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """A noise-free demo (4 frames, 128x96) with its truth as PNG masks and as Labelme JSON."""
    out = tmp_path_factory.mktemp("evaluate") / "demo"
    config = SynthConfig(
        frames=4, width=128, height=96, position_noise=0, heading_noise=0, survey_noise=0
    )
    result = run_demo(out, config, video=None)
    labels = out / "labels"
    assert write_truth_labelme(out / "dataset", out / "truth", labels) == 4
    truth = {r["stamp_ns"]: r for r in pq.read_table(out / "truth" / "poses.parquet").to_pylist()}
    masks = out / "truth_png"
    for row in pq.read_table(out / "dataset" / FRAMES).to_pylist():
        shutil.copy(out / "truth" / truth[row["stamp_ns"]]["mask_path"], masks_dir(masks, row))
    return Demo(result.score, labels), out / "dataset", masks


def masks_dir(folder, row):
    folder.mkdir(exist_ok=True)
    return folder / f"{row['frame_id']}.png"


def test_truth_as_hand_labels_scores_like_the_demo(demo, tmp_path):
    result, dataset, truth = demo
    for labels in (truth, result.labels):  # PNG masks, then the demo's Labelme files
        report = evaluate_dataset(dataset, tmp_path / labels.name, labels=labels)
        assert report["frames"] == result.score.frames == 4
        assert report["classes"]["crop"]["iou"] == pytest.approx(result.score.iou_crop, abs=1e-12)
        assert report["classes"]["lane"]["iou"] == pytest.approx(result.score.iou_lane, abs=1e-12)
        assert report["miou"] == pytest.approx(result.score.mean_iou, abs=1e-12)
        assert report["scored"] == "auto labels"


def test_true_predictions_give_the_gnss_pose(demo, tmp_path):
    result, dataset, truth = demo
    report = evaluate_dataset(dataset, tmp_path / "out", predictions=truth)
    assert report["reference"] == "auto labels"
    # The same pair of masks as the demo's score, the other way round: the same IoUs.
    assert report["classes"]["crop"]["iou"] == pytest.approx(result.score.iou_crop, abs=1e-12)
    pose = report["pose"]
    assert pose["frames"] == 4
    assert pose["heading_mae_deg"] <= 0.1
    assert pose["lateral_mae_m"] <= 0.01
    rows = pq.read_table(tmp_path / "out" / "evaluation.parquet").to_pylist()
    assert len(rows) == 4
    for r in rows:
        assert abs(r["heading_error_deg"]) <= 0.1
        assert abs(r["lateral_error_m"]) <= 0.01
        assert r["pose_agreement"] > 0.99


def test_pose_fit_recovers_a_known_offset(demo):
    _, dataset, _ = demo
    ds = Dataset(dataset)
    geometry = DatasetGeometry.of(dataset)
    fitter = geometry.fitter()
    table = ds.read(FRAMES)
    p = FramePoses.of(table)
    mask = read_png(ds.path(table.column("mask_path")[0].as_py()))
    x, y, yaw = p.x[0], p.y[0], p.yaw[0]
    direction = float(geometry.scene.fmap.row_pose([x], [y], [yaw]).direction[0])
    shift, turn = 0.037, math.radians(1.3)
    moved = (
        x - math.sin(direction) * shift,
        y + math.cos(direction) * shift,
        yaw + turn,
        p.roll[0],
        p.pitch[0],
    )
    fit = geometry.fit(fitter, mask, Pose(*moved))
    assert fit.lateral == pytest.approx(-shift, abs=0.005)
    assert math.degrees(fit.heading) == pytest.approx(-1.3, abs=0.1)
    empty = geometry.fit(fitter, np.zeros_like(mask), Pose(*moved))
    assert math.isnan(empty.lateral)


def test_pruned_pose_search_equals_the_exhaustive_one_on_the_map(demo):
    """The curved map's labeller: skipping pixels labelled alike across a grid changes no fit."""
    _, dataset, _ = demo
    ds = Dataset(dataset)
    geometry = DatasetGeometry.of(dataset)
    full = PoseFitter(geometry.scene.camera, geometry.scene.mount, Search(prune=False))
    table = ds.read(FRAMES)
    p = FramePoses.of(table)
    mask = read_png(ds.path(table.column("mask_path")[1].as_py()))
    mask[np.random.default_rng(3).random(mask.shape) < 0.1] = 2  # a network's scattered errors
    pose = Pose(p.x[1], p.y[1] + 0.03, p.yaw[1] - 0.02, p.roll[1], p.pitch[1])
    fit = geometry.fit(geometry.fitter(), mask, pose)
    assert fit == geometry.fit(full, mask, pose)
    assert math.isfinite(fit.lateral)


def _documented(section: str) -> set[str]:
    """Return the keys a table of docs/evaluate.md documents, braces expanded."""
    text = (ROOT / "docs" / "evaluate.md").read_text(encoding="utf-8")
    body = text.split(f"### {section}\n", 1)[1].split("\n## ", 1)[0].split("\n### ", 1)[0]
    keys = set()
    for line in body.splitlines():
        if not line.startswith("| `"):
            continue
        for token in re.findall(r"`([^`]+)`", line.split("|")[1]):
            m = re.search(r"\{([^}]+)\}", token)
            parts = m.group(1).split(",") if m else [""]
            keys |= {token.replace(m.group(0), p) if m else token for p in parts}
    return keys


def flatten(report):
    """Dotted key paths of a report, with `<class>` and `<recording>` for the variable parts."""
    out = set()

    def walk(obj, path, parent):
        for k, v in obj.items():
            name = {"classes": "<class>", "per_recording": "<recording>"}.get(parent, k)
            key = f"{path}.{name}" if path else name
            if isinstance(v, dict):
                walk(v, key, k if parent not in ("classes", "per_recording") else None)
            else:
                out.add(key)

    walk(report, "", None)
    return out


def test_cli_writes_every_documented_key(demo, tmp_path):
    result, dataset, truth = demo
    views = pq.read_table(dataset / VIEWS).to_pylist()
    pcsv.write_csv(
        pa.Table.from_pylist(
            [
                {
                    "view_id": v["view_id"],
                    "row_angle_deg": v["row_angle_deg"] + 1.0,
                    "class": v["class"],
                }
                for v in views
            ]
            + [{"view_id": "nowhere/x/0", "row_angle_deg": 0.0, "class": "left"}]
        ),
        tmp_path / "views.csv",
    )
    out = tmp_path / "report"
    args = ["evaluate", dataset, "--labels", result.labels, "--predictions", truth]
    args += ["--views-predictions", tmp_path / "views.csv", "--ignore-band", "2", "-o", out, "-q"]
    args += ["-j", "1"]  # worker processes: test_worker_processes_give_the_report_of_one_process
    run = CliRunner().invoke(main, [str(a) for a in args])
    assert run.exit_code == 0, run.output
    assert run.output == ""
    for name in ("report.json", "evaluation.parquet", "report.md", "worst.png"):
        assert (out / name).is_file()
    report = json.loads((out / "report.json").read_text())
    assert flatten(report) == _documented("report.json")
    assert set(pq.read_table(out / "evaluation.parquet").column_names) == _documented(
        "evaluation.parquet"
    )
    assert report["views"]["angle_mae_deg"] == pytest.approx(1.0)
    assert report["views"]["class_accuracy"] == 1.0
    assert report["views"]["unmatched"] == ["nowhere/x/0"]
    assert report["auto_labels"]["miou"] == pytest.approx(result.score.mean_iou, abs=1e-12)
    md = (out / "report.md").read_text()
    for title in ("Table I:", "Table II:", "Table III:"):
        assert title in md


def test_cli_summary_and_errors(demo, tmp_path):
    _, dataset, truth = demo
    one = ["-j", "1"]  # no worker processes in the fast suite
    run = CliRunner().invoke(
        main, ["evaluate", str(dataset), "--labels", str(truth), "-o", str(tmp_path / "r"), *one]
    )
    assert run.exit_code == 0, run.output
    assert "evaluate: 4 frames, auto labels against hand labels: IoU crop 0.99" in run.output
    small = tmp_path / "small"
    write_png(small / "recording-000000.png", np.zeros((10, 12), np.uint8))
    run = CliRunner().invoke(
        main, ["evaluate", str(dataset), "--labels", str(small), "-o", str(tmp_path / "r2"), *one]
    )
    assert run.exit_code == 1
    assert re.search(r"error: .*recording-000000\.png: the labels are 12x10 px", run.output)
    run = CliRunner().invoke(main, ["evaluate", str(dataset), "-o", str(tmp_path / "r3")])
    assert run.exit_code == 1
    assert "nothing to score" in run.output
    (tmp_path / "a-file").write_text("")
    out = tmp_path / "a-file" / "report"
    run = CliRunner().invoke(
        main, ["evaluate", str(dataset), "--labels", str(truth), "-o", str(out), *one]
    )
    assert run.exit_code == 1
    assert f"error: {out}: cannot write the report" in run.output


BLOCK_COCO = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "pycocotools":
            raise ImportError(f"No module named {name!r}")
sys.meta_path.insert(0, Block())
from autolabel.cli import main
main(sys.argv[1:])
"""


def test_coco_without_pycocotools_is_a_one_line_error(demo, tmp_path):
    _, dataset, _ = demo
    coco = {"images": [{"id": 1, "file_name": "recording-000000.jpg", "width": 128, "height": 96}]}
    coco.update(
        annotations=[
            {"id": 1, "image_id": 1, "category_id": 1, "segmentation": [[0, 0, 9, 0, 9, 9]]}
        ]
    )
    coco.update(categories=[{"id": 1, "name": "crop"}])
    (tmp_path / "coco.json").write_text(json.dumps(coco))
    args = [
        "evaluate",
        str(dataset),
        "--labels",
        str(tmp_path / "coco.json"),
        "-o",
        str(tmp_path / "r"),
    ]
    run = subprocess.run([sys.executable, "-c", BLOCK_COCO, *args], capture_output=True, text=True)
    assert run.returncode == 1, run.stderr
    assert "pip install 'autolabel[coco]'" in run.stderr
    assert "Traceback" not in run.stderr


def _map_ground(geometry, pose, resolution):
    """Return what `DatasetGeometry.fit` fits a map mask against, at a raster resolution.

    (T_ground_base, labeller, lateral axis); resolution None: shapely's polygon labeller.
    """
    from autolabel.evaluate.geometry import _PAD
    from autolabel.transform import Rigid, rot_z

    x, y, yaw, roll, pitch = pose
    c, s = math.cos(yaw), math.sin(yaw)
    extent = geometry.scene.extent + 2 * _PAD
    ground = geometry.scene.fmap.ground(
        x - _PAD * c, y - _PAD * s, yaw, geometry="map", extent=extent, resolution=resolution
    )
    T = Rigid(rot_z(yaw), np.array([_PAD * c, _PAD * s, 0.0]))
    if geometry.scene.attitude:
        T = T @ Rigid.from_xyz_rpy([0.0, 0.0, 0.0], [roll, pitch, 0.0])
    direction = float(geometry.scene.fmap.row_pose([x], [y], [yaw]).direction[0])
    return T, ground.labeller, (-math.sin(direction), math.cos(direction))


def _poses(dataset):
    p = FramePoses.of(Dataset(dataset).read(FRAMES))
    return [(p.x[i], p.y[i], p.yaw[i], p.roll[i], p.pitch[i]) for i in range(len(p.x))]


def test_edge_map_labels_are_shapelys_on_the_clipped_map(demo):
    """Points anywhere, within a millimetre of an edge, and on vertices: shapely's labels."""
    from autolabel.evaluate.edgemap import EdgeMap

    _, dataset, _ = demo
    geometry = DatasetGeometry.of(dataset)
    pose = _poses(dataset)[1]
    _, labeller, _ = _map_ground(geometry, pose, None)
    yaw = pose[2]
    edges = EdgeMap.of(labeller, yaw)
    ox, oy = labeller.origin
    rng = np.random.default_rng(5)
    k = rng.integers(0, len(edges.x1), 20_000)
    t = rng.uniform(0.0, 1.0, len(k))
    on_edge = np.stack(
        [
            edges.x1[k] + t * (edges.x2[k] - edges.x1[k]) - ox + rng.normal(0, 1e-3, len(k)),
            edges.y1[k] + t * (edges.y2[k] - edges.y1[k]) - oy + rng.normal(0, 1e-3, len(k)),
        ],
        1,
    )
    c, s = math.cos(yaw), math.sin(yaw)
    bx, by = rng.uniform(-2.0, 8.0, 20_000), rng.uniform(-6.0, 6.0, 20_000)
    anywhere = np.stack([c * bx - s * by, s * bx + c * by], 1)
    vertices = np.stack([edges.x1[:200] - ox, edges.y1[:200] - oy], 1)
    xy = np.concatenate([anywhere, on_edge, vertices, [[np.nan, np.nan]]])
    got = edges.label(xy)
    assert (got == labeller.label(xy)).all()
    assert set(np.unique(got)) == {0, 1, 2}
    # The clearance raster never rules out a point that has a segment within reach.
    reach = np.full(len(xy) - 1, 0.004)
    far = edges.far(xy[:-1, 0], xy[:-1, 1], reach)
    point, _ = edges.near(xy[:-1, 0], xy[:-1, 1], reach)
    assert len(point) > 1000
    assert not far[point].any()


def test_pose_fit_on_the_edge_map_equals_the_raster_labellers(demo):
    """The project stage's raster labeller in place of the edge map: the same fits."""
    from autolabel.field.ground import Ground

    _, dataset, truth = demo
    geometry = DatasetGeometry.of(dataset)
    fitter = geometry.fitter()
    ids = Dataset(dataset).read(FRAMES).column("frame_id").to_pylist()
    for fid, (x, y, yaw, roll, pitch) in zip(ids, _poses(dataset), strict=True):
        mask = read_png(truth / f"{fid}.png")
        pose = (x, y + 0.02, yaw + 0.01, roll, pitch)
        T, raster, axis = _map_ground(geometry, pose, 0.02)
        slow = fitter.fit(mask, Ground(T, raster), axis, clip_extent=geometry.scene.extent)
        fast = geometry.fit(fitter, mask, Pose(*pose))
        assert fast == slow
        assert math.isfinite(fast.lateral)


@pytest.mark.slow  # starts a pool of worker processes
def test_worker_processes_give_the_report_of_one_process(demo, tmp_path):
    _, dataset, truth = demo
    one = evaluate_dataset(dataset, tmp_path / "one", predictions=truth, ignore_band=2, jobs=1)
    two = evaluate_dataset(dataset, tmp_path / "two", predictions=truth, ignore_band=2, jobs=2)
    assert two == one
    assert one["pose"]["frames"] == 4
    for name in ("evaluation.parquet", "worst.png"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    # A user's mistake found in a worker is the same one-line error.
    small = tmp_path / "small"
    for i in range(4):
        write_png(small / f"recording-{i:06d}.png", np.zeros((10, 12), np.uint8))
    with pytest.raises(EvaluateError, match=r"recording-00000\d\.png: the labels are 12x10 px"):
        evaluate_dataset(dataset, tmp_path / "three", labels=small, jobs=2)
