"""`project --ground track|survey`: masks on the drive's own terrain, fallbacks, records."""

import dataclasses
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from projection_fixtures import FRAME, RPY_DEG, XYZ, make_dataset, row_point, survey_path

from autolabel.camera import load_camera
from autolabel.camera.base import pixel_grid
from autolabel.dataset import FRAMES, VIEWS, Dataset, read_png
from autolabel.errors import ProjectError
from autolabel.evaluate.geometry import DatasetGeometry
from autolabel.field.ground import CROP, LANE, StraightRows
from autolabel.stages.project import project_dataset
from autolabel.stages.scene import SceneOptions
from autolabel.transform import Rigid, camera_mount

MOUNT = camera_mount(XYZ, np.radians(RPY_DEG))
ROWS = StraightRows(1.25, 0.49 * 1.25, 1, 5.0)
CROSS = 0.03
"""The ground rises 3 cm a metre to the left of the row."""


def profile(a):
    """Height along the row (m): a crest and a dip, 0.15 m high over 14 m, on a 2 % grade."""
    return 0.15 * np.sin(2 * np.pi * np.asarray(a) / 14.0) + 0.02 * np.asarray(a)


def dprofile(a):
    return 0.15 * 2 * np.pi / 14.0 * np.cos(2 * np.pi * a / 14.0) + 0.02


def true_height(a, lateral):
    return profile(a) + CROSS * np.asarray(lateral)


def drive(step=0.2, length=20.0, lateral=0.05, heading=2.0):
    """Poses along the row with the roll and pitch of a base standing on the true ground."""
    out = []
    for a in np.arange(0.0, length + 1e-9, step):
        pitch = -math.atan(dprofile(a))
        roll = math.atan(CROSS * math.cos(pitch))
        out.append((round(float(a), 6), lateral, heading, math.degrees(roll), math.degrees(pitch)))
    return out


def march_truth(camera, along, lateral, heading_deg, height=true_height):
    """The mask of a frame on the true ground by a ray march (float64, 1 cm steps, bisection)."""
    a = dprofile(along)
    pitch = -math.atan(a)
    roll = math.atan(CROSS * math.cos(pitch))
    T = Rigid.from_xyz_rpy([0.0, lateral, 0.0], [roll, pitch, math.radians(heading_deg)])
    T = T @ MOUNT
    rays = camera.pixel_to_ray(pixel_grid(camera.width, camera.height)) @ T.rotation.T
    o = T.translation
    z0 = height(along, lateral)

    def over(t):
        p = o + t[:, None] * rays
        return p[:, 2] - (height(along + p[:, 0], p[:, 1]) - z0)

    t = np.full(len(rays), np.nan)
    open_ = np.isfinite(rays[:, 0]) & (rays[:, 2] < 0.2)
    prev = np.zeros(len(rays))
    for k in range(1, 1500):
        tk = np.full(len(rays), k * 0.01)
        below = open_ & (over(tk) <= 0)
        t[below] = tk[below]
        open_ &= ~below
        prev[open_] = tk[open_]
    hit = np.isfinite(t)
    lo, hi = t[hit] - 0.01, t[hit]
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        full = np.zeros(len(rays))
        full[hit] = mid
        b = over(full)[hit] <= 0
        hi, lo = np.where(b, mid, hi), np.where(b, lo, mid)
    t[hit] = 0.5 * (lo + hi)
    xy = o[:2] + t[:, None] * rays[:, :2]
    return ROWS.label(xy).reshape(camera.height, camera.width)


@pytest.fixture(scope="module")
def hilly(tmp_path_factory):
    root = make_dataset(tmp_path_factory.mktemp("hilly") / "ds", poses=drive(), base_z=true_height)
    return root


def _frames(root):
    return Dataset(root).read(FRAMES).to_pylist()


CHECKED = (2.0, 4.4, 7.0, 9.6, 12.0)
"""Frames over the crest, the dip and the slopes between."""


