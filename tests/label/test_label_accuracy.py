"""How far the masks' edges lie from the exact ones, in pixels (issue 27's accuracy claim).

"Exact for straight rows, within 0.5 px for the curved map." Measured per pixel: where a
mask's label differs from the exact one, some point within 0.5 px of the pixel's centre
must carry the mask's label exactly (the true edge passes within half a pixel of it).

- The ground labels of the curved map are exactly its polygons' (shapely's `contains`,
  `tests/field/test_crossing.py`, `tests/field/test_maplabel.py`); against the true arc the
  survey's polyline stands for, they are within 0.5 px here (640x480 fisheye, r = 15 m,
  survey points 0.25 m apart: 0.25 px at worst; 0.66 px at 1920x1200 — the polyline's
  0.5 mm sagitta, a property of the survey's spacing, not of the labeller).
- A standing canopy (`autolabel.label.canopy`): exact for straight rows (one division per
  ray) and for the curved map (each ray's straight ground track against the crop polygons'
  edges); the 12 samples per ray the curved map had before miss the edge by more than 0.5 px.
"""

import math

import numpy as np
import pytest
from field_synth import FRAME, arc_xy, centreline

from autolabel.camera.base import pixel_grid
from autolabel.camera.ocam import OcamCamera
from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import CROP, LANE, StraightRows, planar_pose
from autolabel.label.project import label_image, projector_for
from autolabel.transform import camera_mount, rot_z

RADIUS, CENTRE, SPACING, WIDTH = 15.0, np.array([5.0, 40.0]), 1.25, 0.6
ARC = FieldMap.build(
    [centreline(1, arc_xy(RADIUS, 1.6, tuple(CENTRE)))],
    FRAME,
    lane_spacing=SPACING,
    crop_width=WIDTH,
)
ROWS = StraightRows(SPACING, WIDTH, 1, 5.0)
MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.0, 0.0]))
CIRCLE = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)


def on_the_arc():
    """A base on the surveyed arc, heading along it, and its curved-map ground."""
    phi = -np.pi / 2 + 0.8
    base = CENTRE + RADIUS * np.array([np.cos(phi), np.sin(phi)])
    return base, ARC.ground(*base, phi + np.pi / 2, geometry="map", extent=5.0)


def rays_of(camera, T, uv):
    """Ground-frame float64 rays of pixels (N, 2), and the camera's position."""
    return camera.pixel_to_ray(uv) @ T.rotation.T, T.translation


def true_arc_labels(camera, T, uv, base, yaw):
    """Labels of the true arc's rows (annuli of every row the map holds) at pixels (N, 2)."""
    d, o = rays_of(camera, T, uv)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.nan)
    gx, gy = o[0] + t * d[:, 0], o[1] + t * d[:, 1]
    r = np.hypot(gx + base[0] - CENTRE[0], gy + base[1] - CENTRE[1])
    radii = RADIUS - SPACING * np.array([-1.0, 0.0, 1.0])
    crop = (np.abs(r[:, None] - radii[None]) <= WIDTH / 2).any(1)
    lane = (r >= radii.min() + WIDTH / 2) & (r <= radii.max() - WIDTH / 2) & ~crop
    ahead = math.cos(yaw) * gx + math.sin(yaw) * gy
    out = np.where(crop, CROP, np.where(lane, LANE, 0)).astype(np.uint8)
    return out, ahead


def marched_canopy(camera, T, uv, labeller, height, steps):
    """The canopy's definition, marched: the first crop of `steps` along each ray's layer."""
    d, o = rays_of(camera, T, uv)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_g = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.nan)
        t_top = np.where(d[:, 2] < 0, -(o[2] - height) / d[:, 2], np.nan)
    end = np.minimum(t_g, t_top + 20.0)
    out = labeller.label(np.column_stack([o[0] + t_g * d[:, 0], o[1] + t_g * d[:, 1]]))
    open_ = np.flatnonzero(np.isfinite(t_top))  # rays not yet in a crop volume
    for k in range(steps + 1):
        if not open_.size:
            break
        t = t_top[open_] + (end[open_] - t_top[open_]) * (k / steps)
        p = np.column_stack([o[0] + t * d[open_, 0], o[1] + t * d[open_, 1]])
        crop = labeller.label(p) == CROP
        out[open_[crop]] = CROP
        open_ = open_[~crop]
    return out


