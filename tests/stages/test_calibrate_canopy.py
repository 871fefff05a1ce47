"""calibrate --canopy on small rendered drives of known canopy height and crop width."""

import json
import math
import shutil

import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import Dataset
from autolabel.errors import RefineError
from autolabel.rig import parse_field
from autolabel.stages.calibrate import calibrate_dataset
from autolabel.stages.calibrate_canopy import significant
from autolabel.synth.record import SynthConfig, write_synthetic
from autolabel.synth.scene import FieldScene
from autolabel.synth.world import World

WIDTH = 0.6125


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def drive(tmp, world):
    """A noise-free 12-frame drive at 320x240 px, extracted, mapped and projected."""
    config = SynthConfig(
        frames=12,
        fps=1.0,  # frames 0.5 m apart see different plants
        width=320,
        height=240,
        position_noise=0.0,
        heading_noise=0.0,
        survey_noise=0.0,
        camera_xyz=(0.3, 0.0, 1.0),
        camera_rpy=(0.0, math.radians(22.5), 0.0),
        scene=FieldScene(rows=3, crop_width=WIDTH, world=world),
    )
    rec = write_synthetic(tmp / "synthetic", config)
    (tmp / "options.toml").write_text('[pipeline]\nstages = ["extract", "fieldmap", "project"]\n')
    ds = tmp / "dataset"
    options = ["--options", tmp / "options.toml", "-q", "-j", "1"]
    result = invoke("run", rec.rig, rec.recording, "-o", ds, *options)
    assert result.exit_code == 0, result.output
    return ds


@pytest.fixture(scope="module")
def standing(tmp_path_factory):
    """Rows of straight-edged 0.3 m mounds on flat ground: the canopy model's own world."""
    return drive(tmp_path_factory.mktemp("canopy"), World(canopy_height_m=0.3))


@pytest.fixture(scope="module")
def flat(tmp_path_factory):
    """Flat strips of plants that cover them (the ideal scene's plants are clumps on soil, a
    narrower crop than its strips; 5 mm wheel tracks make it paint the rows as outlines)."""
    return drive(tmp_path_factory.mktemp("flat"), World(rut_depth_m=0.005))


def copy(src, tmp_path):
    dst = tmp_path / "ds"
    shutil.copytree(src, dst)
    return dst


@pytest.fixture(scope="module")
def measured(standing, tmp_path_factory):
    """calibrate --canopy at the measured (true) mount on the standing drive: output, record."""
    ds = copy(standing, tmp_path_factory.mktemp("measured"))
    result = invoke("calibrate", ds, "--canopy", "--canopy-mount", "measured", "--seed", "1")
    assert result.exit_code == 0, result.output
    return result.output, json.loads((ds / "calibration.json").read_text())


def test_calibrate_canopy_recovers_a_mounds_height_and_width(measured):
    output, record = measured
    assert "calibrate: canopy (mound, " in output
    assert "the camera height, held, known to +-1.0 cm" in output
    h, sh = record["canopy_height_m"], record["canopy_height_uncertainty_m"]
    w, sw = record["crop_width_m"], record["crop_width_uncertainty_m"]
    assert abs(h - 0.3) < max(0.03, 3 * sh)
    assert abs(w - WIDTH) < max(0.02, 3 * sw)
    assert 0.01 <= sh < 0.05
    assert 0.01 <= sw < 0.05
    # The held camera height's part (1 cm std by default) in quadrature with the fit's.
    assert record["camera_height_sd_m"] == 0.01
    fit, per = record["canopy_height_uncertainty_fit_m"], record["canopy_height_per_camera_height"]
    assert sh == pytest.approx(math.hypot(fit, 0.01 * per), abs=2e-4)
    assert sh > fit
    assert record["canopy_significant"] == ["canopy_height_m"]
    assert record["canopy_mount"] == "measured"
    assert record["canopy_score_after"] > record["canopy_score_flat"]
    rows = record["canopy_rows"]
    assert len(rows["row"]) >= 2
    for key in ("canopy_height_m", "canopy_height_uncertainty_m", "crop_width_m", "frames"):
        assert len(rows[key]) == len(rows["row"])
    for rh, rw in zip(rows["canopy_height_m"], rows["crop_width_m"], strict=True):
        assert abs(rh - 0.3) < 0.06
        assert abs(rw - WIDTH) < 0.04
    # The labeller's box stands lower than the mound it stands for: a box's edges are full height.
    box = record["labeller"]
    assert box["shape"] == "box"
    assert 0.03 < box["canopy_height_m"] < h


