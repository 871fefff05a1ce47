import dataclasses
import math
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from autolabel.camera import (
    OcamCamera,
    PinholeCamera,
    camera_from_camera_info,
    describe,
    load_camera,
    pixel_grid,
    write_camera_info_yaml,
    write_ocam_calib,
)
from autolabel.errors import CameraError

KODAK = "ocam/kodak_pixpro_sp360_calib_results.txt"
REALSENSE = "sintef/realsense_model.xml"
CALIB = """#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB).

5 -2.5e+02 0.000000e+00 1.5e-03 -1.0e-06 2.0e-09

#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB).

3 400.0 250.0 10.0

#center: "row" and "column", starting from 0 (C convention)

240.25 320.75

#affine parameters "c", "d", "e"

1.001 -0.0005 0.0002

#image size: "height" and "width"

480 640
"""


def angle_between(a, b):
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_calib_results_fields_and_pixel_centres(tmp_path):
    cam = load_camera(write(tmp_path, "calib_results.txt", CALIB))
    assert isinstance(cam, OcamCamera)
    assert cam.pol == (-250.0, 0.0, 1.5e-3, -1e-6, 2e-9)
    assert cam.invpol == (400.0, 250.0, 10.0)
    assert (cam.xc, cam.yc, cam.c, cam.d, cam.e) == (240.25, 320.75, 1.001, -0.0005, 0.0002)
    assert (cam.width, cam.height) == (640, 480)
    # 0-based (row, column) with integers at pixel centres: the axis is pixel (u, v) = (yc, xc).
    np.testing.assert_allclose(cam.ray_to_pixel(np.array([[0, 0, 1.0]])), [[320.75, 240.25]])


def test_calib_results_without_invpol(tmp_path):
    lines = [ln for ln in CALIB.splitlines() if not ln.startswith("3 ")]
    cam = load_camera(write(tmp_path, "calib_results.txt", "\n".join(lines)))
    assert cam.invpol is None
    ref = load_camera(write(tmp_path, "full.txt", CALIB))
    rays = np.random.default_rng(0).normal(size=(100, 3))
    np.testing.assert_array_equal(cam.ray_to_pixel(rays), ref.ray_to_pixel(rays))


def test_write_ocam_calib_round_trips_bit_for_bit(tmp_path):
    cam = OcamCamera.fit_equidistant(640, 480, 190.0)
    cam = dataclasses.replace(cam, xc=239.123456789012345, c=1.0 + 1e-13)
    write_ocam_calib(cam, tmp_path / "out" / "calib_results.txt")
    back = load_camera(tmp_path / "out" / "calib_results.txt")
    assert back == cam  # the 95 deg image circle travels in a trailing comment
    text = (tmp_path / "out" / "calib_results.txt").read_text()
    assert text.rstrip().endswith("rad (95 deg from the optical axis)")
    untagged = write(tmp_path, "untagged.txt", text[: text.index("#autolabel")])
    derived = load_camera(untagged)  # without it, the valid region reaches the image corners
    assert derived.max_incidence == derived.incidence_limit > cam.max_incidence
    # without invpol one is fitted, and the file stays readable by the toolbox's layout
    no_inv = dataclasses.replace(cam, invpol=None)
    write_ocam_calib(no_inv, tmp_path / "b.txt")
    assert load_camera(tmp_path / "b.txt").invpol


def test_kodak_loads_and_rewrites(shared_data, tmp_path):
    cam = load_camera(shared_data / KODAK)
    assert cam.pol[0] == -2.716972e02
    assert len(cam.invpol) == 13
    assert (cam.xc, cam.yc, cam.height, cam.width) == (728.648728, 729.090632, 1440, 1440)
    np.testing.assert_allclose(
        cam.ray_to_pixel(np.array([[0, 0, 1.0]])), [[729.090632, 728.648728]], atol=1e-12
    )
    write_ocam_calib(cam, tmp_path / "k.txt")
    assert load_camera(tmp_path / "k.txt") == cam
    info = describe(cam)
    assert info["type"] == "OcamCalib fisheye"
    assert info["fov_horizontal_deg"] > 180  # this lens sees beyond a hemisphere


def original_autolabel_pixel_to_vector(ss, xc, yc, c, d, e, uv):
    """The original code's formula (camera_models.py), vectorised, without its int truncation."""
    inv_m = np.linalg.inv(np.array([[c, d], [e, 1.0]]))
    dx, dy = uv[:, 1] - xc, uv[:, 0] - yc
    px = inv_m[0, 0] * dx + inv_m[0, 1] * dy
    py = inv_m[1, 0] * dx + inv_m[1, 1] * dy
    r = np.sqrt(px * px + py * py)
    z = -sum(a * r**i for i, a in enumerate(ss))
    return np.stack([py, px, z], axis=1)