def _disagreement(root, camera):
    out = []
    for row, pose in zip(_frames(root), drive(), strict=True):
        if pose[0] in CHECKED:
            mask = read_png(Dataset(root).path(row["mask_path"]))
            out.append(np.mean(mask != march_truth(camera, pose[0], pose[1], pose[2])))
    return np.array(out)


def test_track_ground_labels_the_terrain_a_ray_march_sees(hilly):
    counts = project_dataset(
        hilly, scene=SceneOptions(field=survey_path(hilly), geometry="local", ground="track")
    )
    camera = load_camera(hilly / "camera" / "calib_results.txt")
    rows = _frames(hilly)
    assert all(
        r["ground"] == "track" for r, p in zip(rows, drive(), strict=True) if p[0] in CHECKED
    )
    track = _disagreement(hilly, camera)
    assert len(track) == len(CHECKED)
    assert track.max() <= 0.003
    want = march_truth(camera, 7.0, 0.05, 2.0)
    assert np.count_nonzero(want == CROP) > 200
    assert np.count_nonzero(want == LANE) > 200
    # The plane (the base's own plane: the robot stands on the slope) is several times worse.
    plane = make_dataset(hilly.parent / "plane", poses=drive(), base_z=true_height)
    project_dataset(plane, scene=SceneOptions(field=survey_path(hilly), geometry="local"))
    assert _disagreement(plane, camera).mean() > 3 * track.mean()
    assert counts.ground_fallback > 0  # the frames near the drive's end


def test_frames_near_the_end_or_a_turn_fall_back_to_the_plane(hilly):
    project_dataset(
        hilly,
        scene=SceneOptions(field=survey_path(hilly), geometry="local", ground="track"),
        overwrite=True,
    )
    rows = _frames(hilly)
    ends = [r for r, p in zip(rows, drive(), strict=True) if p[0] > 20.0 - 0.9 * 5.0]
    assert ends
    assert all(r["ground"] == "plane" for r in ends)
    assert all("ends" in r["ground_note"] for r in ends)
    middle = [r for r, p in zip(rows, drive(), strict=True) if p[0] < 10.0]
    assert all(r["ground"] == "track" and r["ground_note"] is None for r in middle)
    entry = Dataset(hilly).stage("project")
    assert entry["params"]["ground"] == "track"
    assert entry["counts"]["ground_fallback"] == len(ends)


def test_a_drive_that_turns_off_the_row_falls_back(tmp_path):
    # Straight for 6 m, then a sharp turn off the row: frames before it see it coming.
    poses = [(a, 0.0, 0.0, 0.0, 0.0) for a in np.arange(0.0, 6.01, 0.2)]
    poses += [(6.0 + 0.2 * k * 0.3, 0.2 * k, 0.0, 0.0, 0.0) for k in range(1, 25)]
    root = make_dataset(tmp_path / "ds", poses=poses)
    project_dataset(
        root, scene=SceneOptions(field=survey_path(root), geometry="local", ground="track")
    )
    rows = _frames(root)
    assert rows[0]["ground"] == "track"  # 0 m: the turn comes after 6 m > 4.5 m
    assert rows[15]["ground"] == "plane"  # 3 m: the row ends 3 m ahead
    assert "turns off the row" in rows[15]["ground_note"]


def test_fixes_coarser_than_rtk_give_no_track_height(tmp_path):
    # The hilly drive, its fixes RTK but for two stretches: a float solution's std, and a
    # receiver without covariance whose status is SBAS. Those frames take the plane.
    poses = drive()
    root = make_dataset(tmp_path / "ds", poses=poses, base_z=true_height)
    table = pq.read_table(root / "frames.parquet")
    along = np.array([p[0] for p in poses])
    std = np.where((along >= 3.0) & (along < 4.0), 0.30, 0.02)
    std[(along >= 8.0) & (along < 9.0)] = np.nan
    status = np.where(np.isnan(std), 1, 2).astype(np.int8)
    table = table.append_column("fix_status", pa.array(status))
    table = table.append_column("horizontal_std_m", pa.array(std))
    pq.write_table(table, root / "frames.parquet")
    project_dataset(
        root, scene=SceneOptions(field=survey_path(root), geometry="local", ground="track")
    )
    rows = _frames(root)
    by_along = {p[0]: r for p, r in zip(poses, rows, strict=True)}
    assert "horizontal std is 0.30 m" in by_along[3.4]["ground_note"]
    assert "status 1, not 2 (RTK), and no std" in by_along[8.4]["ground_note"]
    assert by_along[2.0]["ground"] == by_along[9.6]["ground"] == "track"
    # A frame before a coarse stretch still gets a surface from the fixes beyond it.
    assert by_along[1.0]["ground"] == "track"


