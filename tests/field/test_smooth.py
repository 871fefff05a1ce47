"""Survey smoothing: shapes kept, point noise averaged out, recorded with the map."""

import json

import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from field_synth import FRAME, arc_xy, centreline, make_dataset, write_csv

from autolabel.cli import main
from autolabel.dataset import Dataset
from autolabel.errors import FieldMapError
from autolabel.field.fieldmap import FieldMap
from autolabel.field.io import read_geojson, write_geojson
from autolabel.field.smooth import smooth_line

RADIUS, CENTRE = 15.0, np.array([5.0, 40.0])


def arc(step=0.25, length=20.0):
    phi = -np.pi / 2 + np.arange(0.0, length + 1e-9, step) / RADIUS
    return CENTRE + RADIUS * np.stack([np.cos(phi), np.sin(phi)], axis=1)


def off_arc(xy):
    """Signed distance (m) of points from the arc's circle."""
    return np.hypot(*(xy - CENTRE).T) - RADIUS


def loess_reference(xy, half):
    """One weighted quadratic fit per point (numpy's polyfit), as the module describes it."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    out = xy.copy()
    for i in range(len(xy)):
        t = s - s[i]
        w = np.clip(1.0 - (np.abs(t) / half) ** 3, 0.0, None) ** 3
        keep = w > 0
        for j in range(2):
            coef = np.polyfit(t[keep], xy[keep, j], 2, w=np.sqrt(w[keep]))
            out[i, j] = coef[-1]
    return out


def test_smoothing_is_a_local_weighted_quadratic_fit():
    rng = np.random.default_rng(0)
    xy = arc(length=6.0) + rng.normal(0.0, 0.01, (25, 2))
    np.testing.assert_allclose(smooth_line(xy, 1.0), loess_reference(xy, 1.0), atol=1e-9)


@pytest.mark.parametrize("half", [1.0, 2.0, 4.0])
def test_a_noise_free_arc_and_line_keep_their_shape_and_ends(half):
    xy = arc()
    smoothed = smooth_line(xy, half)
    assert np.abs(off_arc(smoothed)).max() < 2e-4  # 0.2 mm, within the curve's fourth order
    # The ends are fitted from one side: they may slide along the row (under 1 mm at 4 m).
    np.testing.assert_allclose(smoothed[[0, -1]], xy[[0, -1]], atol=1e-3)
    line = np.column_stack([np.linspace(0.0, 10.0, 41), np.linspace(2.0, -3.0, 41)])
    np.testing.assert_allclose(smooth_line(line, half), line, atol=1e-9)


def test_survey_noise_is_averaged_out():
    rng = np.random.default_rng(1)
    xy = arc(length=30.0)
    noisy = xy + rng.normal(0.0, 0.01, xy.shape)
    before = np.sqrt(np.mean(off_arc(noisy) ** 2))
    after = np.sqrt(np.mean(off_arc(smooth_line(noisy, 2.0)) ** 2))
    # 16 points of 0.25 m within 2 m either side: a quadratic fit averages them to ~0.45.
    assert after < 0.55 * before


def test_no_smoothing_and_sparse_surveys_keep_the_points():
    rng = np.random.default_rng(2)
    xy = arc() + rng.normal(0.0, 0.01, (81, 2))
    assert np.array_equal(smooth_line(xy, 0.0), xy)
    sparse = arc(step=3.0)
    noisy = sparse + rng.normal(0.0, 0.01, sparse.shape)
    assert np.array_equal(smooth_line(noisy, 2.0), noisy)  # fewer than 4 points in reach


def test_a_map_of_a_noisy_survey_lies_closer_to_the_true_row_and_reads_back(tmp_path):
    rng = np.random.default_rng(3)
    true = arc_xy(RADIUS, 1.6, tuple(CENTRE))
    noisy = true + rng.normal(0.0, 0.01, true.shape)
    rows = [centreline(1, noisy)]
    raw = FieldMap.build(rows, FRAME)
    smooth = FieldMap.build(rows, FRAME, smooth_survey=2.0)
    exact = FieldMap.build([centreline(1, true)], FRAME)

    def crop(fmap):
        return next(r.polygon for r in fmap.regions if r.label == 1 and r.rows == (1,))

    sym = [shapely.symmetric_difference(crop(f), crop(exact)).area for f in (raw, smooth)]
    assert sym[1] < 0.7 * sym[0]
    assert smooth.geometry()["smooth_survey_m"] == 2.0
    assert "smooth_survey_m" not in raw.geometry()  # maps without it keep their old record
    # The centrelines stay as surveyed; the file holds them and the smoothing.
    assert np.array_equal(smooth.centrelines[0].lat, rows[0].lat)
    write_geojson(smooth, tmp_path / "field.geojson")
    back = read_geojson(tmp_path / "field.geojson")
    assert back.geometry() == smooth.geometry()
    assert shapely.equals_exact(crop(back), crop(smooth), 1e-9)
    with pytest.raises(FieldMapError, match="survey smoothing must be >= 0 m"):
        FieldMap.build(rows, FRAME, smooth_survey=-1.0)


def test_the_stage_records_the_smoothing_and_resumes_with_it(tmp_path):
    rng = np.random.default_rng(4)
    true = arc_xy(RADIUS, 1.6, tuple(CENTRE))
    survey = write_csv(
        tmp_path / "rows.csv", [centreline(1, true + rng.normal(0, 0.01, true.shape))]
    )
    phi = -np.pi / 2 + np.linspace(0.1, 1.4, 30)
    x, y = CENTRE[0] + RADIUS * np.cos(phi), CENTRE[1] + RADIUS * np.sin(phi)
    ds = make_dataset(tmp_path / "ds", x, y, np.degrees(phi + np.pi / 2))
    out = tmp_path / "field.geojson"

    def fieldmap(*args):
        return CliRunner().invoke(main, ["fieldmap", str(survey), "-o", str(out), *args])

    result = fieldmap("--dataset", str(ds), "--smooth-survey", "2", "-q")
    assert result.exit_code == 0, result.output
    stage = Dataset(ds).stage("fieldmap")
    assert stage["params"]["smooth_survey_m"] == 2.0
    assert json.loads(out.read_text())["autolabel"]["smooth_survey_m"] == 2.0
    before = out.stat().st_mtime_ns
    again = fieldmap("--dataset", str(ds), "-q")  # as the dataset's map was made: nothing to do
    assert again.exit_code == 0, again.output
    assert out.stat().st_mtime_ns == before
    changed = fieldmap("--dataset", str(ds), "--smooth-survey", "0", "-q")
    assert changed.exit_code != 0
    assert "--overwrite" in changed.output