def write_cam_model_xml(path, entries):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("cam_model", cv2.FileNode_MAP)
    for key, value in entries.items():
        fs.write(key, value)
    fs.endWriteStruct()
    fs.release()
    return path


OCAM_XML = {
    "elementType": "CameraModel",
    "className": "OcamCalibCameraModel",
    "ss0": -180.5,
    "ss1": 0.0,
    "ss2": 2.1e-3,
    "ss3": -1.5e-6,
    "ss4": 3.0e-9,
    "c": 0.9995,
    "d": 0.0004,
    "e": -0.0003,
    "xc": 243.2,
    "yc": 318.9,
    "width": 640,
    "height": 480,
    "imageCircleFOV": math.radians(180),
}


def test_autolabel_ocam_xml_written_by_opencv(tmp_path):
    path = write_cam_model_xml(tmp_path / "fisheye.xml", OCAM_XML)
    cam = load_camera(path)
    assert isinstance(cam, OcamCamera)
    assert cam.pol == (-180.5, 0.0, 2.1e-3, -1.5e-6, 3.0e-9)
    assert cam.max_incidence == pytest.approx(math.radians(90))
    uv = pixel_grid(640, 480)[::37]
    ours = cam.pixel_to_ray(uv)
    ok = np.isfinite(ours[:, 0])
    assert ok.sum() > 1000
    ref = original_autolabel_pixel_to_vector(
        [OCAM_XML[f"ss{i}"] for i in range(5)], 243.2, 318.9, 0.9995, 0.0004, -0.0003, uv[ok]
    )
    assert angle_between(ours[ok], ref).max() <= 1e-12
    assert np.abs(cam.ray_to_pixel(ours[ok]) - uv[ok]).max() <= 1e-6


def test_realsense_xml(shared_data):
    cam = load_camera(shared_data / REALSENSE)
    assert isinstance(cam, PinholeCamera)
    assert (cam.cx, cam.cy, cam.width, cam.height) == (324.919, 238.484, 640, 480)
    assert cam.fx == cam.fy == pytest.approx(240 / math.tan(0.746782217 / 2), rel=1e-12)
    assert cam.max_incidence == pytest.approx(math.pi / 2)  # imageCircleFOV = 2 pi: no limit
    # the vertical FOV spans the image edge to edge (-0.5 .. 479.5) around the centre row
    top, bottom = cam.pixel_to_ray(np.array([[324.919, -0.5], [324.919, 479.5]]))
    expected = math.atan(238.984 / cam.fy) + math.atan(241.016 / cam.fy)
    assert math.acos(top @ bottom) == pytest.approx(expected, abs=1e-12)
    assert describe(cam)["fov_vertical_deg"] == pytest.approx(math.degrees(expected), abs=1e-9)


def test_format_is_recognised_by_content_not_name(shared_data, tmp_path):
    shutil.copy(shared_data / REALSENSE, tmp_path / "camera.txt")
    assert isinstance(load_camera(tmp_path / "camera.txt"), PinholeCamera)
    assert isinstance(load_camera(write(tmp_path, "camera.yaml", CALIB)), OcamCamera)


def real_camera_info(shared_data):
    with AnyReader([shared_data / "bags" / "aruco_images.bag"]) as reader:
        cons = [c for c in reader.connections if c.topic == "/raspicam_node/camera_info"]
        _, _, raw = next(reader.messages(connections=cons))
        return reader.deserialize(raw, cons[0].msgtype)


def test_real_camera_info_message(shared_data, tmp_path):
    msg = real_camera_info(shared_data)
    cam = camera_from_camera_info(msg.width, msg.height, msg.distortion_model, msg.D, msg.K)
    assert (cam.model, cam.width, cam.height) == ("plumb_bob", 1280, 960)
    rng = np.random.default_rng(4)
    rays = np.column_stack([rng.uniform(-0.5, 0.5, (500, 2)), np.ones(500)])
    ref, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), msg.K.reshape(3, 3), msg.D)
    ours = cam.ray_to_pixel(rays)
    ok = np.isfinite(ours[:, 0])
    assert ok.sum() > 400
    assert np.abs(ours[ok] - ref.reshape(-1, 2)[ok]).max() <= 1e-6
    path = tmp_path / "camera_info.yaml"
    write_camera_info_yaml(
        path, msg.width, msg.height, msg.distortion_model, msg.D, msg.K, msg.R, msg.P, "raspicam"
    )
    data = yaml.safe_load(path.read_text())  # the camera_calibration_parsers layout
    assert data["camera_name"] == "raspicam"
    assert data["projection_matrix"] == {"rows": 3, "cols": 4, "data": list(msg.P)}
    assert data["distortion_coefficients"]["cols"] == 5
    assert load_camera(path) == cam