def test_a_real_sbas_drives_heights_would_be_false_terrain(shared_data, tmp_path):
    """Why the track ground takes only RTK-grade heights: a real SBAS drive's profiles."""
    from click.testing import CliRunner

    from autolabel.cli import main
    from autolabel.field.terrain_fit import DriveTrack, Fallback, track_terrain
    from autolabel.stages.grounds import _coarse_heights

    bag = shared_data / "bags" / "husky_gnss_imu.bag"
    args = ["extract", str(bag), "-o", str(tmp_path / "h"), "--track-only", "--heading-topic"]
    assert CliRunner().invoke(main, [*args, "none", "-q"]).exit_code == 0
    fixes = pq.read_table(tmp_path / "h" / "gnss.parquet").to_pandas()
    fixes = fixes[(fixes["kind"] == "fix") & fixes["base_x_m"].notna()].sort_values("stamp_ns")
    x, y, z = (fixes[f"base_{k}_m"].to_numpy() for k in "xyz")
    nan = np.full(len(x), np.nan)
    track = DriveTrack.of(x, y, z, nan, nan)
    ahead = []
    for i in range(0, len(x) - 5, 5):
        dx, dy = x[i + 5] - x[i], y[i + 5] - y[i]
        if math.hypot(dx, dy) > 0.2:
            fit = track_terrain(track, i, math.atan2(dy, dx), 5.0)
            if not isinstance(fit, Fallback):
                ahead.append(abs(np.polynomial.polynomial.polyval(5.0, fit.height) - fit.height[0]))
    assert len(ahead) >= 10
    assert np.median(ahead) > 0.2  # decimetres of "terrain" 5 m ahead: the fixes' wander
    table = pa.table({k: pa.array(fixes[k].to_numpy()) for k in ("fix_status", "horizontal_std_m")})
    assert all(_coarse_heights(table))


def test_a_flat_track_labels_as_the_plane(tmp_path):
    poses = [(a, 0.1, -3.0, 0.0, 0.0) for a in np.arange(0.0, 12.01, 0.25)]
    rng = np.random.default_rng(5)
    noise = {round(p[0], 2): rng.normal(0.0, 0.005) for p in poses}  # sub-RTK noise
    root = make_dataset(tmp_path / "t", poses=poses, base_z=lambda a, lat: noise[round(a, 2)])
    plane = make_dataset(tmp_path / "p", poses=poses)
    project_dataset(
        root, scene=SceneOptions(field=survey_path(root), geometry="local", ground="track")
    )
    project_dataset(plane, scene=SceneOptions(field=survey_path(plane), geometry="local"))
    same = []
    for a, b in zip(_frames(root), _frames(plane), strict=True):
        if a["ground"] == "track":
            ma = read_png(Dataset(root).path(a["mask_path"]))
            mb = read_png(Dataset(plane).path(b["mask_path"]))
            same.append(np.mean(ma == mb))
    assert len(same) > 20
    assert np.mean(same) >= 0.995


