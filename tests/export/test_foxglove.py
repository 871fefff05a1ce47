"""The MCAP export's transforms, camera calibration and label outlines, read back."""

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from test_mcap import messages

from autolabel.camera import load_camera
from autolabel.cli import main
from autolabel.dataset import FRAMES, Dataset, read_png
from autolabel.export import export_dataset
from autolabel.export.foxglove import calibration_of, kannala_project
from autolabel.stages.runtime import dataset_camera

pytest.importorskip("foxglove_schemas_protobuf")


def matrix(q):
    """Rotation matrix of a foxglove.Quaternion (the textbook formula, not the exporter's)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


@pytest.fixture(scope="module")
def exported(split_ds, tmp_path_factory):
    out = tmp_path_factory.mktemp("fox") / "drive.mcap"
    result = CliRunner().invoke(main, ["export", str(split_ds), "--format", "mcap", "-o", str(out)])
    assert result.exit_code == 0, result.output
    return out, messages(out), result.output


def test_transforms_chain_local_base_camera(split_ds, exported):
    _, got, _ = exported
    tf = [m for _, _, m in got["/tf"]]
    assert {s for s, _, _ in got["/tf"]} == {"foxglove.FrameTransform"}
    (mount,) = [m for m in tf if m.parent_frame_id == "base"]
    assert mount.child_frame_id == "camera"
    _, T_base_camera, _ = dataset_camera(Dataset(split_ds))
    np.testing.assert_allclose(matrix(mount.rotation), T_base_camera.rotation, atol=1e-9)
    t = mount.translation
    np.testing.assert_allclose([t.x, t.y, t.z], T_base_camera.translation)
    axis = matrix(mount.rotation) @ [0, 0, 1]  # the optical axis: forward and down (pitch > 0)
    assert axis[0] > 0.5
    assert axis[2] < -0.1
    posed = [f for f in Dataset(split_ds).read(FRAMES).to_pylist() if f["x_m"] is not None]
    poses = sorted(posed, key=lambda f: f["stamp_ns"])
    base = [m for m in tf if m.parent_frame_id == "local"]
    assert [m.child_frame_id for m in base] == ["base"] * len(poses)
    for m, f in zip(base, poses, strict=True):
        assert m.timestamp.ToNanoseconds() == f["stamp_ns"]
        assert [m.translation.x, m.translation.y] == pytest.approx([f["x_m"], f["y_m"]])
        R = matrix(m.rotation)
        assert np.degrees(np.arctan2(R[1, 0], R[0, 0])) == pytest.approx(f["yaw_deg"])


def test_calibration_is_the_fisheye_as_kannala_brandt(split_ds, exported):
    _, got, _ = exported
    ((schema, _, cal),) = got["/camera/calibration"]
    assert schema == "foxglove.CameraCalibration"
    assert cal.distortion_model == "kannala_brandt"
    assert cal.frame_id == "camera"
    camera, _, _ = dataset_camera(Dataset(split_ds))
    assert (cal.width, cal.height) == (camera.width, camera.height)
    # OpenCV's fisheye projection of the exported K, D against the camera's own projection
    rng = np.random.default_rng(0)
    rays = rng.normal(size=(2000, 3))
    rays[:, 2] = np.abs(rays[:, 2])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    rays = rays[np.degrees(np.arccos(rays[:, 2])) < 85]
    K, D = np.array(cal.K).reshape(3, 3), np.array(cal.D)
    theirs, _ = cv2.fisheye.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    mine = camera.ray_to_pixel(rays)
    ok = np.isfinite(mine).all(axis=1)
    assert ok.sum() > 500
    assert np.abs(theirs.reshape(-1, 2)[ok] - mine[ok]).max() < 0.05


def test_kannala_fit_of_a_real_wide_lens_and_a_pinhole(shared_data):
    kodak = load_camera(shared_data / "ocam" / "kodak_pixpro_sp360_calib_results.txt")
    cal = calibration_of(kodak)
    assert cal.model == "kannala_brandt"
    assert cal.rms_px < 1.5  # a 1440x1440 lens beyond 180 deg, fitted over its valid pixels
    rays = kodak.pixel_to_ray(np.array([[720.0, 400.0], [300.0, 700.0], [1000.0, 1100.0]]))
    np.testing.assert_allclose(kannala_project(rays, cal), kodak.ray_to_pixel(rays), atol=3.0)
    pinhole = load_camera(shared_data / "sintef" / "realsense_model.xml")
    cal = calibration_of(pinhole)
    linear = pinhole.linear_intrinsics()
    assert cal.model == "plumb_bob"
    assert cal.D == (0.0,) * 5
    assert (linear.fx, 0.0, linear.cx, 0.0, linear.fy, linear.cy, 0.0, 0.0, 1.0) == cal.K


def test_annotations_outline_each_mask(split_ds, exported):
    _, got, _ = exported
    frames = sorted(Dataset(split_ds).read(FRAMES).to_pylist(), key=lambda f: f["stamp_ns"])
    labelled = [f for f in frames if f["mask_path"]]
    notes = got["/camera/annotations"]
    assert len(notes) == len(labelled)
    for (schema, t, msg), f in zip(notes, labelled, strict=True):
        assert schema == "foxglove.ImageAnnotations"
        assert t == f["stamp_ns"]
        ids = read_png(split_ds / f["mask_path"])
        for label, g in ((1, 210), (2, 60)):  # the overlay's green channel: crop, lane
            loops = [a for a in msg.points if a.outline_color.g == pytest.approx(g / 255)]
            assert loops
            assert all(a.type == 2 for a in loops)
            drawn = np.zeros(ids.shape, np.uint8)
            for a in loops:
                pts = np.array([[p.x - 0.5, p.y - 0.5] for p in a.points])
                cv2.fillPoly(drawn, [np.rint(pts).astype(np.int32)], 1)
            truth = ids == label
            iou = (truth & (drawn > 0)).sum() / (truth | (drawn > 0)).sum()
            assert iou > 0.9, (label, iou)


def test_views_are_jpeg_and_the_summary_says_the_size(split_ds, exported, tmp_path):
    out, got, output = exported
    assert f"({out.stat().st_size / 1e6:.1f} MB)" in output
    assert {m.format for t, ms in got.items() if "/views/" in t and "image" in t
            for _, _, m in ms} == {"jpeg"}  # fmt: skip
    png = tmp_path / "png.mcap"
    export_dataset(split_ds, "mcap", png, view_format="png")
    assert out.stat().st_size < png.stat().st_size