def test_camera_info_yaml_defaults_and_dumped_messages(tmp_path):
    k = [400.0, 0, 319.5, 0, 410.0, 239.5, 0, 0, 1]
    write_camera_info_yaml(tmp_path / "a.yaml", 640, 480, "equidistant", [0.01, 0, 0, 0], k)
    data = yaml.safe_load((tmp_path / "a.yaml").read_text())
    assert data["rectification_matrix"]["data"] == [1.0, 0, 0, 0, 1, 0, 0, 0, 1]
    assert data["projection_matrix"]["data"] == [400.0, 0, 319.5, 0, 0, 410, 239.5, 0, 0, 0, 1, 0]
    cam = load_camera(tmp_path / "a.yaml")
    assert (cam.model, cam.coeffs, cam.fy) == ("equidistant", (0.01, 0.0, 0.0, 0.0), 410.0)
    ros1 = {"height": 480, "width": 640, "distortion_model": "plumb_bob", "D": [], "K": k}
    (tmp_path / "ros1.yaml").write_text(yaml.safe_dump(ros1))
    assert load_camera(tmp_path / "ros1.yaml").model == "none"  # empty D: no distortion
    ros2 = {"height": 480, "width": 640, "distortion_model": "rational_polynomial"}
    ros2 |= {"d": [0.1, 0.01, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], "k": k}
    (tmp_path / "ros2.yaml").write_text(yaml.safe_dump(ros2))
    cam2 = load_camera(tmp_path / "ros2.yaml")
    assert cam2.coeffs == (0.1, 0.01, 0, 0, 0, 0, 0, 0)  # trailing zeros dropped
    # an uncalibrated-looking model name and a name YAML must quote still read back
    write_camera_info_yaml(tmp_path / "q.yaml", 640, 480, "", [], k, name="cam: left")
    assert yaml.safe_load((tmp_path / "q.yaml").read_text())["camera_name"] == "cam: left"
    assert load_camera(tmp_path / "q.yaml").model == "none"


def test_describe_fitted_and_virtual():
    info = describe(OcamCamera.fit_equidistant(640, 480, 190.0))
    assert info["fov_circle_deg"] == pytest.approx(190.0, abs=0.01)
    assert info["fov_vertical_deg"] == pytest.approx(190.0, abs=0.05)
    assert info["fov_horizontal_deg"] == pytest.approx(190.0, abs=0.05)  # circle inside
    assert info["centre_uv"] == pytest.approx([319.5, 239.5])
    view = describe(PinholeCamera.from_fov(400, 300, math.radians(90)))
    assert view["fov_horizontal_deg"] == pytest.approx(90.0, abs=1e-9)
    assert view["fov_vertical_deg"] == pytest.approx(2 * math.degrees(math.atan(0.75)), abs=1e-9)
    assert view["fov_circle_deg"] == pytest.approx(2 * math.degrees(math.atan(1.25)), abs=1e-6)
    assert view["type"] == "pinhole (none)"


def xml(body):
    return f'<?xml version="1.0"?>\n<opencv_storage>\n{body}\n</opencv_storage>\n'


def rect(*tags):
    tags = (
        "<className>RectilinearCameraModel</className>",
        "<width>4</width>",
        "<height>4</height>",
        *tags,
    )
    return xml("<cam_model>" + "".join(tags) + "</cam_model>")


YAML_SIZE = "image_width: 640\nimage_height: 480\n"
K9 = "camera_matrix: {rows: 3, cols: 3, data: [9, 0, 1, 0, 9, 1, 0, 0, 1]}\n"
MSG = "width: 640\nheight: 480\ndistortion_model: plumb_bob\nD: []\n"

