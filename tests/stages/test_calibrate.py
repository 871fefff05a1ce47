import json
import math
import shutil

import cv2
import numpy as np
import pyarrow as pa
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import FRAMES, Dataset, read_png
from autolabel.refine.calibrate import SYSTEMATIC, _left_out, corrected_mount
from autolabel.stages.calibrate import calibrate_dataset
from autolabel.synth.perturb import perturbed_copy
from autolabel.synth.record import SynthConfig, write_synthetic
from autolabel.synth.scene import FieldScene
from autolabel.synth.score import score
from autolabel.transform import Rigid, camera_mount


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """A noise-free synthetic drive, extracted, mapped and projected with the true mount."""
    tmp = tmp_path_factory.mktemp("calibrate")
    config = SynthConfig(
        frames=10,
        fps=1.0,  # frames 0.5 m apart see different plants
        width=480,
        height=360,
        position_noise=0.0,
        heading_noise=0.0,
        survey_noise=0.0,
        camera_xyz=(0.3, 0.04, 1.0),
        camera_rpy=(math.radians(0.5), math.radians(22.5), math.radians(-1.0)),
        scene=FieldScene(rows=4),
    )
    rec = write_synthetic(tmp / "synthetic", config)
    (tmp / "options.toml").write_text('[pipeline]\nstages = ["extract", "fieldmap", "project"]\n')
    ds = tmp / "dataset"
    options = ["--options", tmp / "options.toml", "-q", "-j", "1"]
    result = invoke("run", rec.rig, rec.recording, "-o", ds, *options)
    assert result.exit_code == 0, result.output
    return rec, ds, config


def test_calibrate_recovers_a_perturbed_mount_and_apply_relabels(synthetic, tmp_path):
    rec, src, config = synthetic
    ds = perturbed_copy(src, tmp_path / "ds")
    result = invoke("calibrate", ds, "--apply", "--seed", "3")
    assert result.exit_code == 0, result.output
    assert "[camera]\nxyz = [" in result.output
    record = json.loads((ds / "calibration.json").read_text())
    assert set(record) >= {
        "camera",
        "delta",
        "uncertainty",
        "score_before",
        "score_after",
        "frames",
    }
    assert record["seed"] == 3
    assert record["block_px"] == 3  # 480x360 over about 20 000 blocks
    assert record["method"] == "balance"  # the map's raster ground
    assert (record["ground"], record["ground_frames"]) == ("plane", 0)  # the project's ground
    assert record["score_after"] > record["score_before"]
    xyz, rpy = record["camera"]["xyz"], record["camera"]["rpy_deg"]
    true_rpy = np.degrees(config.camera_rpy)
    # Ten small frames leave pitch and height trading off along a ridge: this noise-free
    # fixture comes back within 1.3 cm and 0.22 deg (seed 3; the demo's 200 frames within
    # 0.15 deg and 1 cm, benchmarks/bench_refine.py): the bounds are those with a margin.
    assert abs(xyz[2] - config.camera_xyz[2]) < 0.016
    np.testing.assert_allclose(rpy, true_rpy, atol=0.3)
    assert xyz[1] == pytest.approx(config.camera_xyz[1])  # the lateral offset stays fixed
    # The uncertainty covers the error left (the jackknife's spread alone need not).
    u, spread = record["uncertainty"], record["uncertainty_jackknife"]
    names = ("roll_deg", "pitch_deg", "yaw_deg")
    for name, err in zip(names, np.abs(np.asarray(rpy) - true_rpy), strict=True):
        assert spread[name] <= u[name]
        assert err <= 3 * u[name], (name, err, u)
    assert abs(xyz[2] - config.camera_xyz[2]) <= 3 * u["z_m"]
    assert u["y_m"] == 0.0
    # The total is the jackknife's and the systematic part in quadrature (rounded as stored).
    for name, sys_part in zip((*names, "z_m"), SYSTEMATIC, strict=False):
        scale = 1.0 if name == "z_m" else math.degrees(1.0)
        want = math.hypot(spread[name], sys_part * scale)
        assert u[name] == pytest.approx(want, abs=1e-4 if name != "z_m" else 1e-5)
    assert (ds / "calibration.toml").read_text().count("[camera]") == 1

    manifest = Dataset(ds).manifest()
    assert manifest["camera"]["xyz"] == xyz
    assert manifest["camera"]["measured"]["xyz"][2] == pytest.approx(1.05)
    assert manifest["stages"]["project"]["complete"] is False
    # The masks of the old mount are stale: project refuses to resume, --overwrite redoes them.
    refused = invoke("project", ds, "-q")
    assert refused.exit_code == 1
    assert "camera.rpy_deg" in refused.output
    assert invoke("project", ds, "-q", "--overwrite", "-j", "1").exit_code == 0
    assert score(ds, rec.truth).mean_iou > 0.9  # 0.88 with the perturbed mount