def test_calibrate_canopy_finds_flat_strips_flat(flat, tmp_path):
    ds = copy(flat, tmp_path)
    result = invoke("calibrate", ds, "--canopy")
    assert result.exit_code == 0, result.output
    assert "no significant canopy or crop-width change" in result.output
    record = json.loads((ds / "calibration.json").read_text())
    box = record["labeller"]
    assert box["significant"] == []
    assert box["canopy_height_m"] < 0.02
    assert abs(box["crop_width_m"] - WIDTH) < 0.02
    # A low mound moves the rows' outlines only at second order: on this drive the mound
    # comes out 5 cm over flat strips (docs/refine.md); its width is right.
    assert record["canopy_height_m"] < 0.07
    assert abs(record["crop_width_m"] - WIDTH) < 0.02
    assert record["canopy_mount"] == "calibrated"


def test_apply_records_the_canopy_and_marks_labels_stale(standing, tmp_path):
    ds = copy(standing, tmp_path)
    record = calibrate_dataset(ds, canopy=True, canopy_mount="measured", apply=True)
    assert "canopy_height_m" in record["canopy_applied"]
    manifest = Dataset(ds).manifest()
    field = manifest["rig"]["field"]
    assert field["canopy_height_m"] == record["labeller"]["canopy_height_m"] > 0
    assert manifest["canopy_calibration"]["shape"] == "box"
    # The dataset's copy of the rig stays a rig (a raw survey's map is built from it).
    assert parse_field(manifest["rig"], "the copy").canopy_height == field["canopy_height_m"]
    assert manifest["stages"]["project"]["complete"] is False
    stale = manifest["stages"]["project"]["stale"]
    assert stale in ("canopy calibrated", "camera mount calibrated")
    assert manifest["stages"]["calibrate"]["complete"] is True
    # A re-run of project refuses until --overwrite, then labels with the canopy.
    result = invoke("project", ds, "-q", "-j", "1")
    assert result.exit_code != 0
    result = invoke("project", ds, "-q", "-j", "1", "--overwrite")
    assert result.exit_code == 0, result.output
    params = Dataset(ds).stage_params("project")
    assert params["canopy_height_m"] == pytest.approx(field["canopy_height_m"])


def test_a_row_of_its_own_height_is_applied_per_row(tmp_path):
    # Box rows 0.15 m tall but one beside the robot, 0.35 m: its own height goes to the rig's
    # [field] canopy_heights, and project labels with it.
    world = World(canopy_height_m=0.15, canopy_shape="box", row_heights_m=((1, 0.35),))
    ds = drive(tmp_path, world)
    record = calibrate_dataset(ds, canopy=True, canopy_mount="measured", apply=True)
    rows = record["labeller"]["rows"]
    assert len(rows["own_height"]) == 1, rows
    tall = rows["own_height"][0]
    h = dict(zip(rows["row"], rows["canopy_height_m"], strict=True))
    assert abs(h[tall] - 0.35) < 0.05
    assert all(abs(v - 0.15) < 0.05 for r, v in h.items() if r != tall)
    assert "canopy_heights" in record["canopy_applied"]
    field = Dataset(ds).manifest()["rig"]["field"]
    assert field["canopy_heights"] == {str(tall): h[tall]}
    assert parse_field(Dataset(ds).manifest()["rig"], "the copy").canopy_heights == (
        (tall, h[tall]),
    )
    result = invoke("project", ds, "-q", "-j", "1", "--overwrite")
    assert result.exit_code == 0, result.output
    assert Dataset(ds).stage_params("project")["canopy_heights_m"] == {str(tall): h[tall]}


def test_apply_without_a_significant_canopy_leaves_the_rig(flat, tmp_path):
    ds = copy(flat, tmp_path)
    before = Dataset(ds).manifest()["rig"]["field"]
    record = calibrate_dataset(ds, canopy=True, apply=True)
    assert record["canopy_applied"] == []
    assert Dataset(ds).manifest()["rig"]["field"] == before


def raise_camera(ds, dz):
    """Make the dataset's recorded camera `dz` m higher than the drive was rendered at."""
    camera = dict(Dataset(ds).manifest()["camera"])
    x, y, z = camera["xyz"]
    camera["xyz"] = [x, y, z + dz]
    Dataset(ds).update_manifest(camera=camera)


def test_the_sensitivity_to_the_camera_height_is_a_refits(standing, measured, tmp_path):
    # The whole fit again (grid, climbs, evidence) with the camera held 2 cm higher and 2 cm
    # lower: the change of its estimates per metre against the sensitivity the one fit
    # measured on its last design (on this drive 21-27 % apart: the refit's climbs move the
    # evidence and the design with it; a factor 2 or a sign would be far outside).
    _, record = measured
    refits = []
    for i, dz in enumerate((0.02, -0.02)):
        ds = copy(standing, tmp_path / str(i))
        raise_camera(ds, dz)
        refits.append(calibrate_dataset(ds, canopy=True, canopy_mount="measured", seed=1))
    up, down = refits
    for fit in (lambda r: r, lambda r: r["labeller"]):
        dh = (fit(up)["canopy_height_m"] - fit(down)["canopy_height_m"]) / 0.04
        assert dh > 1.0  # a camera held higher sees a taller canopy
        assert fit(record)["canopy_height_per_camera_height"] == pytest.approx(dh, rel=0.35)
    box = lambda r: r["labeller"]  # noqa: E731
    dw = (box(up)["crop_width_m"] - box(down)["crop_width_m"]) / 0.04
    assert dw < -0.5  # and a narrower box
    assert box(record)["crop_width_per_camera_height"] == pytest.approx(dw, rel=0.35)