def test_survey_ground_needs_heights_and_uses_them(tmp_path, hilly):
    root = make_dataset(tmp_path / "s", poses=drive(), base_z=true_height)
    flat_survey = survey_path(root)  # written with alt = 0 everywhere: heights, all flat
    lines = flat_survey.read_text().splitlines()
    no_alt = tmp_path / "no_alt.csv"
    no_alt.write_text(
        "lat,lon,row\n"
        + "\n".join(",".join(line.split(",")[i] for i in (0, 1, 3)) for line in lines[1:])
        + "\n"
    )
    with pytest.raises(ProjectError, match="--ground survey needs surveyed heights"):
        project_dataset(root, scene=SceneOptions(field=no_alt, geometry="local", ground="survey"))
    # A survey with the true heights along the row and on the rows either side.
    pts = []
    for k in (-1, 0, 1):
        for a in np.arange(0.0, 30.0, 0.25):
            x, y = row_point(a, 1.25 * k)
            lla = FRAME.to_wgs84(np.array([[x, y, true_height(a, 1.25 * k)]]))[0].tolist()
            pts.append(f"{lla[0]!r},{lla[1]!r},{lla[2]!r},{k + 1}")
    surveyed = tmp_path / "heights.csv"
    surveyed.write_text("lat,lon,alt,row\n" + "\n".join(pts) + "\n")
    project_dataset(root, scene=SceneOptions(field=surveyed, geometry="local", ground="survey"))
    camera = load_camera(root / "camera" / "calib_results.txt")
    rows = _frames(root)
    for row, pose in zip(rows, drive(), strict=True):
        if pose[0] in (4.4, 9.6):
            assert row["ground"] == "survey"
            mask = read_png(Dataset(root).path(row["mask_path"]))
            # The survey here has rows 1.25 m apart around row 1: its own map's rows.
            want = march_truth(camera, pose[0], pose[1], pose[2])
            assert np.mean(mask == want) >= 0.99


def test_a_changed_ground_is_refused_without_overwrite(tmp_path):
    root = make_dataset(tmp_path / "ds", poses=drive(length=10.0), base_z=true_height)
    project_dataset(root, scene=SceneOptions(field=survey_path(root), geometry="local"))
    with pytest.raises(ProjectError, match="ground"):
        project_dataset(
            root, scene=SceneOptions(field=survey_path(root), geometry="local", ground="track")
        )
    with pytest.raises(ProjectError, match="unknown ground 'hill'"):
        project_dataset(
            root, scene=SceneOptions(field=survey_path(root), ground="hill"), overwrite=True
        )
    project_dataset(
        root,
        scene=SceneOptions(field=survey_path(root), geometry="local", ground="track"),
        overwrite=True,
    )
    # A plain re-run keeps the recorded ground.
    again = project_dataset(root)
    assert again.projected == 0
    assert Dataset(root).stage("project")["params"]["ground"] == "track"


def test_canopy_height_labels_standing_crop_and_is_recorded(tmp_path):
    root = make_dataset(tmp_path / "ds", poses=drive(length=8.0))
    flat = make_dataset(tmp_path / "flat", poses=drive(length=8.0))
    project_dataset(
        root, scene=SceneOptions(field=survey_path(root), geometry="local", canopy_height=0.3)
    )
    project_dataset(flat, scene=SceneOptions(field=survey_path(flat), geometry="local"))
    crop = [r["crop_fraction"] for r in _frames(root)]
    crop_flat = [r["crop_fraction"] for r in _frames(flat)]
    assert all(a > 1.1 * b for a, b in zip(crop, crop_flat, strict=True))
    assert Dataset(root).stage("project")["params"]["canopy_height_m"] == 0.3
    assert "canopy_height_m" not in Dataset(flat).stage("project")["params"]
    with pytest.raises(ProjectError, match="canopy"):
        project_dataset(root, scene=SceneOptions(canopy_height=0.2))
    with pytest.raises(ProjectError, match="canopy height -1"):
        project_dataset(root, scene=SceneOptions(canopy_height=-1.0), overwrite=True)