def test_calibrate_samples_sets_the_block_size_it_records(synthetic, tmp_path):
    _, src, _ = synthetic
    ds = tmp_path / "ds"
    shutil.copytree(src, ds)
    # 480x360 over 4 800 blocks: 6 px blocks, 80 x 60 of them.
    record = calibrate_dataset(ds, samples=4800)
    assert record["block_px"] == 6
    assert json.loads((ds / "calibration.json").read_text())["block_px"] == 6


def test_calibrate_refuses_without_evidence(synthetic, tmp_path):
    _, src, _ = synthetic
    ds = tmp_path / "ds"
    shutil.copytree(src, ds)
    masks = tmp_path / "plants"
    masks.mkdir()
    for fid in Dataset(ds).read(FRAMES).column("frame_id").to_pylist():
        cv2.imwrite(str(masks / f"{fid}.png"), np.zeros((360, 480), np.uint8))
    result = invoke("calibrate", ds, "--cue", f"masks:{masks}")
    assert result.exit_code == 1
    assert "only 0 of 10 frames show crop and lane apart with cue masks:" in result.output
    assert not (ds / "calibration.json").exists()


def test_project_refine_keeps_both_poses_and_fixes_an_offset_drive(synthetic, tmp_path):
    rec, src, _ = synthetic
    ds = tmp_path / "ds"
    shutil.copytree(src, ds)
    shutil.rmtree(ds / "masks")
    # Every fix 6 cm to the right and turned 1 deg: a biased antenna lever arm.
    table = Dataset(ds).read(FRAMES)
    d = table.to_pydict()
    yaw = np.radians(d["yaw_deg"])
    d["x_m"] = list(np.array(d["x_m"]) + 0.06 * np.sin(yaw))
    d["y_m"] = list(np.array(d["y_m"]) - 0.06 * np.cos(yaw))
    d["yaw_deg"] = list(np.array(d["yaw_deg"]) + 1.0)
    Dataset(ds).write(FRAMES, table.from_pydict(d, schema=table.schema))
    args = ["project", ds, "-q", "--overwrite", "-j", "1", "--refine-range", "0.12", "2"]
    assert invoke(*args[:-3]).exit_code == 0
    offset = score(ds, rec.truth).mean_iou
    shutil.rmtree(ds / "masks")
    result = invoke(*args, "--refine")
    assert result.exit_code == 0, result.output
    frames = Dataset(ds).read(FRAMES).to_pandas()
    assert set(frames.refine_status) <= {"refined", "weak_evidence", "at_limit"}
    assert (frames.refine_status == "refined").sum() >= 8
    moved = frames.refined_lateral_offset_m - frames.lateral_offset_m
    assert moved.mean() == pytest.approx(0.06, abs=0.03)
    turned = frames.refined_heading_error_deg - frames.heading_error_deg
    assert turned.mean() < 0  # the image turns it back
    kept = frames.refine_status != "refined"
    for name in ("roll_deg", "pitch_deg"):  # smoothed along the drive, never off by much
        change = frames[f"refined_{name}"] - frames[name]
        assert (change[kept] == 0).all()
        assert change.abs().max() < 0.5
    refined = score(ds, rec.truth).mean_iou
    assert refined > offset + 0.03
    assert Dataset(ds).manifest()["stages"]["project"]["params"]["refine"]["cue"] == "learned"
    # Views follow the refined attitude as the masks do: a refined dataset's views equal
    # those of a twin whose recorded attitude is the refined one.
    twin = tmp_path / "twin"
    shutil.copytree(ds, twin)
    d = frames.to_dict("list")
    tilt = [0.8 if status == "refined" else 0.0 for status in d["refine_status"]]
    schema = Dataset(ds).read(FRAMES).schema
    for folder, recorded, refined in ((ds, 0.0, 1.0), (twin, 1.0, None)):
        e = dict(d)
        for name in ("roll_deg", "pitch_deg"):
            moved = [v + t for v, t in zip(d[f"refined_{name}"], tilt, strict=True)]
            e[name] = [v + recorded * (m - v) for v, m in zip(d[name], moved, strict=True)]
            e[f"refined_{name}"] = [None if refined is None else m for m in moved]
        Dataset(folder).write(FRAMES, pa.Table.from_pydict(e, schema=schema))
        views = invoke("views", folder, "--size", "64x48", "--yaw", "0", "-j", "1", "-q")
        assert views.exit_code == 0, views.output
    masks = sorted((ds / "views" / "masks").rglob("*.png"))
    assert masks
    differ = [
        m.name for m in masks if not np.array_equal(read_png(m), read_png(twin / m.relative_to(ds)))
    ]
    assert differ == []