BAD_CALIBS = [
    ("5 -250 0 1e-3\n3 1 2 3\n240 320\n1 0 0\n480 640\n",
     "line 1 (pol): the count says 5 coefficients, 3 follow"),
    ("3 -250 0 1e-3\n240 320\n1 0 0\n", "expected 5 lines of numbers"),
    ("3 -250 0 1e-3\n240 320 1\n1 0 0\n480 640\n",
     "line 2 (centre): expected 2 numbers (xc yc), got 3"),
    ("3 0 0 1e-3\n240 320\n1 0 0\n480 640\n", "pol[0] is 0: zero focal length"),
    ("3 -250 0 1e-3\n240 320\n0.5 1 0.5\n480 640\n",
     "affine [[c, d], [e, 1]] is not invertible (c - d*e = 0)"),
    ("3 -250 0 1e-3\n240 320\n1 0 0\n480.5 640\n",
     "line 4 (size): height and width must be positive whole numbers"),
    ("2.5 -250 0 1e-3\n240 320\n1 0 0\n480 640\n", "the count 2.5 is not a whole number"),
    ("hello: world\n", "unknown calibration format"),
    (YAML_SIZE + "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 1, 0, 1, 1, 0, 0]\n",
     "camera_matrix: size mismatch: rows 3 x cols 3 but 8 numbers"),
    (YAML_SIZE + "camera_matrix:\n  rows: '3'\n  cols: '3'\n  data: [1, 0, 1, 0, 1, 1, 0, 0, 1]\n",
     "camera_matrix: rows and cols must be whole numbers, got '3' and '3'"),
    (YAML_SIZE + K9.replace("[9, 0, 1, 0, 9", "[0, 0, 1, 0, 0"), "zero focal length (K[0] = 0.0"),
    (YAML_SIZE.replace("640", "0") + K9, "image size is 0x480"),
    (YAML_SIZE + "distortion_model: plumb_bob\n" + K9
     + "distortion_coefficients: {rows: 1, cols: 3, data: [0.1, 0.2, 0.3]}\n",
     "plumb_bob takes 4 or 5 distortion coefficients, got 3"),
    (YAML_SIZE + "camera_matrix: [9, 0, 1]\n", "camera_matrix: expected a table with rows"),
    (MSG, "missing key 'K'"),
    (MSG + "K: [0, 0, 0, 0, 0, 0, 0, 0, 0]\n", "K is all zeros: the camera is not calibrated"),
    (xml("<other>1</other>"), "no <cam_model> node"),
    (xml("<cam_model>RectilinearCameraModel</cam_model>"), "<cam_model> holds no parameters"),
    (xml("<cam_model><className>Fancy</className><width>4</width><height>4</height></cam_model>"),
     "unknown <className> 'Fancy'"),
    (rect("<verticalFOV>0.7</verticalFOV>", "<centreX>1</centreX>"),
     "cam_model: missing <centreY>"),
    (rect("<verticalFOV>0</verticalFOV>"), "<verticalFOV> must be in (0, pi) rad, got 0.0"),
    (rect("<verticalFOV>wide</verticalFOV>"), "cam_model: <verticalFOV> must be a number"),
    (xml("<cam_model>\n<unclosed>"), "not a readable OpenCV storage file"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "message"), BAD_CALIBS)
def test_malformed_files_name_file_and_problem(tmp_path, text, message):
    path = write(tmp_path, "bad_calib.txt", text)
    with pytest.raises(CameraError, match=re.escape(f"{path}: ") + ".*" + re.escape(message)):
        load_camera(path)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(CameraError, match=r"nope.txt: calibration file not found"):
        load_camera(tmp_path / "nope.txt")
    (tmp_path / "bin").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(CameraError, match=r"bin: cannot read the calibration as text"):
        load_camera(tmp_path / "bin")


def test_camera_info_errors_name_the_source():
    k = [400.0, 0, 319.5, 0, 410.0, 239.5, 0, 0, 1]
    with pytest.raises(CameraError, match=r"/cam/info: skew K\[1\] = 2.0 is not supported"):
        camera_from_camera_info(
            640, 480, "plumb_bob", [], [400, 2, 319.5, 0, 410, 239.5, 0, 0, 1], source="/cam/info"
        )
    with pytest.raises(CameraError, match=r"CameraInfo: unknown distortion model 'kb8'"):
        camera_from_camera_info(640, 480, "kb8", [0.1], k)
    with pytest.raises(CameraError, match=r"CameraInfo: K must have 9 numbers \(3x3\), got 4"):
        camera_from_camera_info(640, 480, "plumb_bob", [], [1, 2, 3, 4])
    assert camera_from_camera_info(640, 480, "fisheye", [0.1, 0, 0, 0], k).model == "equidistant"
    with pytest.raises(CameraError, match="R needs 9 numbers and P 12"):
        write_camera_info_yaml(Path("/nonexistent/x.yaml"), 640, 480, "plumb_bob", [], k, R=[1, 0])