def test_views_label_on_the_project_stages_ground(tmp_path):
    from autolabel.stages.sampling import Sampling
    from autolabel.stages.views import views_dataset

    sampling = Sampling(yaw_deg=(0.0,), pitch_deg=(30.0,), fov_deg=70, width=64, height=48)
    masks = {}
    for name, extra in (("plane", {}), ("track", {"ground": "track", "canopy_height": 0.25})):
        root = make_dataset(tmp_path / name, poses=drive(length=12.0), base_z=true_height)
        project_dataset(
            root, scene=SceneOptions(field=survey_path(root), geometry="local", **extra)
        )
        views_dataset(root, sampling=sampling)
        params = Dataset(root).stage("views")["params"]
        assert params.get("ground") == extra.get("ground")
        assert params.get("canopy_height_m") == extra.get("canopy_height")
        masks[name] = [read_png(p) for p in sorted((root / "views" / "masks").rglob("*.png"))]
    assert len(masks["plane"]) == len(masks["track"]) > 20
    differ = [np.mean(a != b) for a, b in zip(masks["plane"], masks["track"], strict=True)]
    assert np.mean(differ) > 0.02
    # The views' crop grows with the standing canopy, as the project stage's masks do.
    crop = [np.mean(m == CROP) for m in masks["track"]]
    crop_plane = [np.mean(m == CROP) for m in masks["plane"]]
    assert np.mean(crop) > 1.05 * np.mean(crop_plane)


def test_evaluate_fits_the_poses_on_the_project_stages_ground(hilly):
    """A track-ground mask fitted on its own ground is its pose; on the plane it is not."""
    project_dataset(
        hilly,
        scene=SceneOptions(field=survey_path(hilly), geometry="local", ground="track"),
        overwrite=True,
    )
    geometry = DatasetGeometry.of(hilly)
    assert geometry.scene.ground == "track"
    flat = DatasetGeometry(dataclasses.replace(geometry.scene, ground="plane"))
    table = Dataset(hilly).read(FRAMES)
    poses, level = geometry.poses(table), flat.poses(table)
    rows = table.to_pylist()
    fitter = geometry.fitter()
    agree, agree_flat = [], []
    for i, (row, pose) in enumerate(zip(rows, drive(), strict=True)):
        if pose[0] not in CHECKED or row["ground"] != "track":
            continue
        assert poses[i].terrain is not None
        assert level[i].terrain is None
        mask = read_png(Dataset(hilly).path(row["mask_path"]))
        fit = geometry.fit(fitter, mask, poses[i])
        assert abs(fit.lateral) < 0.01
        assert abs(math.degrees(fit.heading)) < 0.2
        agree.append(fit.agreement)
        agree_flat.append(flat.fit(fitter, mask, level[i]).agreement)
    assert len(agree) >= 4
    assert min(agree) > 0.995
    assert np.mean(agree_flat) < np.mean(agree) - 0.005  # the plane cannot explain the hills


def test_views_row_angles_stand_the_base_on_its_terrain(tmp_path):
    """Without --attitude the track ground tilts the base to its fitted slope: the views' row
    angles are then those of the base's measured attitude, not of a level base."""
    from autolabel.stages.sampling import Sampling
    from autolabel.stages.views import views_dataset

    sampling = Sampling(yaw_deg=(-30.0, 30.0), pitch_deg=(30.0,), fov_deg=70, width=32, height=24)
    angles = {}
    for name, extra in (("level", {}), ("track", {"ground": "track"}), ("imu", {"attitude": True})):
        root = make_dataset(tmp_path / name, poses=drive(length=10.0), base_z=true_height)
        project_dataset(
            root, scene=SceneOptions(field=survey_path(root), geometry="local", **extra)
        )
        views_dataset(root, sampling=sampling)
        table = Dataset(root).read(VIEWS).to_pylist()
        ground = {r["frame_id"]: r.get("ground") for r in _frames(root)}
        on_track = [ground[r["frame_id"]] != "plane" for r in table]
        angles[name] = np.array([r["row_angle_deg"] for r in table])
        angles[name + "_kept"] = np.array(on_track)
    kept = angles["track_kept"]
    level = np.abs(angles["level"] - angles["imu"])[kept]
    track = np.abs(angles["track"] - angles["imu"])[kept]
    assert kept.sum() > 20
    assert level.mean() > 0.5  # the slopes turn the rows in the views by about a degree
    assert track.mean() < 0.25 * level.mean()
