import math

import cv2
import numpy as np
import pytest
from refine_fixtures import GREEN, HEADING, LATERAL, MOUNT, RED, ROWS, camera, frame

from autolabel.camera import load_camera
from autolabel.errors import RefineError
from autolabel.field.ground import CROP, LANE, StraightRows, planar_pose
from autolabel.label.project import label_image
from autolabel.refine.agreement import SampleGrid, agreement, candidate_labels, level_points
from autolabel.refine.cues import Cue, colour_index, otsu_threshold
from autolabel.refine.search import AT_LIMIT, REFINED, WEAK, FrameGround, SearchBox, refine_pose
from autolabel.transform import camera_mount


def patch(bgr):
    return np.full((2, 2, 3), bgr, np.uint8)


@pytest.mark.parametrize("name", ["exg", "exgr", "cive"])
def test_green_indices_rank_leaves_over_soil_and_straw(name):
    leaf, soil, straw = (
        colour_index(patch(c), name)[0, 0] for c in (GREEN, (52, 78, 112), (92, 168, 196))
    )
    assert leaf > soil
    assert leaf > straw


def test_straw_index_ranks_dark_leaves_over_bright_straw():
    dark_red_leaf, straw = (colour_index(patch(c), "straw")[0, 0] for c in (RED, (150, 200, 220)))
    assert dark_red_leaf > straw


def test_otsu_splits_two_modes():
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.normal(-1, 0.1, 500), rng.normal(2, 0.1, 300)]).astype(np.float32)
    assert -0.5 < otsu_threshold(values) < 1.5


def test_cue_parse(tmp_path):
    assert Cue.parse("learned") == Cue("learned")
    assert Cue.parse(f"masks:{tmp_path}").masks == tmp_path
    with pytest.raises(RefineError, match=r"unknown cue 'ndvi': give one of learned, exg"):
        Cue.parse("ndvi")
    with pytest.raises(RefineError, match="is not a folder of plant-mask PNGs"):
        Cue.parse(f"masks:{tmp_path / 'none'}")
    cv2.imwrite(str(tmp_path / "f1.png"), np.zeros((4, 6), np.uint8))
    with pytest.raises(RefineError, match=r"f1.png is 6x4 px but the image is 8x8"):
        Cue.parse(f"masks:{tmp_path}").mask_image("f1", (8, 8))


def test_agreement_is_a_log_likelihood_ratio_in_bits_over_a_fixed_support():
    labels = np.array(
        [[1, 1, 2, 2, 0], [2, 2, 1, 1, 0], [0, 0, 0, 0, 0], [1, 1, 0, 0, 0]], np.uint8
    )
    e = np.array([1, 1, 0, 0, 1], np.float32)
    score = agreement(labels, e)
    best = 4 * np.log2(2 * 0.98) / 5  # evidence is clipped to [0.02, 0.98]
    assert score[0] == pytest.approx(best)
    assert score[1] == pytest.approx(4 * np.log2(2 * 0.02) / 5)
    assert score[2] == 0.0  # labels that say nothing are as good as chance
    assert score[3] == pytest.approx(best / 2)  # fewer labelled pixels earn less, not more


