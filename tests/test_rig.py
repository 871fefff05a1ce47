import math
import re
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from autolabel.camera import OcamCamera, load_camera, write_ocam_calib
from autolabel.errors import RigError
from autolabel.rig import load_rig, parse_rig

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rig.toml"


@pytest.fixture
def calib(tmp_path):
    cam = OcamCamera.fit_equidistant(640, 480, 190.0)
    write_ocam_calib(cam, tmp_path / "calib_results.txt")
    return cam


def test_example_rig_loads(tmp_path, calib):
    shutil.copy(EXAMPLE, tmp_path / "rig.toml")
    rig = load_rig(tmp_path / "rig.toml")
    assert rig.path == (tmp_path / "rig.toml").resolve()
    assert rig.camera.intrinsics == (tmp_path / "calib_results.txt").resolve()
    assert load_camera(rig.camera.intrinsics) == calib
    assert rig.camera.image_topic == "/camera/image_raw/compressed"
    assert rig.camera.info_topic is None
    assert rig.camera.xyz == (0.30, 0.0, 1.00)
    assert rig.camera.rpy == pytest.approx((0.0, math.radians(22.5), 0.0))
    # pitched 22.5 deg down: the optical axis points forward and down in the base frame
    t = rig.camera.T_base_camera
    p = math.radians(22.5)
    np.testing.assert_allclose(t.rotate([0, 0, 1.0]), [math.cos(p), 0, -math.sin(p)], atol=1e-15)
    np.testing.assert_allclose(t.rotate([1.0, 0, 0]), [0, -1, 0], atol=1e-15)  # x right
    np.testing.assert_allclose(t.translation, [0.30, 0.0, 1.00])
    assert rig.gnss.fix_topic == "/gnss/fix"
    assert rig.gnss.heading_topic == "/gnss/heading"
    assert rig.gnss.antenna_xyz == (0.0, 0.0, 1.20)
    assert rig.gnss.baseline_yaw == pytest.approx(math.pi / 2)
    assert rig.gnss.heading_offset == 0.0
    assert (rig.field.lane_spacing, rig.field.crop_width) == (1.25, 0.6125)
    assert (rig.field.rows_each_side, rig.field.extent) == (1, 5.0)
    assert rig.raw["camera"]["intrinsics"] == "calib_results.txt"


