"""Canopy heights per field row: masks against an independent ray march, records, staleness."""

import math

import numpy as np
import pytest
import shapely
from field_synth import FRAME, arc_xy, centreline
from projection_fixtures import make_dataset, survey_path

from autolabel.camera.base import pixel_grid
from autolabel.camera.ocam import OcamCamera
from autolabel.dataset import Dataset, read_png
from autolabel.errors import ProjectError
from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import CROP, LANE, StraightRows
from autolabel.field.terrain import Terrain
from autolabel.label.canopy import Layer
from autolabel.label.project import Projector
from autolabel.label.rowheights import frame_layer, row_heights, straight_row_ids
from autolabel.stages.project import project_dataset
from autolabel.stages.scene import SceneOptions
from autolabel.transform import Rigid, camera_mount

MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.0, 0.0]))
ROWS = StraightRows(1.25, 0.6, 1, 5.0)
CAMERA = OcamCamera.fit_equidistant(160, 120, 190.0)
HILL = Terrain((0.0, 0.1), 0.0, (0.0, 0.06, -0.015, 0.001), (0.03, 0.005), (-1.0, 6.0))
ARC = FieldMap.build(
    [centreline(1, arc_xy(15.0, 1.6, (5.0, 40.0)))], FRAME, lane_spacing=1.25, crop_width=0.6
)


def rays_of(T):
    rays = CAMERA.pixel_to_ray(pixel_grid(CAMERA.width, CAMERA.height)) @ T.rotation.T
    return rays, T.translation


def march(T, terrain, crop_row, label, height, top, step=0.004, reach=14.0):
    """Labels by marching float64 rays: the first crop row volume met, else the ground's label.

    `crop_row(x, y)`: the crop row (an id, or a large sentinel for none) under ground points;
    `label(x, y)`: their ground labels, and whether that row is labelled (`label == CROP`);
    `height(rows)`: each row's canopy height, none above `top` (points higher over the
    ground can meet nothing, so only the others are looked up).
    """
    rays, o = rays_of(T)
    out = np.zeros(len(rays), np.uint8)
    open_ = np.isfinite(rays[:, 0]) & (rays[:, 2] < 0.25)
    for k in range(1, int(reach / step)):
        idx = np.flatnonzero(open_)
        if not idx.size:
            break
        p = o + (k * step) * rays[idx]
        g = np.zeros(len(p)) if terrain is None else terrain.height_at(p[:, 0], p[:, 1])
        above = p[:, 2] - g
        low = np.flatnonzero(above <= top)
        idx, p, above = idx[low], p[low], above[low]
        row = crop_row(p[:, 0], p[:, 1])
        inside = (row != NONE) & (above >= 0) & (above <= height(row))
        under = above < 0
        ids = label(p[:, 0], p[:, 1])
        out[idx[inside]] = np.where(ids[inside] == CROP, CROP, 0)
        out[idx[under & ~inside]] = ids[under & ~inside]
        open_[idx[inside | under]] = False
    return out.reshape(CAMERA.height, CAMERA.width)


NONE = 1 << 30
PHI = -np.pi / 2 + 0.8
BASE = np.array([5.0, 40.0]) + 15.0 * np.array([np.cos(PHI), np.sin(PHI)])
"""A base on the arc's surveyed row, heading along it (yaw PHI + pi / 2)."""
SURVEYED = next(r.id for r in ARC.rows if r.surveyed)
LEFT = next(r.id for r in ARC.rows if not r.surveyed)
HEIGHTS = {SURVEYED: 0.35, LEFT: 0.05}
"""Two rows of their own heights; the third stands the single height, 0.2 m."""


def on_the_arc(heights=HEIGHTS, height=0.2):
    """The base's yaw, its curved-map ground, camera pose and the frame's canopy layer."""
    yaw = PHI + np.pi / 2
    ground = ARC.ground(*BASE, yaw, geometry="map", extent=5.0)
    layer = frame_layer(ARC, ground, (*BASE, yaw), height, tuple(heights.items()), 2.0)
    return yaw, ground, ground.T_ground_base @ MOUNT, layer


@pytest.mark.parametrize("terrain", [None, HILL], ids=["plane", "hill"])
def test_straight_rows_of_two_heights_match_the_march(terrain):
    T = Rigid.from_xyz_rpy([0.0, 0.15, 0.0], [0.02, -0.01, math.radians(5.0)]) @ MOUNT
    layer = Layer(0.15, (0.05, 0.35, 0.15))  # rows -1, 0, 1; the field's others 0.15
    s, half = ROWS.lane_spacing, 0.5 * ROWS.crop_width

    def crop_row(x, y):
        m = np.rint(y / s)
        return np.where(np.abs(y - m * s) <= half, m, NONE).astype(np.int64)

    def label(x, y):
        return ROWS.label(np.column_stack([x, y]))

    def height(m):
        return np.select([m == -1, m == 0], [0.05, 0.35], 0.15)

    projector = Projector(CAMERA, MOUNT)
    mask = projector.label(T, ROWS, terrain=terrain, canopy=layer)
    want = march(T, terrain, crop_row, label, height, top=0.35)
    assert np.mean(mask == want) >= 0.997
    # Each row's own height shows: neither single height gives these labels.
    for single in (0.05, 0.15, 0.35):
        other = projector.label(T, ROWS, terrain=terrain, canopy=single)
        assert np.mean(other == want) < np.mean(mask == want) - 0.005
    assert np.count_nonzero(want == LANE) > 300


