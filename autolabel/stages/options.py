"""The options of `autolabel.stages.pipeline.run`: a `[pipeline]` table, checked before any work.

Per-stage options come from a `[pipeline]` table of the rig file, or a separate TOML file
with the same table, and are named as the stages' own parameters (SI units, degrees where the
stage takes degrees)::

    [pipeline]
    field = "centreline.csv"      # the survey; omit it to take the rows from the track
    stages = ["extract", "fieldmap", "project", "views", "preview"]
    jobs = 2

    [pipeline.extract]            # autolabel.stages.extract.stage.ExtractOptions
    every_distance = 0.25

    [pipeline.fieldmap]           # lane_spacing, crop_width, crop_fraction, rows_each_side,
    window = 2.0                  # window, plot

    [pipeline.project]            # geometry, extent, attitude, overlay
    geometry = "map"

    [pipeline.views]              # preset, exact, and autolabel.stages.views.Sampling fields
    preset = "ranges-60"

    [pipeline.preview]            # frames, views, columns, width, video, fps
    video = "drive.mp4"

`option_names()` lists every name; a misspelt one is an error that lists the valid ones.
"""

from __future__ import annotations

import dataclasses
import inspect
import tomllib
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from autolabel.errors import PipelineError
from autolabel.field.fieldmap import DEFAULT_WINDOW
from autolabel.field.geometry import Geometry
from autolabel.rig import Rig
from autolabel.stages.executors import Executor
from autolabel.stages.extract.stage import ExtractOptions
from autolabel.stages.project import project_dataset
from autolabel.stages.sampling import Sampling, preset

STAGES = ("extract", "fieldmap", "project", "views", "preview")


def _preview_options(
    frames: int = 8,
    views: int = 16,
    columns: int = 4,
    width: int = 1280,
    video: str | None = None,
    fps: float = 5.0,
) -> None:
    """The preview stage's options (a signature to check them against)."""


def _fieldmap_options(window: float = DEFAULT_WINDOW, plot: bool = True) -> None:
    """The fieldmap stage's options beyond `Geometry`."""


def _views_options(preset: str | None = None, exact: bool = False) -> None:
    """The views stage's options beyond `Sampling`."""


def _hints(obj: Any, skip: Sequence[str] = ()) -> dict[str, Any]:
    """Return {parameter: type hint} of a dataclass or function, without `skip`."""
    hints = typing.get_type_hints(obj)
    if dataclasses.is_dataclass(obj):
        names = [f.name for f in dataclasses.fields(obj) if f.init]
    else:
        names = [
            p.name
            for p in inspect.signature(obj).parameters.values()
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
        ]
    return {n: hints.get(n, Any) for n in names if n not in skip}


def option_names() -> dict[str, dict[str, Any]]:
    """Return the options of every stage: {stage: {name: type hint}}."""
    return {
        "extract": _hints(ExtractOptions, skip=("field", "track_only")),
        "fieldmap": {**_hints(Geometry), **_hints(_fieldmap_options)},
        "project": _hints(
            project_dataset,
            # refine and the ignore band are the command line's for now (docs/refine.md)
            skip=("dataset", "field", "jobs", "advance", "overwrite", "refine", "ignore_band"),
        ),
        "views": {**_hints(_views_options), **_hints(Sampling)},
        "preview": _hints(_preview_options),
    }


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """Return a TOML value checked against a type hint (lists become tuples)."""
    origin = typing.get_origin(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        for arg in typing.get_args(hint):
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except PipelineError as err:
                errors.append(str(err))
        raise PipelineError(errors[0] if errors else f"{where}: unexpected value {value!r}")
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            raise PipelineError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], where) for v in value)
        if len(value) != len(args):
            raise PipelineError(f"{where}: expected a list of {len(args)}, got {value!r}")
        return tuple(_coerce(v, a, where) for v, a in zip(value, args, strict=True))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise PipelineError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint in (int, bool, str) and (type(value) is not hint):
        name = {int: "a whole number", bool: "true or false", str: "a string"}[hint]
        raise PipelineError(f"{where}: expected {name}, got {value!r}")
    return value


