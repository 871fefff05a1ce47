"""Changing one parameter or input of a stage never leaves a stage complete with stale outputs.

A finished dataset (extract -> fieldmap -> project -> views, through the CLI in this process)
gets one change: another extract stride, rig mount, survey, lane spacing, calibration, project
extent or view field of view. Then the stages are re-run in an order hypothesis draws, each
with or without --overwrite. Every run either refuses (exit 2, one line, the folder unchanged)
or succeeds, and at the end the complete stages form a prefix of the chain whose outputs
(files, frames.parquet columns, manifest entries) are exactly those of a fresh dataset built
with the change, or, where the changed stage kept its old outputs (it refused), those of the
original: nothing else is left in the folder.
"""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from fault_fixtures import dataset_differences, file_difference, manifest, snapshot, table_rows
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from projection_fixtures import make_dataset, survey_path

from autolabel.camera import OcamCamera, write_ocam_calib
from autolabel.cli import main
from autolabel.field.geometry import Geometry
from autolabel.stages.fieldmap import make_fieldmap
from autolabel.stages.project import project_dataset
from autolabel.stages.scene import SceneOptions
from autolabel.synth.record import SynthConfig, write_synthetic
from autolabel.synth.scene import FieldScene

CHAIN = ("extract", "fieldmap", "project", "views")
W, H = 128, 80
SHARED = ("rig.toml", "calib_results.txt", "centreline.csv")
"""Inputs each case folder holds its own copy of (so a change edits them in place)."""


def _args(recording: Path, stage: str) -> list[str]:
    return {
        "extract": ["extract", str(recording), "-o", "ds", "--rig", "rig.toml"],
        "fieldmap": ["fieldmap", "centreline.csv", "--dataset", "ds", "-o", "ds/field.geojson"],
        "project": ["project", "ds", "--geometry", "map", "--attitude", "--overlay", "-j", "1"],
        "views": ["views", "ds", "--preset", "ranges-60", "--size", "48x32", "-j", "1"],
    }[stage]


def _edit(name: str, old: str, new: str) -> Callable[[Path], None]:
    def edit(case: Path) -> None:
        text = (case / name).read_text()
        assert old in text, f"{name} has no {old!r}"
        (case / name).write_text(text.replace(old, new, 1))

    return edit


def _recalibrate(case: Path) -> None:
    calib = OcamCamera.fit_equidistant(W, H, 180.0)
    write_ocam_calib(calib, case / "ds" / "camera" / "calib_results.txt")


def _shift_survey(case: Path) -> None:
    lines = (case / "centreline.csv").read_text().splitlines()
    moved = [lines[0]]
    for line in lines[1:]:
        lat, rest = line.split(",", 1)
        moved.append(f"{float(lat) + 4e-7:.10f},{rest}")  # 4.5 cm north
    (case / "centreline.csv").write_text("\n".join(moved) + "\n")


@dataclass(frozen=True)
class Change:
    """One change: the stage it reaches first, extra arguments of that stage, an input edit."""

    name: str
    stage: str
    extra: tuple[str, ...] = ()
    edit: Callable[[Path], None] | None = field(default=None, compare=False)

    def args(self, recording: Path, stage: str) -> list[str]:
        return _args(recording, stage) + (list(self.extra) if stage == self.stage else [])


CHANGES = (
    Change("extract stride", "extract", ("--stride", "2")),
    Change(
        "rig mount", "extract", (), _edit("rig.toml", "xyz = [0.3, 0, 1]", "xyz = [0.3, 0, 1.1]")
    ),
    Change("survey", "fieldmap", (), _shift_survey),
    Change("lane spacing", "fieldmap", ("--lane-spacing", "1.5")),
    Change("calibration", "project", (), _recalibrate),
    Change("project extent", "project", ("--extent", "3")),
    Change("views fov", "views", ("--fov", "50")),
)


def _invoke(case: Path, args: list[str]):
    with contextlib.chdir(case):
        return CliRunner().invoke(main, [*args, "-q"])


def _build(root: Path, recording: Path, inputs: Path, change: Change | None) -> dict[str, Path]:
    """Build the chain in `root/ds` (with `change`), a snapshot after each stage."""
    case = root / "case"
    case.mkdir(parents=True)
    for name in SHARED:
        shutil.copy2(inputs / name, case / name)
    after = {}
    for stage in CHAIN:
        if change is not None and change.edit is not None and stage == change.stage:
            change.edit(case)
        args = change.args(recording, stage) if change else _args(recording, stage)
        result = _invoke(case, args)
        assert result.exit_code == 0, result.output
        after[stage] = snapshot(case / "ds", root / f"after-{stage}" / "ds")
    return after


