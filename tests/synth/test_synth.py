import math

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import shapely
import shapely.affinity
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from autolabel.camera import OcamCamera
from autolabel.camera.formats import load_camera
from autolabel.dataset import FRAMES, VIEWS, Dataset, write_png
from autolabel.errors import SynthError
from autolabel.field.ground import BACKGROUND, CROP, LANE
from autolabel.field.survey import read_centrelines
from autolabel.geo import LocalFrame
from autolabel.recording.msgdefs import bundled_types
from autolabel.rig import load_rig
from autolabel.synth.record import (
    FIX_TOPIC,
    HEADING_TOPIC,
    IMAGE_TOPIC,
    SynthConfig,
    existing_synthetic,
    write_synthetic,
)
from autolabel.synth.render import Renderer
from autolabel.synth.scene import FieldScene, Slalom
from autolabel.synth.score import load_scene, score, true_row_angle
from autolabel.synth.texture import value_noise
from autolabel.transform import camera_mount

MOUNT = camera_mount([0.3, 0.0, 1.0], [0.0, math.radians(22.5), 0.0])


@pytest.fixture(scope="module")
def camera():
    return OcamCamera.fit_equidistant(200, 150, 190.0)


@given(
    radius=st.sampled_from([math.inf, 80.0, -45.0]),
    s=st.floats(-5, 40),
    lat=st.floats(-10, 10),
)
@settings(max_examples=60, deadline=None)
def test_row_coordinates_round_trip(radius, s, lat):
    scene = FieldScene(radius=radius, rows=6, origin=(3.0, -2.0))
    x, y = scene.to_field(np.array([s]), np.array([lat]))
    s2, lat2 = scene.to_row(x, y)
    np.testing.assert_allclose([s2[0], lat2[0]], [s, lat], atol=1e-9)


@pytest.mark.parametrize("radius", [80.0, -60.0])
def test_rows_are_concentric_arcs(radius):
    scene = FieldScene(radius=radius, origin=(1.0, 2.0), heading=0.4)
    s = np.linspace(0, 30, 7)
    # The centre of curvature sits `radius` to the left of the start point.
    centre = np.array([1.0 - radius * math.sin(0.4), 2.0 + radius * math.cos(0.4)])
    for lat in (0.0, 1.25, -2.5):
        x, y = scene.to_field(s, np.full_like(s, lat))
        np.testing.assert_allclose(np.hypot(x - centre[0], y - centre[1]), abs(radius - lat))
    # The row direction is the derivative of the centreline.
    x, y = scene.to_field(np.array([10.0, 10.001]), np.zeros(2))
    want = math.atan2(y[1] - y[0], x[1] - x[0])
    assert scene.direction(10.0005) == pytest.approx(want, abs=1e-6)


def test_slalom_poses_are_consistent():
    scene = FieldScene()
    drive = Slalom(speed=0.5, amplitude=0.12, wavelength=6.0)
    t = np.linspace(0, 20, 401)
    p = drive.poses(scene, t)
    s, lat = scene.to_row(p.x, p.y)
    np.testing.assert_allclose(s, p.along, atol=1e-9)
    np.testing.assert_allclose(lat, p.lateral, atol=1e-9)
    assert np.abs(p.lateral).max() == pytest.approx(0.12, abs=1e-3)
    # The heading is the direction of travel of the path (central differences).
    path_dir = np.arctan2(np.gradient(p.y, t), np.gradient(p.x, t))
    np.testing.assert_allclose(p.yaw[1:-1], path_dir[1:-1], atol=2e-4)
    np.testing.assert_allclose(p.heading_error, p.yaw - scene.direction(p.along), atol=1e-12)
    assert np.ptp(p.roll) > 0
    assert np.ptp(p.pitch) > 0


def _shapely_labels(scene, xy, rows_each_side, clip):
    """Label field points with shapely polygons of densely sampled arcs: independent geometry."""
    s = np.linspace(0.0, scene.row_length, 8001)
    out = np.zeros(len(xy), np.uint8)
    sp, half = scene.lane_spacing, scene.crop_width / 2
    n = rows_each_side
    for k in range(-n, n + 1):
        band = [(k * sp - half, k * sp + half)]
        if k < n:
            band.append((k * sp + half, (k + 1) * sp - half))
        for j, (a, b) in enumerate(band):
            left = np.stack(scene.to_field(s, np.full_like(s, b)), 1)
            right = np.stack(scene.to_field(s[::-1], np.full_like(s, a)), 1)
            poly = shapely.Polygon(np.vstack([left, right])).intersection(clip)
            inside = shapely.contains_xy(poly, xy[:, 0], xy[:, 1])
            out[inside & (out == 0)] = CROP if j == 0 else LANE
    return out


