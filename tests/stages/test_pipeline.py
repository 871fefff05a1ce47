from datetime import UTC, datetime
from pathlib import Path

import pytest

from autolabel.errors import AutolabelError, PipelineError
from autolabel.label.band import Band
from autolabel.rig import load_rig
from autolabel.stages.options import pipeline_keys, project_refine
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
yaw-range = [[-10, 0], [0, 10]]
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
    assert {"every-distance", "every-time", "stride", "max-gap", "clock"} <= set(names["extract"])
    assert {"geometry", "extent", "attitude", "overlay", "refine", "ignore-band"} <= set(
        names["project"]
    )
    assert {"preset", "fov", "yaw", "yaw-range", "size", "class-bins"} <= set(names["views"])
    assert {"lane-spacing", "crop-width", "rows-each-side", "window"} <= set(names["fieldmap"])
    assert "field" not in names["extract"]  # set by the pipeline from [pipeline].field


@pytest.mark.parametrize("stage", STAGES)
def test_every_key_is_the_stage_commands_option(stage):
    """The keys are the command line's names: each one is an option of `autolabel STAGE`."""
    from autolabel.cli import main

    flags = {o for p in main.loaded()[stage].params for o in getattr(p, "opts", [])}
    for key in pipeline_keys()[stage]:
        assert f"--{key}" in flags, f"[pipeline.{stage}].{key} is not autolabel {stage} --{key}"


def test_keys_take_the_command_lines_syntax_and_either_spelling():
    table = {
        "extract": {"every_distance": 0.25, "start": datetime(2024, 6, 1, 10, 0, tzinfo=UTC)},
        "project": {"refine": True, "cue": "straw", "refine-range": "0.1,3", "ignore-band": "3px"},
        "views": {
            "fov": 90,
            "size": "64x48",
            "yaw": 5,
            "yaw-range": ["-15:-5", "5:15"],
            "pitch-range": "-2:2",
            "class-bins": "-4,4",
        },
    }
    o = parse_options(table)
    assert o.of("extract") == {"every_distance": 0.25, "start": "2024-06-01T10:00:00+00:00"}
    assert o.of("views") == {
        "fov_deg": 90.0,
        "width": 64,
        "height": 48,
        "yaw_deg": (5.0,),
        "yaw_ranges": ((-15.0, -5.0), (5.0, 15.0)),
        "pitch_range": (-2.0, 2.0),
        "class_bins": (-4.0, 4.0),
    }
    refine, band = project_refine(o.of("project"))
    assert (refine.cue, refine.lateral_m, refine.heading_deg) == ("straw", 0.1, 3.0)
    assert band == Band(3.0, "px")
    same = parse_options({"views": {"size": [64, 48], "yaw-range": [[-15, -5], [5, 15]]}})
    assert same.of("views")["yaw_ranges"] == o.of("views")["yaw_ranges"]
    assert (same.of("views")["width"], same.of("views")["height"]) == (64, 48)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            {"extract": {"every_distanse": 1.0}},
            r"\[pipeline.extract\].every_distanse: unknown "
            r"option; expected one of accept-heading-offset, accept-tilt, clock, crs, end",
        ),
        (
            {"project": {"extent": "far"}},
            r"\[pipeline.project\].extent: expected a number, "
            r"got 'far'",
        ),
        ({"project": {"attitude": 1}}, r"\[pipeline.project\].attitude: expected true or false"),
        ({"extract": {"stride": 1.5}}, r"\[pipeline.extract\].stride: expected a whole number"),
        ({"views": {"class_bins": [1.0]}}, r"class_bins: expected a list of 2, got \[1.0\]"),
        ({"views": {"yaw": "left"}}, r"views\].yaw: cannot read 'left'"),
        ({"views": {"fov_deg": 90}}, r"fov_deg: unknown option; it is named fov \(the command"),
        ({"views": {"fov": 90, "FOV": 1}}, r"FOV: unknown option"),
        ({"extract": {"max-gap": 1, "max_gap": 2}}, r"max_gap: given twice \(as max-gap too\)"),
        ({"project": {"cue": "exg"}}, r"\[pipeline.project\]: --cue needs --refine"),
        ({"project": {"ignore-band": "wide"}}, r"--ignore-band 'wide': give a width"),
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