@dataclass
class Chain:
    """The stage snapshots of a dataset, and what each stage owns in them."""

    after: dict[str, Path]

    def files(self, stage: str) -> set[str]:
        """Files the stage added (frames.parquet, the manifest and the cache aside)."""
        i = CHAIN.index(stage)
        before = _files(self.after[CHAIN[i - 1]]) if i else set()
        return _files(self.after[stage]) - before

    def columns(self, stage: str) -> list[str]:
        i = CHAIN.index(stage)
        before = set(pq.read_schema(self.after[CHAIN[i - 1]] / "frames.parquet").names) if i else ()
        names = pq.read_schema(self.after[stage] / "frames.parquet").names
        return [n for n in names if n not in before]


def _files(root: Path) -> set[str]:
    skip = {"dataset.json", "frames.parquet"}
    return {
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.is_file() and p.name not in skip and p.relative_to(root).parts[0] != "cache"
    }


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """The recording, the original chain and (built when first asked for) each changed one."""
    root = tmp_path_factory.mktemp("graph")
    config = SynthConfig(frames=4, width=W, height=H, scene=FieldScene(rows=4), seed=3)
    rec = write_synthetic(root / "rec", config)
    original = Chain(_build(root / "original", rec.recording, rec.root, None))
    changed: dict[str, Chain] = {}

    def fresh(change: Change) -> Chain:
        if change.name not in changed:
            shutil.rmtree(root / change.name, ignore_errors=True)  # a failed example's
            chain = Chain(_build(root / change.name, rec.recording, rec.root, change))
            same = [s for s in (change.stage, "views") if not _stage_differs(chain, original, s)]
            assert not same, f"{change.name} leaves the {same} stage as it was: no test"
            changed[change.name] = chain
        return changed[change.name]

    return rec, original, fresh, root


def _stage_differs(a: Chain, b: Chain, stage: str) -> bool:
    """True when the stage's files, frames.parquet columns or manifest entry differ."""
    files, cols = a.files(stage), a.columns(stage)
    pa_, pb = a.after[stage], b.after[stage]
    return (
        files != b.files(stage)
        or cols != b.columns(stage)
        or any(file_difference(pa_ / n, pb / n) for n in files)
        or table_rows(pa_ / "frames.parquet", cols) != table_rows(pb / "frames.parquet", cols)
        or manifest(pa_ / "dataset.json")["stages"][stage]  # type: ignore[index]
        != manifest(pb / "dataset.json")["stages"][stage]  # type: ignore[index]
    )


def _entry(stage: str, entry: object) -> object:
    """A stage's manifest entry without what fieldmap records as given on its command line.

    Its `inputs.geometry` and `inputs.window` are the options as given (its free-resume key);
    a re-run without them fills them from the last run (they are in `params` either way).
    """
    if stage == "fieldmap" and isinstance(entry, dict) and isinstance(entry.get("inputs"), dict):
        given = {k: v for k, v in entry["inputs"].items() if k not in ("geometry", "window")}
        return {**entry, "inputs": given}
    return entry


def _differences(case: Path, refs: dict[str, Chain]) -> list[str]:
    """What in `case/ds` is not what `refs[stage]` made, for its complete stages."""
    ds = case / "ds"
    stages = manifest(ds / "dataset.json").get("stages") or {}
    assert isinstance(stages, dict)
    complete = [s for s in CHAIN if (stages.get(s) or {}).get("complete")]
    out = []
    if complete != list(CHAIN[: len(complete)]):
        out.append(f"complete stages {complete} are not a prefix of the chain")
    if set(stages) - set(complete):
        out.append(f"stages recorded but not complete: {sorted(set(stages) - set(complete))}")
    owned = {name: s for s in complete for name in refs[s].files(s)}
    for name in sorted(_files(ds) | set(owned)):
        stage = owned.get(name)
        if stage is None:
            out.append(f"{name} is left over: no complete stage made it")
        elif not (ds / name).is_file():
            out.append(f"{name} of the complete {stage} stage is missing")
        elif diff := file_difference(ds / name, refs[stage].after[complete[-1]] / name):
            out.append(f"{name} ({stage}): {diff}")
    names = pq.read_schema(ds / "frames.parquet").names
    want = [c for s in complete for c in refs[s].columns(s)]
    if sorted(names) != sorted(want):
        out.append(f"frames.parquet columns {sorted(names)} != {sorted(want)}")
    for s in complete:
        ref = refs[s].after[complete[-1]]
        if _entry(s, stages[s]) != _entry(s, manifest(ref / "dataset.json")["stages"][s]):
            out.append(f"the manifest's {s} entry is not the reference's")
        cols = [c for c in refs[s].columns(s) if c in names]
        if table_rows(ds / "frames.parquet", cols) != table_rows(ref / "frames.parquet", cols):
            out.append(f"frames.parquet columns of {s} differ")
    return out