def test_candidate_labels_match_the_projected_mask_of_the_corrected_pose():
    cam = camera(160)
    grid = SampleGrid.of(cam, 160 * 120 // 9)
    assert grid.stride == 3  # odd: block centres are pixel centres
    points = level_points(grid.rays, MOUNT)
    hit = np.isfinite(points[:, 0])
    T = planar_pose(0.0, 0.11, math.radians(-3.0))
    dy, dh = np.array([0.0, -0.07]), np.radians([0.0, 2.5])
    labels = candidate_labels(points[hit], T, ROWS, dy, dh)
    s = grid.stride
    for k in range(2):
        want = label_image(cam, T @ planar_pose(0.0, dy[k], dh[k]) @ MOUNT, ROWS)
        coarse = want[s // 2 :: s, s // 2 :: s][: grid.shape[0], : grid.shape[1]].reshape(-1)
        got = labels[k]
        same = np.mean(got == coarse[grid.index[hit]])
        assert same > 0.999
        assert {CROP, LANE} <= set(np.unique(got))


def iou(a, b):
    return np.mean([np.sum((a == k) & (b == k)) / np.sum((a == k) | (b == k)) for k in (1, 2)])


def mask_at(lateral, heading, width=480):
    return label_image(camera(width), planar_pose(0.0, lateral, heading) @ MOUNT, ROWS)


def _refine(image, lateral, heading, cue, box=None):
    grid = SampleGrid.of(camera())
    box = box or SearchBox(0.15, math.radians(4.0))
    ground = FrameGround.of(grid, MOUNT, planar_pose(0.0, lateral, heading), ROWS, box)
    return refine_pose(grid.coarse(image), grid, ground, Cue(cue), box)


@pytest.mark.parametrize("cue", ["learned", "exg", "straw"])
def test_green_crop_brings_a_perturbed_pose_back(cue):
    image, truth = frame(GREEN)
    start = (LATERAL + 0.08, HEADING - math.radians(2.5))
    fit = _refine(image, *start, cue)
    assert fit.status == REFINED
    # One frame pins the pose best where its rows are seen most (about 2 m ahead): lateral
    # and heading errors that cancel there are the least certain combination.
    assert abs(start[0] + fit.lateral - LATERAL) < 0.04
    assert abs(math.degrees(start[1] + fit.heading - HEADING)) < 1.2
    assert fit.score_after > fit.score_before
    refined = mask_at(start[0] + fit.lateral, start[1] + fit.heading)
    assert iou(mask_at(*start), truth) < 0.87
    assert iou(refined, truth) > 0.92  # 0.985 at the true pose (the far clip differs)


def test_red_leaved_crop_defeats_excess_green_but_not_the_learned_cue():
    image, truth = frame(RED)
    start = (LATERAL + 0.08, HEADING - math.radians(2.5))
    exg = _refine(image, *start, "exg")
    learned = _refine(image, *start, "learned")
    exg_error = abs(start[0] + exg.lateral - LATERAL)
    assert exg.status == AT_LIMIT or exg_error > 0.05
    assert learned.status == REFINED
    assert abs(start[0] + learned.lateral - LATERAL) < 0.04
    assert abs(math.degrees(start[1] + learned.heading - HEADING)) < 1.2
    assert iou(mask_at(start[0] + learned.lateral, start[1] + learned.heading), truth) > 0.93


def test_an_image_without_crop_is_left_alone():
    image, _ = frame(GREEN)
    grey = np.full_like(image, 110)
    fit = _refine(grey, LATERAL, HEADING, "learned")
    assert fit.status == WEAK
    assert (fit.lateral, fit.heading) == (0.0, 0.0)
    assert fit.score_after == fit.score_before


def test_straight_png_comes_back_near_its_documented_pose(shared_data):
    folder = shared_data / "sintef"
    cam = load_camera(folder / "realsense_model.xml")
    image = cv2.imread(str(folder / "straight.png"))
    mount = camera_mount([0.0, 0.033, 0.9], [0.0, math.radians(22.15), 0.0])
    rows = StraightRows(1.25, 0.49 * 1.25, 1, 5.0)
    grid = SampleGrid.of(cam)
    box = SearchBox()
    start = (0.10, math.radians(3.0))
    ground = FrameGround.of(grid, mount, planar_pose(0.0, *start), rows, box)
    fit = refine_pose(grid.coarse(image), grid, ground, Cue("learned"), box)
    assert fit.status == REFINED
    assert abs(start[0] + fit.lateral) < 0.03
    assert abs(math.degrees(start[1] + fit.heading)) < 1.5
    assert fit.score_after > fit.score_before + 0.1


def test_a_frame_on_a_hill_is_refined_on_its_terrain():
    """Painted from its mask on a crest and a cross-slope: the terrain gives the pose back,
    the plane under the base explains the image worse (the strips it draws are off the rows)."""
    from autolabel.field.ground import Ground, level_terrain, placed
    from autolabel.field.terrain import Terrain
    from autolabel.label.project import Projector

    cam = camera()
    # Rising 6 % ahead, levelling off at 3 m, 4 % up to the left; along +x of the ground frame.
    terrain = Terrain((0.0, 0.0), 0.0, (0.0, 0.06, -0.01), (0.04,), (-1.0, 8.0))
    true = placed(Ground(planar_pose(0.0, LATERAL, HEADING), ROWS), terrain, HEADING, None)
    T = true.T_ground_base @ MOUNT
    mask = Projector(cam, T).label(T, ROWS, terrain=true.terrain)
    colours = np.array([(120, 120, 120), GREEN, (60, 90, 130)], dtype=np.float64)
    noise = np.random.default_rng(5).normal(0.0, 8.0, (*mask.shape, 3))
    image = np.clip(colours[np.minimum(mask, 2)] + noise, 0, 255).astype(np.uint8)
    grid = SampleGrid.of(cam)
    box = SearchBox(0.15, math.radians(4.0))
    start = (LATERAL + 0.06, HEADING - math.radians(2.0))
    fits = {}
    for name, surface in (("terrain", terrain), ("plane", None)):
        placed_ground = placed(Ground(planar_pose(0.0, *start), ROWS), surface, start[1], None)
        tilt = planar_pose(0.0, *start).inverse() @ placed_ground.T_ground_base
        ground = FrameGround.of(
            grid,
            tilt @ MOUNT,
            planar_pose(0.0, *start),
            ROWS,
            box,
            level_terrain(placed_ground.terrain, placed_ground.T_ground_base),
        )
        fits[name] = refine_pose(grid.coarse(image), grid, ground, Cue("learned"), box)
    fit = fits["terrain"]
    assert fit.status == REFINED
    assert abs(start[0] + fit.lateral - LATERAL) < 0.02
    assert abs(math.degrees(start[1] + fit.heading - HEADING)) < 0.6
    assert fit.score_after > fits["plane"].score_after