@dataclasses.dataclass(frozen=True)
class PipelineOptions:
    """What `run` does: the stages to run, the survey, and each stage's options."""

    stages: tuple[str, ...] = STAGES
    field: Path | None = None
    """Surveyed centrelines (CSV/GeoJSON) or a field GeoJSON; None: rows from the track."""
    jobs: int | None = None
    """Worker processes of the project and views stages; None: one (the CLI: all cores)."""
    stage: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """{stage: {option: value}}, checked against `option_names()`."""
    executor: str | None = None
    """serial, process or dask (`stages.executors`); None: process."""
    scheduler: str | None = None
    """A Dask scheduler's address (with the dask executor); None: a local cluster."""

    def of(self, name: str) -> dict[str, Any]:
        """Return the options of one stage (empty when none were given)."""
        return dict(self.stage.get(name, {}))


def parse_options(
    table: dict[str, Any], where: str = "pipeline", base: Path | None = None
) -> PipelineOptions:
    """Check a `[pipeline]` table and return its options; `where` names it in errors.

    Raises:
        PipelineError: for an unknown stage or option, or a value of the wrong type.
    """
    base = base or Path.cwd()
    known = option_names()
    stage_opts: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {"stages": STAGES, "field": None, "jobs": None}
    run_on: dict[str, str | None] = {"executor": None, "scheduler": None}
    for key, value in table.items():
        here = f"{where}: [pipeline].{key}"
        if key in known:
            if not isinstance(value, dict):
                raise PipelineError(f"{where}: [pipeline.{key}] must be a table")
            stage_opts[key] = {}
            for name, v in value.items():
                if name not in known[key]:
                    raise PipelineError(
                        f"{where}: [pipeline.{key}].{name}: unknown option; "
                        f"expected one of {', '.join(sorted(known[key]))}"
                    )
                hint = known[key][name]
                stage_opts[key][name] = _coerce(v, hint, f"{where}: [pipeline.{key}].{name}")
        elif key == "stages":
            if not isinstance(value, list) or not value:
                raise PipelineError(f"{here}: expected a list of stage names")
            bad = [s for s in value if s not in STAGES]
            if bad:
                raise PipelineError(f"{here}: unknown stage {bad[0]!r}; stages are {STAGES}")
            top["stages"] = tuple(s for s in STAGES if s in value)
        elif key == "field":
            if not isinstance(value, str):
                raise PipelineError(f"{here}: expected a file name, got {value!r}")
            p = Path(value).expanduser()
            top["field"] = p if p.is_absolute() else base / p
        elif key == "jobs":
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise PipelineError(f"{here}: expected a whole number >= 1, got {value!r}")
            top["jobs"] = value
        elif key in run_on:
            if not isinstance(value, str):
                raise PipelineError(f"{here}: expected a string, got {value!r}")
            run_on[key] = value
        else:
            raise PipelineError(
                f"{here}: unknown key; expected field, stages, jobs, executor, scheduler or a "
                "stage table "
                f"({', '.join(known)})"
            )
    if stage_opts.get("views", {}).get("preset") is not None:
        preset(stage_opts["views"]["preset"])  # an unknown preset fails here, before any work
    Executor(run_on["executor"] or "process", run_on["scheduler"])  # checked before any work
    return PipelineOptions(top["stages"], top["field"], top["jobs"], stage_opts, **run_on)


def _read_toml(p: Path) -> dict[str, Any]:
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise PipelineError(f"{p}: options file not found") from err
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise PipelineError(f"{p}: not valid TOML: {err}") from err
    if set(data) - {"pipeline"}:
        extra = sorted(set(data) - {"pipeline"})
        raise PipelineError(f"{p}: [{extra[0]}]: expected only a [pipeline] table")
    return data


def load_options(path: str | Path) -> PipelineOptions:
    """Read pipeline options from a TOML file holding a `[pipeline]` table."""
    p = Path(path)
    return parse_options(_read_toml(p).get("pipeline", {}), where=p.name, base=p.resolve().parent)


def rig_options(rig: Rig, options_file: str | Path | None = None) -> PipelineOptions:
    """Return the options of a rig's `[pipeline]` table, updated by an options file's.

    Paths are relative to the file that gives them; a stage table of the options file
    updates the rig's option by option.
    """
    tables = [(rig.pipeline, rig.path.name if rig.path else "rig", rig.path)]
    if options_file is not None:
        p = Path(options_file)
        tables.append((_read_toml(p).get("pipeline", {}), p.name, p.resolve()))
    merged: dict[str, Any] = {}
    for table, where, path in tables:
        base = path.parent if path else Path.cwd()
        parse_options(table, where=where, base=base)  # errors name the file that holds the key
        for key, value in table.items():
            if key == "field":
                value = str(parse_options({"field": value}, where, base).field)
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                value = {**merged[key], **value}
            merged[key] = value
    return parse_options(merged, where=" + ".join(t[1] for t in tables))