def test_refined_poses_move_the_base_by_the_refinement():
    import pyarrow as pa

    from autolabel.stages.refine_poses import refined_poses

    table = pa.table(
        {
            "lateral_offset_m": [0.1, 0.2, None],
            "refined_lateral_offset_m": [0.15, 0.2, None],
            "heading_error_deg": [1.0, -2.0, None],
            "refined_heading_error_deg": [0.0, -1.0, None],
        }
    )
    yaw = np.radians([90.0, 0.0, 30.0])
    x, y, out_yaw = refined_poses(table, np.zeros(3), np.zeros(3), yaw)
    np.testing.assert_allclose(x, [-0.05, 0.0, 0.0], atol=1e-12)  # left of a north-facing base
    np.testing.assert_allclose(y, [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.degrees(out_yaw), [89.0, 1.0, 30.0])


def test_project_refine_reuses_each_frames_cached_search(synthetic, tmp_path):
    _, src, _ = synthetic
    ds = tmp_path / "ds"
    shutil.copytree(src, ds)
    args = ["project", ds, "-q", "-j", "1", "--overwrite", "--refine", "--refine-window", "0"]
    assert invoke(*args).exit_code == 0
    first = Dataset(ds).read(FRAMES).to_pandas()
    cached = sorted((ds / "cache" / "refine").rglob("*.json"))
    assert len(cached) == len(first)
    # A cached search is what a re-run uses: doctor one, change only the masks' settings.
    entry = json.loads(cached[3].read_text())
    entry["fit"].update(lateral=0.0123, heading=0.0, status="refined")
    cached[3].write_text(json.dumps(entry))
    stale = json.loads(cached[5].read_text())
    stale["key"] = "0" * 64  # a stale key is searched again
    stale["fit"].update(lateral=0.05)
    cached[5].write_text(json.dumps(stale))
    assert invoke(*args, "--ignore-band", "0.05").exit_code == 0
    again = Dataset(ds).read(FRAMES).to_pandas()
    moved = lambda f: (f.refined_lateral_offset_m - f.lateral_offset_m).to_numpy()  # noqa: E731
    changed = np.flatnonzero(~np.isclose(moved(first), moved(again), atol=1e-9))
    frame = cached[3].stem
    assert list(again.frame_id.iloc[changed]) == [frame]
    assert 0.001 < moved(again)[changed[0]] <= 0.0123 + 1e-9  # fused with the fix, not searched
    assert json.loads(cached[5].read_text())["key"] != "0" * 64


def test_the_jackknife_leaves_out_consecutive_stretches():
    assert _left_out(16) == [[i for i in range(16) if i // 2 != g] for g in range(8)]
    kept = _left_out(10)  # 8 stretches of 10 frames in drive order
    left = [sorted(set(range(10)) - set(k)) for k in kept]
    assert left == [[0, 1], [2], [3], [4], [5, 6], [7], [8], [9]]
    assert all(b == list(range(b[0], b[-1] + 1)) for b in left)  # each a stretch
    assert sorted(i for b in left for i in b) == list(range(10))
    assert _left_out(3) == [[1, 2], [0, 2], [0, 1]]  # fewer frames than stretches: one each


def test_a_correction_adds_to_each_mount_parameter():
    xyz, rpy = [0.3, 0.04, 1.0], [0.01, 0.4, -0.02]
    delta = [0.002, -0.003, 0.004, 0.05, -0.01]
    got = corrected_mount(xyz, rpy, delta)
    want = Rigid.from_xyz_rpy([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]) @ camera_mount(
        [0.3, 0.03, 1.05], [0.012, 0.397, -0.016]
    )
    np.testing.assert_allclose(got.matrix(), want.matrix(), atol=1e-15)


def test_the_true_mount_is_no_significant_change(synthetic, tmp_path):
    import shutil

    _, src, _ = synthetic
    ds = tmp_path / "ds"
    shutil.copytree(src, ds)
    result = invoke("calibrate", ds, "--seed", "3")
    assert result.exit_code == 0, result.output
    record = json.loads((ds / "calibration.json").read_text())
    assert record["significant"] == []
    assert "no significant change: keep your mount" in result.output
    assert "[camera]" not in result.output
    assert not (ds / "calibration.toml").exists()


def test_significant_is_a_correction_beyond_two_sigma():
    from autolabel.stages.calibrate import significant

    u = {"roll_deg": 0.1, "pitch_deg": 0.1, "yaw_deg": 0.1, "z_m": 0.005, "y_m": 0.002}
    small = {"roll_deg": -0.19, "pitch_deg": 0.05, "yaw_deg": 0.0, "z_m": 0.009, "y_m": 0.05}
    record = {"delta": small, "uncertainty": u, "lateral_fitted": False}
    assert significant(record) == []  # y is not fitted: its value does not count
    assert significant({**record, "lateral_fitted": True}) == ["y_m"]
    assert significant({**record, "delta": {**small, "pitch_deg": -0.21}}) == ["pitch_deg"]


class _Bowl:
    """An agreement falling off quadratically from 0, by `drop` at +-PROBE, but in `flat`."""

    balance = None  # the agreement's climb (no balances)

    def __init__(self, flat=None, drop=0.01):
        self.flat, self.drop = flat, drop

    def scores(self, xs, used):
        import numpy as np

        from autolabel.refine.calibrate import PROBE

        w = self.drop / np.asarray(PROBE) ** 2
        if self.flat is not None:
            w[self.flat] = 0.0
        return [0.9 - float(np.sum(w * np.asarray(x) ** 2)) for x in xs]


class _Tilts:
    """Balances of 3 groups linear in the correction, `rate` per PROBE, but none in `flat`."""

    balance = ()  # the balances' rounds

    def __init__(self, flat=None, rate=0.05):
        self.flat, self.rate = flat, rate

    def balance_sums(self, xs, used):
        import numpy as np

        from autolabel.refine.calibrate import PROBE

        slope = self.rate / np.asarray(PROBE) * np.array([[1.0], [-0.5], [2.0]])  # (G, 5)
        if self.flat is not None:
            slope[:, self.flat] = 0.0
        total = np.full((1, len(xs), 3), 40.0)
        signed = total * np.stack([slope @ np.asarray(x) for x in xs])[None]
        return signed, total, None, None


def test_a_flat_optimum_of_the_balances_is_refused_naming_the_parameter():
    import numpy as np

    from autolabel.errors import RefineError
    from autolabel.refine.calibrate import MIN_BALANCE, PARAMS, _check_flat

    free = [True] * 5
    _check_flat(_Tilts(), np.zeros(5), [0], free)  # every parameter moves the balances
    with pytest.raises(RefineError, match=rf"balances change by only 0.0000 with {PARAMS[0]}"):
        _check_flat(_Tilts(flat=0), np.zeros(5), [0], free)
    _check_flat(_Tilts(flat=0), np.zeros(5), [0], [False, True, True, True, True])
    # The rms change over the groups (weights equal): rate * rms(1, 0.5, 2) at +-PROBE.
    rms = float(np.sqrt(np.mean(np.square([1.0, 0.5, 2.0]))))
    _check_flat(_Tilts(rate=1.1 * MIN_BALANCE / rms), np.zeros(5), [0], free)
    with pytest.raises(RefineError, match="flat optimum"):
        _check_flat(_Tilts(rate=0.9 * MIN_BALANCE / rms), np.zeros(5), [0], free)


def test_a_flat_optimum_is_refused_naming_the_parameter():
    import numpy as np

    from autolabel.errors import RefineError
    from autolabel.refine.calibrate import MIN_DROP, PARAMS, _check_flat

    free = [True] * 5
    _check_flat(_Bowl(), np.zeros(5), [0], free)  # a clear optimum in every parameter passes
    with pytest.raises(RefineError, match=rf"flat optimum: .* with {PARAMS[1]} \+-1 deg"):
        _check_flat(_Bowl(flat=1), np.zeros(5), [0], free)
    with pytest.raises(RefineError, match=rf"with {PARAMS[4]} \+-5 cm"):
        _check_flat(_Bowl(flat=4), np.zeros(5), [0], free)
    # A parameter held fixed is not probed; the drop must reach MIN_DROP at +-PROBE.
    _check_flat(_Bowl(flat=4), np.zeros(5), [0], [True, True, True, True, False])
    _check_flat(_Bowl(drop=1.1 * MIN_DROP), np.zeros(5), [0], free)
    with pytest.raises(RefineError, match="flat optimum"):
        _check_flat(_Bowl(drop=0.9 * MIN_DROP), np.zeros(5), [0], free)