@pytest.mark.slow  # 15 examples of up to four stage runs, and a chain per change: ~11 s of CPU
@settings(
    max_examples=10,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@example(  # issue 16 item 1: another map, then the masks must follow it
    change=CHANGES[3], runs=[("fieldmap", True), ("project", False), ("views", False)]
)
@example(  # item 2: a re-extract with another stride, then the rest of the chain
    change=CHANGES[0], runs=[("extract", True), ("fieldmap", False), ("project", False)]
)
@example(change=CHANGES[4], runs=[("project", False), ("project", True), ("views", True)])
@example(  # found by the search: views after a re-extract, before the field map and masks
    change=CHANGES[0], runs=[("extract", True), ("views", False)]
)
@example(  # and after a new map, before the masks (views lost the project's attitude)
    change=CHANGES[2], runs=[("fieldmap", True), ("views", False)]
)
@given(
    change=st.sampled_from(CHANGES),
    runs=st.lists(st.tuples(st.sampled_from(CHAIN), st.booleans()), min_size=1, max_size=4),
)
def test_a_change_is_refused_or_reaches_every_later_stage(graph, change, runs):
    rec, original, fresh, root = graph
    new = fresh(change)
    case = root / "case"
    shutil.rmtree(case, ignore_errors=True)  # an earlier example's, when it failed
    case.mkdir()
    for name in SHARED:
        shutil.copy2(rec.root / name, case / name)
    snapshot(original.after["views"], case / "ds")
    if change.edit is not None:
        change.edit(case)
    for stage, overwrite in runs:
        args = change.args(rec.recording, stage) + (["--overwrite"] if overwrite else [])
        before = snapshot(case / "ds", case / "before")
        result = _invoke(case, args)
        if result.exit_code != 0:
            assert result.exit_code == 1, result.output
            assert len(result.output.strip().splitlines()) == 1, result.output
            assert dataset_differences(case / "ds", before) == [], f"refused {args} changed files"
        shutil.rmtree(before)
    c = CHAIN.index(change.stage)
    as_changed = {s: new for s in CHAIN}
    kept_old = {s: (new if i < c else original) for i, s in enumerate(CHAIN)}
    as_before = {s: original for s in CHAIN}  # an edit undone (extract copies the calibration)
    got = _differences(case, as_changed)
    if got and (old := _differences(case, kept_old)) and (gone := _differences(case, as_before)):
        raise AssertionError(
            f"{change.name}, runs {runs}: as changed: {got}; kept: {old}; undone: {gone}"
        )
    shutil.rmtree(case)


def test_the_manifest_names_its_own_files_relatively(graph):
    # so a copied or moved dataset resumes as it is (and the comparisons above hold)
    _, original, _, root = graph
    built_in = (root / "original" / "case" / "ds").resolve()
    text = (original.after["views"] / "dataset.json").read_text()
    assert str(built_in) not in text


def test_columns_of_a_cleared_stage_leave_frames_parquet(tmp_path):
    # found by the property test: a field map redone with --overwrite removed the masks and
    # the project stage's entry, but frames.parquet kept mask_path (naming deleted files) and
    # the label fractions of the old map
    root = make_dataset(tmp_path / "ds")
    make_fieldmap(survey_path(root), root / "field.geojson", dataset=root)
    project_dataset(root)
    assert "mask_path" in pq.read_schema(root / "frames.parquet").names
    again = {"dataset": root, "geometry": Geometry(lane_spacing=1.5), "overwrite": True}
    make_fieldmap(survey_path(root), root / "field.geojson", **again)
    names = pq.read_schema(root / "frames.parquet").names
    assert "lateral_offset_m" in names  # the new map's
    assert not {"mask_path", "crop_fraction", "lane_fraction", "background_fraction"} & set(names)
    project_dataset(root, scene=SceneOptions(extent=3.0), overwrite=True)
    assert "mask_path" in pq.read_schema(root / "frames.parquet").names