def test_truth_mask_matches_independent_geometry(camera):
    scene = FieldScene(radius=40.0, rows=6)
    renderer = Renderer(scene, camera)
    p = Slalom().poses(scene, np.array([3.0]))
    T = p.rigid(0) @ MOUNT
    mask = renderer.truth(T, p.rigid(0), 1, 5.0)
    assert set(np.unique(mask)) == {BACKGROUND, CROP, LANE}
    # Intersect each valid pixel's ray with the ground by hand and label it with shapely.
    uv = np.stack(np.meshgrid(np.arange(200.0), np.arange(150.0)), -1).reshape(-1, 2)
    rays = camera.pixel_to_ray(uv)
    valid = np.isfinite(rays[:, 0])
    d = rays[valid] @ T.rotation.T
    down = d[:, 2] < 0
    c = T.translation
    hits = c[:2] + d[down, :2] * (c[2] / -d[down, 2])[:, None]
    want = np.zeros(len(rays), np.uint8)
    idx = np.flatnonzero(valid)[down]
    # The look-ahead: a 5 m x 20 m box ahead of the base, along its heading.
    box = shapely.box(0.0, -10.0, 5.0, 10.0)
    box = shapely.affinity.rotate(box, p.yaw[0], origin=(0, 0), use_radians=True)
    box = shapely.affinity.translate(box, p.x[0], p.y[0])
    want[idx] = _shapely_labels(scene, hits, 1, box)
    # Only pixels within ~1 mm of an edge may differ (a 1 cm wider crop row moves ~40).
    assert (want == CROP).sum() > 1000
    assert (mask.ravel() != want).sum() <= 0.001 * (want > 0).sum()


def test_truth_extent_and_rows(camera):
    scene = FieldScene(rows=6)
    renderer = Renderer(scene, camera)
    p = Slalom().poses(scene, np.array([2.0]))
    T = p.rigid(0) @ MOUNT
    near = renderer.truth(T, p.rigid(0), 1, 2.0)
    far = renderer.truth(T, p.rigid(0), 1, 5.0)
    wide = renderer.truth(T, p.rigid(0), 2, 5.0)
    assert (near > 0).sum() < (far > 0).sum() < (wide > 0).sum()
    assert np.all(far[near > 0] == near[near > 0])
    assert np.all(wide[far > 0] == far[far > 0])


def test_render_sky_ground_and_colours(camera):
    scene = FieldScene()
    renderer = Renderer(scene, camera)
    p = Slalom().poses(scene, np.array([0.0]))
    T = p.rigid(0) @ MOUNT
    image = renderer.render(T).astype(int)
    assert image.shape == (150, 200, 3)
    mask = renderer.truth(T, p.rigid(0), 1, 5.0)
    b, g, r = image[..., 0], image[..., 1], image[..., 2]
    # Outside the image circle: black; crop rows greener than lanes; the sky blue.
    assert np.all(image[~renderer.valid.reshape(150, 200)] == 0)
    excess_green = 2 * g - r - b
    assert excess_green[mask == CROP].mean() > excess_green[mask == LANE].mean() + 20
    up = T.rotate(np.nan_to_num(renderer.rays))[:, 2].reshape(150, 200) > 0.3
    assert (b[up] > r[up]).mean() > 0.8


def test_render_is_deterministic_by_seed(camera):
    p = Slalom().poses(FieldScene(), np.array([1.0]))
    T = p.rigid(0) @ MOUNT
    a = Renderer(FieldScene(seed=3), camera).render(T)
    b = Renderer(FieldScene(seed=3), camera).render(T)
    c = Renderer(FieldScene(seed=4), camera).render(T)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 2