def write_rig(tmp_path, text, name="rig.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_minimal_rig_defaults_and_camera_info(tmp_path):
    rig = load_rig(write_rig(tmp_path, '[camera]\nintrinsics = "camera_info"\n'))
    assert rig.camera.intrinsics is None
    assert rig.camera.xyz == (0.0, 0.0, 1.0)
    assert rig.gnss.secondary_antenna_xyz is None
    assert rig.gnss.baseline_yaw == 0.0
    assert rig.field.crop_width == pytest.approx(1.25 * 0.49)
    assert rig.pipeline == {}


def test_paths_resolve_against_the_rig_file(tmp_path, calib):
    (tmp_path / "robots" / "cal").mkdir(parents=True)
    shutil.move(tmp_path / "calib_results.txt", tmp_path / "robots" / "cal" / "fisheye.txt")
    path = write_rig(tmp_path / "robots", '[camera]\nintrinsics = "cal/fisheye.txt"\n')
    assert load_rig(path).camera.intrinsics == tmp_path / "robots" / "cal" / "fisheye.txt"
    absolute = tmp_path / "robots" / "cal" / "fisheye.txt"
    path = write_rig(tmp_path, f'[camera]\nintrinsics = "{absolute}"\n', "abs.toml")
    assert load_rig(path).camera.intrinsics == absolute


def test_pipeline_table_is_kept(tmp_path):
    text = '[camera]\nintrinsics = "camera_info"\n[pipeline.views]\nfov_deg = 90\n'
    assert load_rig(write_rig(tmp_path, text)).pipeline == {"views": {"fov_deg": 90}}


CAM = '[camera]\nintrinsics = "camera_info"\n'
BAD_RIGS = [
    ('[camera]\nxyz = [0, 0, 1]\n',
     "[camera].intrinsics: missing: give a calibration file (relative to the rig) or "
     "'camera_info'"),
    ('[camera]\nintrinsics = "nope.txt"\n', "[camera].intrinsics: file not found: "),
    ("[camera]\nintrinsics = 3\n",
     "[camera].intrinsics: expected a calibration file (relative to the rig) or "
     "'camera_info', got 3"),
    (CAM + "topic = 5\n",
     '[camera].topic: expected a topic name such as "/camera/image_raw/compressed", got 5'),
    (CAM + "xyz = [0, 1]\n", "[camera].xyz: expected [x, y, z] in metres in the base frame "
     "(x forward, y left, z up), got [0, 1]"),
    (CAM + 'rpy_deg = [0, "a", 0]\n', "[camera].rpy_deg: expected [roll, pitch, yaw] in degrees"),
    (CAM + "xyz = [0, 0, nan]\n",
     "[camera].xyz: expected [x, y, z] in metres"),
    (CAM + "rpy_deg = [0, inf, 0]\n", "[camera].rpy_deg: expected [roll, pitch, yaw] in degrees"),
    (CAM + "xyz = [0, 0, -0.5]\n",
     "[camera].xyz: the camera must be above the ground (z > 0), got -0.5"),
    (CAM + "pitch = 3\n",
     "[camera].pitch: unknown key; did you mean rpy_deg?"),
    ("camera = 3\n", "[camera] must be a table"),
    (CAM + "[gnss]\nantenna_xyz = [0, 0, 1]\nsecondary_antenna_xyz = [0, 0, 1.5]\n",
     "[gnss].secondary_antenna_xyz: must differ from antenna_xyz in x or y"),
    (CAM + '[gnss]\nheading_offset_deg = "x"\n',
     "[gnss].heading_offset_deg: expected a number of degrees, got 'x'"),
    (CAM + "[gnss]\nheading_offset_deg = nan\n",
     "[gnss].heading_offset_deg: expected a number of degrees, got nan"),
    (CAM + "[gnss]\nfix = 1\n", "[gnss].fix: unknown key"),
    (CAM + "[field]\nlane_spacing_m = 0\n",
     "[field].lane_spacing_m: must be > 0 (metres from one row's centre to the next, "
     "e.g. 1.25), got 0"),
    (CAM + "[field]\nrows_each_side = -1\n",
     "[field].rows_each_side: expected a whole number >= 0, got -1"),
    (CAM + "[field]\nrows_each_side = true\n",
     "[field].rows_each_side: expected a whole number >= 0, got True"),
    (CAM + "[field]\ncrop_width_m = 2.0\n",
     "[field].crop_width_m: must be less than lane_spacing_m (1.25), got 2.0"),
    (CAM + "[field]\nextent_m = -5\n",
     "[field].extent_m: must be > 0 (metres ahead, e.g. 5), got -5"),
    (CAM + "max_incidence_deg = 180\n",
     "[camera].max_incidence_deg: must be between 0 and 180 degrees, got 180.0"),
    (CAM + "pipeline = 1\n", "[camera].pipeline: unknown key"),
    ('pipeline = 1\n[camera]\nintrinsics = "camera_info"\n', "[pipeline] must be a table"),
    (CAM + "[cameras]\n", "[cameras]: unknown table; did you mean [camera]?"),
    (CAM + "[robot]\n",
     "[robot]: unknown table; expected one of ['attitude', 'camera', 'checks', 'field', "
     "'gnss', 'pipeline']"),
    (CAM + "[gnss]\nantena_xyz = [0, 0, 1]\n",
     "[gnss].antena_xyz: unknown key; did you mean antenna_xyz?"),
    (CAM + "[gnss]\nantenna = [0, 0, 1]\n",
     "[gnss].antenna: unknown key; did you mean antenna_xyz?"),
    (CAM + "[field]\nspacing = 1\n",
     "[field].spacing: unknown key; known keys: canopy_height_m, canopy_heights, crop_width_m, "
     "extent_m, "
     "lane_spacing_m, rows_each_side"),
]  # fmt: skip


def test_no_error_points_at_examples():
    """A pip install has no examples/ folder: errors say what to write instead."""
    source = (Path(__file__).resolve().parents[1] / "autolabel" / "rig.py").read_text()
    assert "see examples/rig.toml" not in source
    for text, _ in BAD_RIGS:
        with pytest.raises(RigError) as err:
            parse_rig(tomllib.loads(text), "robot.toml", Path.cwd())
        assert "examples/" not in str(err.value)


def test_track_only_needs_no_camera(tmp_path):
    path = write_rig(tmp_path, '[gnss]\nfix_topic = "/fix"\n', "track.toml")
    with pytest.raises(RigError, match=r"\[camera\].intrinsics: missing"):
        load_rig(path)
    rig = load_rig(path, camera=False)
    assert rig.gnss.fix_topic == "/fix"
    assert rig.camera.intrinsics is None


@pytest.mark.parametrize(("text", "message"), BAD_RIGS)
def test_errors_name_file_and_key(tmp_path, text, message):
    path = write_rig(tmp_path, text, "robot.toml")
    with pytest.raises(RigError, match="^" + re.escape(f"robot.toml: {message}")):
        load_rig(path)


def test_file_errors(tmp_path):
    with pytest.raises(RigError, match=r"missing.toml: rig file not found"):
        load_rig(tmp_path / "missing.toml")
    path = write_rig(tmp_path, "[camera\nintrinsics = 1\n", "broken.toml")
    with pytest.raises(RigError, match=r"broken.toml: not valid TOML: "):
        load_rig(path)


def test_parse_rig_names_its_source(tmp_path):
    with pytest.raises(RigError, match=r"^inline: \[camera\].intrinsics: missing"):
        parse_rig({"camera": {}}, where="inline", base=tmp_path)


def test_max_incidence_is_radians(tmp_path):
    rig = load_rig(write_rig(tmp_path, CAM + "max_incidence_deg = 95\n", "robot.toml"))
    assert rig.camera.max_incidence == pytest.approx(math.radians(95.0))
    assert load_rig(write_rig(tmp_path, CAM, "plain.toml")).camera.max_incidence is None
