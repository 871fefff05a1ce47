"""The mount search on a terrain: its rays meet the surface the frame's ground gives.

A terrain that is the plane must give the plane's labels for every candidate mount, and a
sloped terrain the labels a camera tilted against the plane gives (the same geometry seen from
the other side), so the terrain path cannot drift from the plane path by a frame or a sign.
"""

import math

import numpy as np
from refine_fixtures import ROWS, RPY_DEG, XYZ, camera

from autolabel.field.ground import planar_pose
from autolabel.field.terrain import Terrain
from autolabel.refine.agreement import SampleGrid
from autolabel.refine.calibrate import CalibrationFrame, _Problem, corrected_mount
from autolabel.refine.cues import Cue
from autolabel.transform import Rigid

BOX = (math.radians(2.0), math.radians(2.0), math.radians(2.0), 0.05, 0.05)
DELTAS = [np.zeros(5), np.array([0.01, -0.02, 0.015, 0.03, -0.02])]


def _problem(frame):
    grid = SampleGrid.of(camera(160), 4000)
    image = np.zeros((*grid.shape, 3), np.uint8)
    xyz, rpy = XYZ, np.radians(RPY_DEG)
    mount = lambda d: corrected_mount(xyz, rpy, d)  # noqa: E731
    free = (True, True, True, True, False)
    return grid, _Problem(grid, [frame(image)], mount, BOX, free, Cue(), margin=0.05)


def _labels(problem, grid):
    return problem._labels(0, grid.rays, grid.index, DELTAS, problem.labellers[0])


def test_a_flat_terrain_labels_as_the_plane():
    T = planar_pose(0.3, 0.07, math.radians(2.0))
    plane = Terrain((0.3, 0.07), 0.4, (0.0,), (0.0,), (-50.0, 50.0), "plane")
    grid, a = _problem(lambda im: CalibrationFrame(im, Rigid(), T, ROWS))
    _, b = _problem(lambda im: CalibrationFrame(im, Rigid(), T, ROWS, terrain=plane))
    assert np.array_equal(a.pixels[0], b.pixels[0])
    la, lb = _labels(a, grid), _labels(b, grid)
    assert np.mean(la != lb) < 1e-4  # float32 ray-plane division against Newton, at edges


def test_a_sloped_terrain_labels_as_a_camera_pitched_against_the_plane():
    """Ground rising 4 % ahead under a level base = a level ground under a base pitched 4 % nose
    down about its foot (the rows then lie on the slope; their x spacing shrinks by cos)."""
    slope = 0.04
    T = planar_pose(0.0, 0.07, 0.0)
    up = Terrain((0.0, 0.07), 0.0, (0.0, slope), (0.0,), (-50.0, 50.0), "plane")
    pitched = Rigid.from_xyz_rpy([0, 0, 0], [0.0, math.atan(slope), 0.0])
    grid, a = _problem(lambda im: CalibrationFrame(im, Rigid(), T, ROWS, terrain=up))
    _, b = _problem(lambda im: CalibrationFrame(im, pitched, T, ROWS))
    la, lb = _labels(a, grid), _labels(b, grid)
    # The rows run along x: lateral positions agree exactly, along-row ones by cos(2.3 deg),
    # which moves only the look-ahead's far end.
    assert np.mean(la != lb) < 0.01
    flat = _problem(lambda im: CalibrationFrame(im, Rigid(), T, ROWS))
    assert np.mean(_labels(flat[1], grid) != la) > 3 * np.mean(la != lb)