def test_value_noise_is_smooth_and_bounded():
    x = np.linspace(0, 20, 20001)
    v = value_noise(x, np.full_like(x, 0.3), seed=1)
    assert v.min() >= 0
    assert v.max() < 1
    assert np.abs(np.diff(v)).max() < 0.01  # continuous: steps of 1e-3 change it little
    lattice = value_noise(np.arange(5.0), np.zeros(5), 1)
    np.testing.assert_array_equal(lattice, value_noise(np.arange(5.0), np.zeros(5), 1))
    assert np.ptp(lattice) > 0.1


def test_bad_scene():
    with pytest.raises(ValueError, match="less than the lane spacing"):
        FieldScene(crop_width=1.3)
    with pytest.raises(ValueError, match="too tight"):
        FieldScene(radius=5.0)


# --- the recording -------------------------------------------------------------------------


def _small(**kw):
    base = {"frames": 3, "width": 96, "height": 72, "scene": FieldScene(rows=4)}
    return SynthConfig(**{**base, **kw})


def _messages(path, raw=False):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(bundled_types(2))
    out = {}
    with AnyReader([path], default_typestore=ts) as reader:
        for conn, t, data in reader.messages():
            msg = bytes(data) if raw else reader.deserialize(data, conn.msgtype)
            out.setdefault(conn.topic, []).append((t, conn.msgtype, msg))
    return out


@pytest.mark.parametrize("container", ["mcap", "db3", "ros1"])
def test_recording_reads_back(tmp_path, container):
    rec = write_synthetic(tmp_path / "demo", _small(container=container))
    assert rec.recording.exists()
    msgs = _messages(rec.recording)
    assert sorted(msgs) == sorted([FIX_TOPIC, HEADING_TOPIC, IMAGE_TOPIC])
    images = msgs[IMAGE_TOPIC]
    assert len(images) == 3
    assert images[0][1] == "sensor_msgs/msg/CompressedImage"
    decoded = cv2.imdecode(np.asarray(images[0][2].data), cv2.IMREAD_COLOR)
    assert decoded.shape == (72, 96, 3)
    truth = pq.read_table(rec.truth / "poses.parquet").to_pandas()
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, m in images]
    assert stamps == truth.stamp_ns.tolist()
    assert all(t > s for (t, _, _), s in zip(images, stamps, strict=True))  # received later
    # 10 Hz fixes and attitude, covering the frames with half a second to spare.
    fixes = msgs[FIX_TOPIC]
    assert fixes[0][1] == "sensor_msgs/msg/NavSatFix"
    fix_t = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, m in fixes]
    assert fix_t[0] < stamps[0] - 4 * 10**8
    assert fix_t[-1] > stamps[-1] + 4 * 10**8
    np.testing.assert_allclose(np.diff(fix_t), 10**8, atol=2)
    assert len(msgs[HEADING_TOPIC]) == len(fixes)
    for i in range(3):
        mask = cv2.imread(str(rec.truth / truth.mask_path[i]), cv2.IMREAD_UNCHANGED)
        assert mask.shape == (72, 96)
        assert mask.dtype == np.uint8


def test_noise_free_recording_is_exact(tmp_path):
    c = _small(position_noise=0.0, heading_noise=0.0, survey_noise=0.0, heading_kind="atteuler")
    rec = write_synthetic(tmp_path / "demo", c)
    frame = LocalFrame.enu(*c.datum)
    scene = c.field_scene()
    msgs = _messages(rec.recording)
    t0 = c.start_ns
    for _, _, m in msgs[FIX_TOPIC][:5]:
        t = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec - t0) / 1e9
        p = c.drive.poses(scene, np.array([t]))
        antenna = p.rigid(0).apply(c.antenna_xyz)
        got = frame.to_local(m.latitude, m.longitude, m.altitude)[0]
        np.testing.assert_allclose(got, antenna, atol=1e-6)  # NavSatFix holds float64 degrees
    for _, _, m in msgs[HEADING_TOPIC][:5]:
        t = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec - t0) / 1e9
        p = c.drive.poses(scene, np.array([t]))
        # Septentrio AttEuler: degrees clockwise from north, NED pitch (positive nose up).
        assert 90.0 - m.heading == pytest.approx(math.degrees(p.yaw[0]), abs=1e-4)
        assert -m.pitch == pytest.approx(math.degrees(p.pitch[0]), abs=1e-4)
        assert m.roll == pytest.approx(math.degrees(p.roll[0]), abs=1e-4)
    (row,) = read_centrelines(rec.centrelines)
    xy = frame.to_local(row.lat, row.lon, row.alt)
    s, lat = scene.to_row(xy[:, 0], xy[:, 1])
    # The CSV holds 10 decimals of a degree: 11 micrometres.
    np.testing.assert_allclose(lat, 0.0, atol=2e-5)
    np.testing.assert_allclose(np.diff(s), 0.25, atol=3e-5)
    assert s[0] == pytest.approx(0.0, abs=2e-5)
    assert s[-1] == pytest.approx(scene.row_length, abs=2e-5)