@pytest.mark.parametrize("terrain", [None, HILL], ids=["plane", "hill"])
def test_curved_map_rows_of_two_heights_match_the_march(terrain):
    _, ground, T, layer = on_the_arc()
    base, heights = BASE, HEIGHTS
    assert isinstance(layer, Layer)
    assert sorted(layer.rows) == [0.05, 0.2, 0.35]  # the three rows the labeller holds
    crops = [g for g in ARC.regions if g.label == CROP]

    def crop_row(x, y):
        # Volumes stand only where the labeller labels crop (its look-ahead's rows).
        out = np.full(len(x), NONE, np.int64)
        crop = np.flatnonzero(label(x, y) == CROP)
        for g in crops:
            out[crop[shapely.contains_xy(g.polygon, x[crop] + base[0], y[crop] + base[1])]] = (
                g.rows[0]
            )
        return out

    def label(x, y):
        return ground.labeller.label(np.column_stack([x, y]))

    def height(rows):
        return np.array([heights.get(int(r), 0.2) for r in rows])

    projector = Projector(CAMERA, MOUNT)
    mask = projector.label(T, ground.labeller, terrain=terrain, canopy=layer)
    want = march(T, terrain, crop_row, label, height, top=0.35)
    assert np.mean(mask == want) >= 0.997
    for single in (0.05, 0.2, 0.35):
        other = projector.label(T, ground.labeller, terrain=terrain, canopy=single)
        assert np.mean(other == want) < np.mean(mask == want) - 0.002


def test_straight_rows_are_named_as_the_map_names_them():
    ids = straight_row_ids(ARC, (*BASE, PHI + np.pi / 2), 1, 2.0)
    assert ids[1] == SURVEYED
    # Row +1 lies left of the direction of travel: nearer the arc's centre (it turns left).
    left = ARC.row(ids[2]).line
    d_left = np.hypot(*(left - [5.0, 40.0]).T).mean()
    d_right = np.hypot(*(ARC.row(ids[0]).line - [5.0, 40.0]).T).mean()
    assert d_left < 15.0 < d_right
    # Turned round, the same rows swap sides.
    assert straight_row_ids(ARC, (*BASE, PHI - np.pi / 2), 1, 2.0) == ids[::-1]


def test_row_heights_tables_are_checked():
    assert row_heights({"3": 0.25, 1: 0}, "x") == ((1, 0.0), (3, 0.25))
    assert row_heights("3=0.25, 1=0", "x") == ((1, 0.0), (3, 0.25))
    assert row_heights(None, "x") == ()
    bad_tables = (
        ({"a": 1}, "row id 'a'"),
        ({"2": -1}, "give 0 or more"),
        (3, "a table"),
        ("3:0.2", "ROW=M pairs"),
        ("3=tall", "'tall' is not a number"),
    )
    for bad, msg in bad_tables:
        with pytest.raises(ValueError, match=msg):
            row_heights(bad, "[field] canopy_heights")


def test_per_row_heights_are_recorded_and_make_masks_stale(tmp_path):
    root = make_dataset(tmp_path / "ds")
    field = survey_path(root)
    scene = SceneOptions(field=field, geometry="local", canopy_height=0.1)
    project_dataset(root, scene=scene)
    before = {p.name: read_png(p) for p in sorted((root / "masks").rglob("*.png"))}
    tall = SceneOptions(field=field, geometry="local", canopy_height=0.1, canopy_heights={0: 0.3})
    with pytest.raises(ProjectError, match="canopy"):
        project_dataset(root, scene=tall)
    project_dataset(root, scene=tall, overwrite=True)
    params = Dataset(root).stage("project")["params"]
    assert params["canopy_heights_m"] == {"0": 0.3}
    assert params["canopy_height_m"] == 0.1
    after = {p.name: read_png(p) for p in sorted((root / "masks").rglob("*.png"))}
    assert before.keys() == after.keys()
    grown = [
        np.count_nonzero(after[k] == CROP) > np.count_nonzero(before[k] == CROP) for k in after
    ]
    assert all(grown)
    # A plain re-run keeps the recorded heights; a bad table is a one-line error.
    assert project_dataset(root).projected == 0
    with pytest.raises(ProjectError, match="row 0: height -1"):
        project_dataset(root, scene=SceneOptions(canopy_heights={0: -1.0}), overwrite=True)