def test_a_bad_camera_height_std_is_refused(standing):
    result = invoke("calibrate", standing, "--canopy", "--camera-height-sd", "-0.01")
    assert result.exit_code != 0
    assert "--camera-height-sd" in result.output
    with pytest.raises(RefineError, match="camera height std nan m"):
        calibrate_dataset(standing, canopy=True, camera_height_sd=float("nan"))


def test_too_few_frames_is_a_one_line_error(standing, tmp_path):
    ds = copy(standing, tmp_path)
    result = invoke("calibrate", ds, "--canopy", "--frames", "3")
    assert result.exit_code != 0
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if "error" in line]
    assert len(errors) == 1
    assert "only 3 of 3 frames" in errors[0]


def test_an_unknown_canopy_mount_is_refused(standing):
    with pytest.raises(RefineError, match="unknown canopy mount 'true'"):
        calibrate_dataset(standing, canopy=True, canopy_mount="true")


def test_significance_is_two_sigma_from_flat_and_from_the_maps_width():
    est = {
        "canopy_height_m": 0.05,
        "canopy_height_uncertainty_m": 0.02,
        "crop_width_m": 0.65,
        "crop_width_uncertainty_m": 0.02,
    }
    assert significant(est, 0.6125) == ["canopy_height_m"]
    assert significant({**est, "crop_width_m": 0.70}, 0.6125) == ["canopy_height_m", "crop_width_m"]
    assert significant({**est, "canopy_height_m": 0.03}, 0.6125) == []


def off_mount(ds, droll_deg, dpitch_deg):
    """Make the dataset's recorded mount's angles wrong (the drive was rendered at 0, 22.5 deg)."""
    camera = dict(Dataset(ds).manifest()["camera"])
    r, p, y = camera["rpy_deg"]
    camera["rpy_deg"] = [r + droll_deg, p + dpitch_deg, y]
    Dataset(ds).update_manifest(camera=camera)


def test_the_mount_fitted_with_the_canopy_recovers_height_width_and_angles(standing, tmp_path):
    # The mount's angles start off; its height is the true one (over a standing canopy it is
    # held: the outlines cannot tell it from the canopy's). The angles come back, and the
    # canopy with them, from the joint rounds.
    ds = copy(standing, tmp_path)
    off_mount(ds, -0.8, 1.2)
    record = calibrate_dataset(ds, canopy=True, seed=1)
    assert record["canopy_mount"] == "calibrated"
    assert record["canopy_mount_height"] == "measured"
    assert record["delta"]["z_m"] == 0.0
    assert abs(record["delta"]["roll_deg"] - 0.8) < 0.4
    assert abs(record["delta"]["pitch_deg"] + 1.2) < 0.4
    assert abs(record["canopy_height_m"] - 0.3) < 0.03
    assert abs(record["crop_width_m"] - WIDTH) < 0.02
    assert record["canopy_significant"] == ["canopy_height_m"]
    rounds = record["canopy_rounds"]
    assert 1 <= len(rounds) <= 3
    assert rounds[0]["delta"] == record["delta_flat"]
    assert set(rounds[0]["row_crop_width_m"]) <= {str(r) for r in record["canopy_rows"]["row"]}


def test_the_mount_fitted_with_a_flat_canopy_stays_the_flat_strips_one(flat, tmp_path):
    ds = copy(flat, tmp_path)
    record = calibrate_dataset(ds, canopy=True)
    # The box (what --apply records) finds no canopy; the mound comes out low (a low mound
    # moves the outlines only at second order: see the flat-strips test above).
    assert record["labeller"]["significant"] == []
    assert record["canopy_height_m"] < 0.07
    assert record["canopy_converged"]
    for name in ("z_m", "pitch_deg", "roll_deg"):
        assert abs(record["delta"][name] - record["delta_flat"][name]) < 2 * max(
            record["uncertainty"][name], 0.002
        )


def test_the_plain_mount_search_is_untouched_by_the_canopy_option(flat, tmp_path):
    # Without --canopy, or with the canopy at the measured mount, the mount is the flat strips'.
    ds = copy(flat, tmp_path)
    plain = calibrate_dataset(ds)
    measured = calibrate_dataset(ds, canopy=True, canopy_mount="measured")
    assert plain["delta"] == measured["delta"]
    assert "delta_flat" not in plain
    assert "canopy_rounds" not in measured