def test_rig_and_calibration_load(tmp_path):
    c = _small()
    rec = write_synthetic(tmp_path / "demo", c)
    rig = load_rig(rec.rig)
    assert rig.camera.intrinsics == rec.calibration.resolve()
    np.testing.assert_allclose(rig.camera.T_base_camera.matrix(), MOUNT.matrix(), atol=1e-12)
    assert rig.gnss.baseline_yaw == 0.0
    assert rig.field.lane_spacing == c.scene.lane_spacing
    # The same rays, and the same image circle (pixel (10, 36) lies outside it).
    cam = load_camera(rec.calibration)
    uv = np.array([[48.0, 36.0], [10.0, 36.0], [70.0, 60.0]])
    np.testing.assert_allclose(cam.pixel_to_ray(uv), c.camera().pixel_to_ray(uv), atol=1e-9)
    assert np.isnan(cam.pixel_to_ray(uv)[1]).all()


def test_noise_is_seeded(tmp_path):
    a = write_synthetic(tmp_path / "a", _small(seed=5))
    b = write_synthetic(tmp_path / "b", _small(seed=5))
    c = write_synthetic(tmp_path / "c", _small(seed=6))
    assert a.centrelines.read_bytes() == b.centrelines.read_bytes()
    assert a.centrelines.read_bytes() != c.centrelines.read_bytes()
    ma, mb, mc = (_messages(r.recording, raw=True) for r in (a, b, c))
    assert ma == mb
    assert ma[FIX_TOPIC] != mc[FIX_TOPIC]
    assert ma[IMAGE_TOPIC] != mc[IMAGE_TOPIC]  # the pixel noise
    ta, tc = (pq.read_table(r.truth / "poses.parquet") for r in (a, c))
    assert ta.equals(tc)  # the truth does not depend on the noise


def test_synth_errors(tmp_path):
    with pytest.raises(SynthError, match="container 'zip': expected one of"):
        SynthConfig(container="zip")
    with pytest.raises(SynthError, match="position_noise must be >= 0"):
        SynthConfig(position_noise=-1.0)
    write_synthetic(tmp_path / "demo", _small(frames=1))
    with pytest.raises(SynthError, match="exists already; give an empty folder"):
        write_synthetic(tmp_path / "demo", _small(frames=1))


# --- scoring -------------------------------------------------------------------------------


def _truth_as_dataset(rec, root):
    """A dataset whose masks and pose columns are the truth itself."""
    truth = pq.read_table(rec.truth / "poses.parquet").to_pandas()
    ds = Dataset(root)
    ds.update_manifest(stages={})
    rows = []
    for i, r in truth.iterrows():
        mask = cv2.imread(str(rec.truth / r.mask_path), cv2.IMREAD_UNCHANGED)
        write_png(ds.path(f"masks/d/{i}.png"), mask)
        rows.append(
            {
                "frame_id": i,
                "stamp_ns": r.stamp_ns,
                "mask_path": f"masks/d/{i}.png",
                "lateral_offset_m": r.lateral_offset_m,
                "heading_error_deg": r.heading_error_deg,
            }
        )
    ds.write(FRAMES, pa.Table.from_pylist(rows))
    return ds, truth