def far_from_the_edge(uv, got, exact_at, radius=0.5):
    """Pixels (of `uv`) whose label `got` no point within `radius` px has exactly."""
    found = np.zeros(len(uv), np.bool_)
    for r in np.linspace(radius / 4, radius, 4):
        ring = np.column_stack([r * np.cos(CIRCLE), r * np.sin(CIRCLE)])
        near = exact_at((uv[:, None, :] + ring[None]).reshape(-1, 2)).reshape(len(uv), len(CIRCLE))
        found |= (near == got[:, None]).any(1)
    return ~found


def test_the_curved_maps_ground_labels_are_within_half_a_pixel_of_the_true_arc():
    camera = OcamCamera.fit_equidistant(640, 480, 190.0)
    base, ground = on_the_arc()
    yaw = math.atan2(ground.T_ground_base.rotation[1, 0], ground.T_ground_base.rotation[0, 0])
    T = ground.T_ground_base @ MOUNT
    mask = label_image(camera, T, ground.labeller).reshape(-1)
    uv = pixel_grid(camera.width, camera.height)
    truth, ahead = true_arc_labels(camera, T, uv, base, yaw)
    inside = (ahead > 0.05) & (ahead < 4.95)  # the look-ahead's ends are the clip's, not edges
    wrong = np.flatnonzero(inside & (mask != truth))
    assert 10 < len(wrong) < 1e-3 * inside.sum()  # the polyline's sagitta shows, but only there
    far = far_from_the_edge(
        uv[wrong], mask[wrong], lambda p: true_arc_labels(camera, T, p, base, yaw)[0]
    )
    assert not far.any()
    # The check can fail: within a twentieth of a pixel, the sagitta's pixels are not.
    exact = lambda p: true_arc_labels(camera, T, p, base, yaw)[0]  # noqa: E731
    assert far_from_the_edge(uv[wrong], mask[wrong], exact, 0.05).any()


def canopy_misses(camera, T, labeller, height):
    """Pixels of the projector's canopy mask that lie over 0.5 px from the marched edge."""
    r = T.rotation
    level = rot_z(-float(np.arctan2(r[1, 2], r[0, 2]))) @ r
    mask = projector_for(camera, level).label(T, labeller, canopy=height).reshape(-1)
    uv = pixel_grid(camera.width, camera.height)
    coarse = marched_canopy(camera, T, uv, labeller, height, 400)
    wrong = np.flatnonzero(coarse != mask)
    fine = marched_canopy(camera, T, uv[wrong], labeller, height, 4000)
    wrong = wrong[fine != mask[wrong]]
    far = far_from_the_edge(
        uv[wrong], mask[wrong], lambda p: marched_canopy(camera, T, p, labeller, height, 4000)
    )
    return wrong, far


def test_a_canopy_over_straight_rows_is_exact():
    camera = OcamCamera.fit_equidistant(320, 240, 190.0)
    T = planar_pose(0.0, 0.1, 0.05) @ MOUNT
    wrong, _ = canopy_misses(camera, T, ROWS, 0.3)
    assert len(wrong) == 0


class Sampled:
    """A labeller behind the plain protocol: the canopy is sampled along each ray's stretch."""

    def __init__(self, labeller):
        self.label = labeller.label


@pytest.mark.parametrize("resolution", [0.01, None], ids=["raster", "shapely"])
def test_a_canopy_over_the_curved_map_is_within_half_a_pixel(resolution):
    camera = OcamCamera.fit_equidistant(320, 240, 190.0)
    base, _ = on_the_arc()
    ground = ARC.ground(*base, 0.8, geometry="map", extent=5.0, resolution=resolution)
    T = ground.T_ground_base @ MOUNT
    wrong, far = canopy_misses(camera, T, ground.labeller, 0.3)
    assert not far.any()
    assert len(wrong) < 1e-3 * camera.width * camera.height  # few differ from the march at all
    flat = label_image(camera, T, ground.labeller)
    standing = projector_for(camera, T.rotation).label(T, ground.labeller, canopy=0.3)
    assert np.count_nonzero(standing == CROP) > 1.15 * np.count_nonzero(flat == CROP)
    # The check can fail: the 12 samples a ray the labeller had before miss the edge.
    if resolution is not None:
        _, far = canopy_misses(camera, T, Sampled(ground.labeller), 0.3)
        assert far.any()
