"""The canopy estimate's uncertainty: the held camera height's sensitivity and its part."""

import itertools
import math

import numpy as np
import pytest

from autolabel.refine.canopy_error import SYSTEMATIC, CanopyEstimate, estimate, held_sensitivity
from autolabel.refine.canopy_fit import CanopyFit
from autolabel.refine.quadratic import design
from autolabel.stages.calibrate_canopy import canopy_record


def scored(unit, score):
    """Return (3, M) scores of design `unit` at z = -1, 0, 1."""
    return np.stack([score(unit, z) for z in (-1.0, 0.0, 1.0)])


def test_the_sensitivity_is_the_conditional_maximums_slope():
    # A quadratic whose maximum over (h, w) lies at c + b z: its slope in z is b.
    c, b = np.array([0.3, -0.2]), np.array([1.7, -0.6])
    q = np.array([[2.0, 0.5], [0.5, 1.0]])

    def score(unit, z):
        d = unit - (c + b * z)
        return -np.einsum("mi,ij,mj->m", d, q, d) - 0.4 * z * z + 0.3 * z

    unit = design(2)
    np.testing.assert_allclose(held_sensitivity(unit, scored(unit, score)), b, atol=1e-9)
    # One free parameter (a row's width alone).
    one = design(1)
    got = held_sensitivity(one, scored(one, lambda u, z: -((u[:, 0] - 0.1 + 0.8 * z) ** 2)))
    np.testing.assert_allclose(got, [-0.8], atol=1e-9)


def test_without_an_interior_maximum_the_outer_designs_maxima_are_differenced():
    # A saddle in h (no maximum inside): each level's maximum is its best design point,
    # and those move with z as the peak in w does.
    def score(unit, z):
        return 0.3 * unit[:, 0] ** 2 - (unit[:, 1] - 0.5 * z) ** 2

    unit = design(2)
    got = held_sensitivity(unit, scored(unit, score))
    assert got[1] == pytest.approx(0.5, abs=0.11)  # the design's points are 0.4-0.6 apart
    assert got[0] == pytest.approx(0.0)


def test_the_camera_heights_part_is_added_in_quadrature_and_grows_with_its_std():
    jack = [np.array([0.035 + 0.002 * k, 0.62, 0.0]) for k in range(-2, 3)]
    e = estimate(np.array([0.035, 0.62, 0.0]), jack, 40, np.array([2.5, -0.5, 0.0]))
    assert e.height_se >= SYSTEMATIC[0]
    assert e.height_sigma(0.0) == e.height_se
    assert e.height_sigma(0.01) == pytest.approx(math.hypot(e.height_se, 0.025))
    assert e.width_sigma(0.01) == pytest.approx(math.hypot(e.width_se, 0.005))
    sds = [0.0, 0.005, 0.01, 0.02]
    sigmas = [e.height_sigma(s) for s in sds]
    assert all(a < b for a, b in itertools.pairwise(sigmas))


def fits(height, se, dz):
    """Mound and box fits of one drive estimate and one row."""
    e = CanopyEstimate(height, se, 0.62, 0.01, 40, height_dz=dz, width_dz=-0.4)
    row = CanopyEstimate(height + 0.08, se, 0.6, 0.01, 20, height_dz=dz + 0.5)
    fit = CanopyFit("mound", e, {3: row}, 0.30, 0.31, tuple(range(40)))
    return {"mound": fit, "box": CanopyFit("box", e, {3: row}, 0.3, 0.31, fit.used)}


def test_a_low_canopy_within_the_camera_heights_reach_is_not_significant():
    # 3.5 +- 1.0 cm is 3.5 sigma of the fit alone; the camera held to +-1 cm moves it 2.5 cm.
    alone = canopy_record(fits(0.035, 0.01, 2.5), 0.6125, camera_sd=0.0)
    held = canopy_record(fits(0.035, 0.01, 2.5), 0.6125, camera_sd=0.01)
    assert alone["canopy_significant"] == ["canopy_height_m"]
    assert held["canopy_significant"] == []
    assert held["labeller"]["significant"] == []
    assert held["camera_height_sd_m"] == 0.01
    assert held["canopy_height_uncertainty_m"] == pytest.approx(math.hypot(0.01, 0.025), abs=1e-4)
    assert held["canopy_height_uncertainty_fit_m"] == alone["canopy_height_uncertainty_m"]
    assert held["canopy_height_per_camera_height"] == 2.5
    assert held["canopy_height_uncertainty_camera_m"] == 0.025
    assert held["crop_width_uncertainty_camera_m"] == 0.004
    rows = held["canopy_rows"]
    assert rows["canopy_height_uncertainty_camera_m"] == [0.03]
    # A row and the drive move together with the camera height: only their sensitivities'
    # difference (0.5 cm per cm) counts against a row's own height (8 cm off here).
    assert held["labeller"]["rows"]["own_height"] == [3]
    looser = canopy_record(fits(0.035, 0.01, 2.5), 0.6125, camera_sd=0.05)
    assert looser["labeller"]["rows"]["own_height"] == []