def test_score_of_the_truth_is_perfect_and_errors_count(tmp_path):
    rec = write_synthetic(tmp_path / "demo", _small(frames=2, width=160, height=120))
    ds, truth = _truth_as_dataset(rec, tmp_path / "ds")
    s = score(ds.root, rec.truth)
    assert s.frames == 2
    assert s.iou_crop == 1.0
    assert s.mean_iou == 1.0
    assert s.lateral_rms_m == 0.0
    # Turn 10 crop pixels of frame 0 into lane: crop IoU = (n - 10) / n, lane n' / (n' + 10).
    masks = [cv2.imread(str(rec.truth / p), cv2.IMREAD_UNCHANGED) for p in truth.mask_path]
    n_crop = sum(int((m == CROP).sum()) for m in masks)
    n_lane = sum(int((m == LANE).sum()) for m in masks)
    m0 = masks[0].copy()
    vs, us = np.nonzero(m0 == CROP)
    m0[vs[:10], us[:10]] = LANE
    write_png(ds.path("masks/d/0.png"), m0)
    frames = ds.read(FRAMES).to_pandas()
    frames["lateral_offset_m"] += [0.03, -0.03]
    ds.write(FRAMES, pa.Table.from_pandas(frames, preserve_index=False))
    s = score(ds.root, rec.truth)
    assert s.iou_crop == pytest.approx((n_crop - 10) / n_crop)
    assert s.iou_lane == pytest.approx(n_lane / (n_lane + 10))
    assert s.lateral_rms_m == pytest.approx(0.03)


def test_score_views_against_the_true_row_angle(tmp_path):
    rec = write_synthetic(tmp_path / "demo", _small(frames=1))
    ds, truth = _truth_as_dataset(rec, tmp_path / "ds")
    scene, _ = load_scene(rec.truth)
    pose = truth.iloc[0].to_dict()
    # A level view straight ahead sees the row at minus the heading error (plus what the
    # base's roll and pitch do to its projected axis, which is tiny for a level view).
    level = {"yaw_deg": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0}
    want = -pose["heading_error_deg"]
    assert math.degrees(true_row_angle(scene, pose, level)) == pytest.approx(want, abs=0.05)
    yawed = {"yaw_deg": 20.0, "pitch_deg": 0.0, "roll_deg": 0.0}
    assert math.degrees(true_row_angle(scene, pose, yawed)) == pytest.approx(want - 20, abs=0.05)
    rows = [
        {"view_id": 0, "frame_id": 0, "row_angle_deg": want - 20 + 1.0, **yawed},
        {"view_id": 1, "frame_id": 0, "row_angle_deg": want - 1.0, **level},
    ]
    ds.write(VIEWS, pa.Table.from_pylist(rows))
    s = score(ds.root, rec.truth)
    assert s.views == 2
    assert s.row_angle_max_deg == pytest.approx(1.0, abs=0.06)


def test_existing_synthetic(tmp_path):
    c = _small(frames=1)
    assert existing_synthetic(tmp_path / "demo", c) is None
    rec = write_synthetic(tmp_path / "demo", c)
    assert not (tmp_path / "demo" / ".partial").exists()
    assert existing_synthetic(tmp_path / "demo", c) == rec
    with pytest.raises(SynthError, match="holds another or an interrupted synthetic recording"):
        existing_synthetic(tmp_path / "demo", _small(frames=1, seed=9))
    (rec.truth / "truth.json").unlink()
    with pytest.raises(SynthError, match="give a new folder or delete this one"):
        existing_synthetic(tmp_path / "demo", c)


@pytest.mark.parametrize("frames", [2, 14, 20, 40])
def test_a_short_demo_drive_passes_its_own_pose_checks(tmp_path, frames):
    """The demo's drive at any length: extract accepts it, the heading check well inside.

    At 20 frames the roll of the tall antenna read +3.1 deg of heading offset and extract
    refused the demo's own drive (the check moved the fixes to the base with the yaw alone).
    """
    from click.testing import CliRunner

    from autolabel.cli import main

    rec = write_synthetic(tmp_path / "demo", SynthConfig(frames=frames, width=64, height=48))
    (tmp_path / "options.toml").write_text('[pipeline]\nstages = ["extract"]\n')
    args = ["run", rec.rig, rec.recording, "-o", tmp_path / "ds", "-q", "-j", "1"]
    result = CliRunner().invoke(
        main, [str(a) for a in [*args, "--options", tmp_path / "options.toml"]]
    )
    assert result.exit_code == 0, result.output
    (recording,) = Dataset(tmp_path / "ds").manifest()["recordings"]
    heading = recording["checks"]["heading"]
    if frames >= 14:  # a drive of 2.6 s or more has straight stretches of 2 s to measure
        assert heading["samples"] > 0
        assert abs(heading["median_offset_deg"]) < 2.0