def test_the_command_line_takes_heights_per_row(tmp_path):
    from click.testing import CliRunner

    from autolabel.cli import main

    root = make_dataset(tmp_path / "ds")
    args = ["project", str(root), "--field", str(survey_path(root)), "--geometry", "local"]
    result = CliRunner().invoke(main, [*args, "--canopy-heights", "0=0.2", "-q"])
    assert result.exit_code == 0, result.output
    assert Dataset(root).stage("project")["params"]["canopy_heights_m"] == {"0": 0.2}
    bad = CliRunner().invoke(main, [*args, "--canopy-heights", "0=-2", "--overwrite"])
    assert bad.exit_code == 2
    assert "--canopy-heights" in bad.output
    assert "row 0: height -2.0 m: give 0 or more" in bad.output
    assert "Traceback" not in bad.output
    # A row the map does not have (a typo) is an error, not a height that labels nothing.
    typo = CliRunner().invoke(main, [*args, "--canopy-heights", "40=0.2", "--overwrite"])
    assert typo.exit_code == 1, typo.output
    assert "row 40 is not a row of" in typo.output
    assert "Traceback" not in typo.output


def test_views_label_with_the_recorded_heights_per_row(tmp_path):
    from autolabel.stages.sampling import Sampling
    from autolabel.stages.views import views_dataset

    sampling = Sampling(yaw_deg=(0.0,), pitch_deg=(30.0,), fov_deg=70, width=64, height=48)
    crop = {}
    for name, rows in (("single", None), ("per_row", {0: 0.35})):
        root = make_dataset(tmp_path / name)
        scene = SceneOptions(
            field=survey_path(root), geometry="local", canopy_height=0.05, canopy_heights=rows
        )
        project_dataset(root, scene=scene)
        views_dataset(root, sampling=sampling)
        params = Dataset(root).stage("views")["params"]
        assert params.get("canopy_heights_m") == (None if rows is None else {"0": 0.35})
        masks = [read_png(p) for p in sorted((root / "views" / "masks").rglob("*.png"))]
        crop[name] = [np.mean(m == CROP) for m in masks]
    assert len(crop["single"]) == len(crop["per_row"]) >= 3
    # The surveyed row (id 0, under the robot) stands taller: the views see more crop.
    assert np.mean(crop["per_row"]) > 1.05 * np.mean(crop["single"])


def test_a_shifted_labellers_canopy_is_the_labellers_from_a_moved_camera():
    """The ignore band's shifted labellers get the exact canopy, and each row's height."""
    from autolabel.field.ground import Shifted

    _, ground, T, layer = on_the_arc({SURVEYED: 0.3}, 0.1)
    projector = Projector(CAMERA, MOUNT)
    d = (0.04, -0.03)
    moved = Rigid.from_xyz_rpy([*d, 0.0], [0.0, 0.0, 0.0]) @ T
    for canopy in (0.3, layer):
        shifted = projector.label(T, Shifted(ground.labeller, *d), canopy=canopy)
        np.testing.assert_array_equal(
            shifted, projector.label(moved, ground.labeller, canopy=canopy)
        )
    rows = Layer(0.1, (0.05, 0.3, 0.1))
    shifted = projector.label(T, Shifted(ROWS, *d), canopy=rows)
    np.testing.assert_array_equal(shifted, projector.label(moved, ROWS, canopy=rows))


def marched_rows(T, uv, volume, steps):
    """Labels of pixels (N, 2) by marching the layer under the tallest row's top in `steps`.

    `volume(x, y, above)`: for ground-frame points at `above` m over the plane, the label of
    the row volume holding them (CROP, or 0 for a row not labelled) or -1 (none); the ground
    point's label otherwise (`volume` at above = -1 gives it).
    """
    d = CAMERA.pixel_to_ray(uv) @ T.rotation.T
    o = T.translation
    with np.errstate(invalid="ignore", divide="ignore"):
        t_g = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.nan)
        t_top = np.where(d[:, 2] < 0, -(o[2] - 0.35) / d[:, 2], np.nan)
    end = np.minimum(t_g, t_top + 20.0)
    out = volume(o[0] + t_g * d[:, 0], o[1] + t_g * d[:, 1], np.full(len(uv), -1.0))
    open_ = np.flatnonzero(np.isfinite(t_top))  # rays not yet in a row volume
    for k in range(steps + 1):
        if not open_.size:
            break
        t = t_top[open_] + (end[open_] - t_top[open_]) * (k / steps)
        p = o + t[:, None] * d[open_]
        got = volume(p[:, 0], p[:, 1], p[:, 2])
        out[open_[got >= 0]] = got[got >= 0]
        open_ = open_[got < 0]
    return out.astype(np.uint8)


