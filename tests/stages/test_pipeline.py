from pathlib import Path

import pytest

from autolabel.errors import AutolabelError, PipelineError
from autolabel.rig import load_rig
from autolabel.stages.pipeline import STAGES, load_options, option_names, parse_options, rig_options

RIG = """
[camera]
intrinsics = "calib_results.txt"
xyz = [0.3, 0.0, 1.0]
rpy_deg = [0.0, 22.5, 0.0]

[pipeline]
field = "survey/rows.csv"
jobs = 2

[pipeline.extract]
every_distance = 0.25
stride = 2

[pipeline.project]
geometry = "map"
attitude = true

[pipeline.views]
preset = "ranges-60"
yaw_ranges = [[-10, 0], [0, 10]]
"""


def _rig(tmp_path, text=RIG):
    (tmp_path / "calib_results.txt").write_text("placeholder: only its presence is checked\n")
    (tmp_path / "rig.toml").write_text(text)
    return load_rig(tmp_path / "rig.toml")


def test_rig_pipeline_table(tmp_path):
    o = rig_options(_rig(tmp_path))
    assert o.stages == STAGES
    assert o.field == tmp_path / "survey" / "rows.csv"
    assert o.jobs == 2
    assert o.of("extract") == {"every_distance": 0.25, "stride": 2}
    assert isinstance(o.of("extract")["every_distance"], float)
    assert o.of("project") == {"geometry": "map", "attitude": True}
    # TOML lists become the tuples the stage expects; integers become floats.
    assert o.of("views")["yaw_ranges"] == ((-10.0, 0.0), (0.0, 10.0))
    assert o.of("preview") == {}


def test_options_file_updates_the_rig(tmp_path):
    rig = _rig(tmp_path)
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "run.toml").write_text(
        '[pipeline]\nfield = "field.geojson"\nstages = ["project", "extract"]\n'
        '[pipeline.project]\ngeometry = "local"\n[pipeline.preview]\nvideo = "drive.mp4"\n'
    )
    o = rig_options(rig, other / "run.toml")
    assert o.field == other / "field.geojson"  # relative to the file that names it
    assert o.stages == ("extract", "project")  # always in pipeline order
    assert o.of("project") == {"geometry": "local", "attitude": True}
    assert o.of("preview") == {"video": "drive.mp4"}
    assert o.jobs == 2
    assert load_options(other / "run.toml").of("project") == {"geometry": "local"}


def test_every_stage_has_options():
    names = option_names()
    assert tuple(names) == STAGES
    assert {"every_distance", "every_time", "stride", "max_gap", "clock"} <= set(names["extract"])
    assert {"geometry", "extent", "attitude", "overlay"} == set(names["project"])
    assert {"preset", "fov_deg", "yaw_deg", "yaw_ranges", "class_bins"} <= set(names["views"])
    assert {"lane_spacing", "crop_width", "rows_each_side", "window"} <= set(names["fieldmap"])
    assert "field" not in names["extract"]  # set by the pipeline from [pipeline].field


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            {"extract": {"every_distanse": 1.0}},
            r"\[pipeline.extract\].every_distanse: unknown "
            r"option; expected one of accept_heading_offset, accept_tilt, clock, crs, end",
        ),
        (
            {"project": {"extent": "far"}},
            r"\[pipeline.project\].extent: expected a number, "
            r"got 'far'",
        ),
        ({"project": {"attitude": 1}}, r"\[pipeline.project\].attitude: expected true or false"),
        ({"extract": {"stride": 1.5}}, r"\[pipeline.extract\].stride: expected a whole number"),
        ({"views": {"class_bins": [1.0]}}, r"class_bins: expected a list of 2, got \[1.0\]"),
        ({"views": {"yaw_deg": 5}}, r"yaw_deg: expected a list, got 5"),
        ({"views": {"preset": "wide"}}, r"unknown preset 'wide': choose one of"),
        ({"project": 3}, r"\[pipeline.project\] must be a table"),
        ({"stages": ["extract", "label"]}, r"\[pipeline\].stages: unknown stage 'label'"),
        ({"jobs": 0}, r"\[pipeline\].jobs: expected a whole number >= 1, got 0"),
        ({"feild": "x.csv"}, r"\[pipeline\].feild: unknown key; expected field, stages, jobs"),
    ],
)
def test_bad_options(table, message):
    with pytest.raises(AutolabelError, match=message):
        parse_options(table, where="rig.toml")


def test_bad_options_name_their_file(tmp_path):
    rig = _rig(tmp_path, RIG.replace("stride = 2", "strde = 2"))
    with pytest.raises(PipelineError, match=r"^rig.toml: \[pipeline.extract\].strde: unknown"):
        rig_options(rig)
    rig = _rig(tmp_path)
    (tmp_path / "bad.toml").write_text("[camera]\nxyz = 1\n")
    with pytest.raises(PipelineError, match=r"bad.toml: \[camera\]: expected only a \[pipeline\]"):
        rig_options(rig, tmp_path / "bad.toml")
    with pytest.raises(PipelineError, match="options file not found"):
        load_options(Path(tmp_path / "none.toml"))
