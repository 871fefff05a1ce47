import numpy as np
import pytest

from autolabel.field.ground import BACKGROUND, CROP, LANE, StraightRows


def test_straight_rows_stripes():
    rows = StraightRows(lane_spacing=1.25, crop_width=0.5, rows_each_side=1, extent=5.0)
    y = np.array([0.0, 0.24, 0.26, 0.6, 0.99, 1.01, 1.25, 1.49, 1.51, -0.6, -1.25, -1.6])
    want = [CROP, CROP, LANE, LANE, LANE, CROP, CROP, CROP, BACKGROUND, LANE, CROP, BACKGROUND]
    xy = np.stack([np.full_like(y, 2.0), y], axis=1)
    np.testing.assert_array_equal(rows.label(xy), want)


def test_straight_rows_extent_and_nan():
    rows = StraightRows(1.25, 0.5, 1, extent=5.0)
    xy = np.array([[-0.01, 0.0], [0.0, 0.0], [5.0, 0.0], [5.01, 0.0], [np.nan, 0.0], [2.0, np.nan]])
    np.testing.assert_array_equal(rows.label(xy), [0, 1, 1, 0, 0, 0])


def test_zero_rows_each_side_has_no_lanes():
    rows = StraightRows(1.25, 0.5, 0, extent=5.0)
    xy = np.array([[1.0, 0.0], [1.0, 0.5], [1.0, 1.25]])
    np.testing.assert_array_equal(rows.label(xy), [CROP, BACKGROUND, BACKGROUND])


@pytest.mark.parametrize(
    ("spacing", "width", "extent"), [(1.0, 1.0, 5), (1.0, 0.0, 5), (1.0, 0.5, 0)]
)
def test_bad_geometry(spacing, width, extent):
    with pytest.raises(ValueError, match="must be"):
        StraightRows(spacing, width, 1, extent)