def row_misses(T, labeller, layer, volume, sample=None):
    """Pixels of the mask over 0.5 px from the marched edge (as test_label_accuracy's).

    `sample`: march finely only about that many of the pixels the coarse march finds wrong
    (spread over them), for a check that some are far (each costs thousands of steps).
    """
    from test_label_accuracy import far_from_the_edge

    mask = Projector(CAMERA, MOUNT).label(T, labeller, canopy=layer).reshape(-1)
    uv = pixel_grid(CAMERA.width, CAMERA.height)
    wrong = np.flatnonzero(marched_rows(T, uv, volume, 400) != mask)
    if sample is not None:
        wrong = wrong[:: max(1, len(wrong) // sample)]
    wrong = wrong[marched_rows(T, uv[wrong], volume, 4000) != mask[wrong]]
    far = far_from_the_edge(uv[wrong], mask[wrong], lambda p: marched_rows(T, p, volume, 4000))
    return mask, wrong, far


def test_straight_rows_of_differing_heights_are_within_half_a_pixel():
    T = Rigid.from_xyz_rpy([0.0, 0.15, 0.0], [0.0, 0.0, math.radians(5.0)]) @ MOUNT
    layer = Layer(0.15, (0.05, 0.35, 0.15))
    s, half = ROWS.lane_spacing, 0.5 * ROWS.crop_width

    def volume(x, y, above):
        ground = ROWS.label(np.column_stack([x, y])).astype(np.int64)
        m = np.rint(y / s)
        h = np.select([m == -1, m == 0], [0.05, 0.35], 0.15)
        inside = (np.abs(y - m * s) <= half) & (above >= 0) & (above <= h)
        labelled = (np.abs(m) <= 1) & (x >= 0) & (x <= ROWS.extent)
        out = np.where(inside, np.where(labelled, CROP, 0), -1)
        return np.where(above < 0, ground, out)

    mask, wrong, far = row_misses(T, ROWS, layer, volume)
    assert not far.any()
    assert len(wrong) < 1e-3 * len(mask)
    # The check can fail: one height for every row misses the edges by more than 0.5 px.
    assert row_misses(T, ROWS, 0.15, volume, sample=100)[2].any()


def test_curved_map_rows_of_differing_heights_are_within_half_a_pixel():
    _, ground, T, layer = on_the_arc()
    base, heights = BASE, HEIGHTS
    crops = [g for g in ARC.regions if g.label == CROP]

    def volume(x, y, above):
        ground_ids = ground.labeller.label(np.column_stack([x, y])).astype(np.int64)
        h = np.full(len(x), -1.0)
        maybe = np.flatnonzero((ground_ids == CROP) & (above >= 0))  # h matters only there
        for g in crops:
            within = shapely.contains_xy(g.polygon, x[maybe] + base[0], y[maybe] + base[1])
            h[maybe[within]] = heights.get(g.rows[0], 0.2)
        inside = (ground_ids == CROP) & (above >= 0) & (above <= h)
        return np.where(above < 0, ground_ids, np.where(inside, CROP, -1))

    mask, wrong, far = row_misses(T, ground.labeller, layer, volume)
    assert not far.any()
    assert len(wrong) < 1e-3 * len(mask)
    assert row_misses(T, ground.labeller, 0.2, volume, sample=100)[2].any()


def test_run_takes_heights_per_row_from_the_pipeline_table(tmp_path):
    """`[pipeline.project] canopy-heights` reaches the project stage through `autolabel run`."""
    from click.testing import CliRunner

    from autolabel.cli import main
    from autolabel.stages.scene import Scene, followed
    from autolabel.synth.record import SynthConfig, write_synthetic

    rec = write_synthetic(tmp_path / "synth", SynthConfig(frames=3, width=160, height=120))
    ds = tmp_path / "ds"
    args = ["run", str(rec.rig), str(rec.recording), "-o", str(ds), "-q", "-j", "1"]
    first = tmp_path / "first.toml"
    first.write_text('[pipeline]\nstages = ["extract", "fieldmap"]\n')
    assert CliRunner().invoke(main, [*args, "--options", str(first)]).exit_code == 0
    scene = Scene.resolve(ds, follows=followed(Dataset(ds), project=False), error=ProjectError)
    row = scene.fmap.row_ids[0]
    options = tmp_path / "options.toml"
    options.write_text(
        '[pipeline]\nstages = ["extract", "fieldmap", "project"]\n'
        f"[pipeline.project]\ncanopy-heights = {{ {row} = 0.2 }}\n"
    )
    result = CliRunner().invoke(main, [*args, "--options", str(options)])
    assert result.exit_code == 0, result.output
    assert Dataset(ds).stage("project")["params"]["canopy_heights_m"] == {str(row): 0.2}
