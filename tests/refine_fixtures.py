"""Synthetic frames for the refinement tests: straight rows rendered through a fisheye.

The mount and the pose have non-zero values on every axis; the scene's plants may be any
colour (a red-leaved crop defeats excess green).
"""

import math
from functools import cache

import numpy as np

from autolabel.camera.ocam import OcamCamera
from autolabel.field.ground import StraightRows
from autolabel.synth.render import Renderer
from autolabel.synth.scene import FieldScene
from autolabel.transform import Rigid, camera_mount

XYZ = (0.3, 0.05, 1.0)
RPY_DEG = (1.0, 22.5, -2.0)
MOUNT = camera_mount(XYZ, np.radians(RPY_DEG))
ROWS = StraightRows(1.25, 0.6125, 1, 5.0)
GREEN = (40.0, 150.0, 70.0)
RED = (60.0, 40.0, 150.0)
LATERAL, HEADING = 0.07, math.radians(2.0)
"""The true row-relative pose of the base in `frame`."""


@cache
def camera(width: int = 480) -> OcamCamera:
    return OcamCamera.fit_equidistant(width, width * 3 // 4, 190.0)


@cache
def scene(plant=GREEN) -> FieldScene:
    return FieldScene(radius=math.inf, plant_bgr=plant, seed=3)


def base_pose(along: float, lateral: float, heading: float, plant=GREEN) -> Rigid:
    """T_field_base of a base at a row-relative pose of the straight scene."""
    s = scene(plant)
    x, y = s.to_field(np.array(along), np.array(lateral))
    return Rigid.from_xyz_rpy([float(x), float(y), 0.0], [0.0, 0.0, s.heading + heading])


@cache
def renderer(plant=GREEN, width: int = 480) -> Renderer:
    return Renderer(scene(plant), camera(width))


def frame(plant=GREEN, along=5.0, lateral=LATERAL, heading=HEADING, mount=MOUNT, width=480):
    """Return the BGR image and true mask of the base at a row-relative pose."""
    T_field_base = base_pose(along, lateral, heading, plant)
    r = renderer(plant, width)
    T = T_field_base @ mount
    return r.render(T), r.truth(T, T_field_base, ROWS.rows_each_side, ROWS.extent)
