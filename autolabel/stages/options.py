"""The options of `autolabel.stages.pipeline.run`: a `[pipeline]` table, checked before any work.

Per-stage options come from a `[pipeline]` table of the rig file, or a separate TOML file
with the same table. Its keys are the stage commands' own option names (`fov`, `size`,
`yaw-range`, `every-distance`; `_` for `-` is accepted too), with the command line's units
(degrees, metres, seconds) and its value syntax or the TOML equivalent (`size = "640x480"` or
`[640, 480]`, `yaw-range = ["-15:-5", "5:15"]` or `[[-15, -5], [5, 15]]`)::

    [pipeline]
    field = "centreline.csv"      # the survey; omit it to take the rows from the track
    stages = ["extract", "fieldmap", "project", "views", "preview"]
    jobs = 2

    [pipeline.extract]
    every-distance = 0.25

    [pipeline.project]
    geometry = "map"
    ignore-band = "3px"

    [pipeline.views]
    preset = "ranges-60"

    [pipeline.preview]
    video = "drive.mp4"

`pipeline_keys()` lists every key with the stage parameter it sets; docs/cli.md lists them with
the help of the command-line option each one is (`scripts/gen_cli_docs.py`). A misspelt key is
an error that lists the valid ones. `PipelineOptions` holds the stages' parameters (Python
names, SI units), which is what a notebook passes to `run`.

Long because every stage's keys, their command-line syntax and their checks are here, in one
place, so the table is checked whole before any stage runs.
"""

from __future__ import annotations

import dataclasses
import datetime
import inspect
import tomllib
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from autolabel.errors import AutolabelError, PipelineError, ProjectError
from autolabel.field.fieldmap import DEFAULT_WINDOW
from autolabel.field.geometry import Geometry
from autolabel.label.band import Band
from autolabel.refine.boundary import DEFAULT_BAND, Boundary
from autolabel.refine.cues import Cue
from autolabel.refine.drive import DriveRefine
from autolabel.rig import Rig
from autolabel.stages.boundary import check_far_field
from autolabel.stages.executors import Executor
from autolabel.stages.extract.stage import ExtractOptions
from autolabel.stages.extract.windows import DEFAULT_WINDOW_S
from autolabel.stages.project import project_dataset
from autolabel.stages.sampling import Sampling, preset
from autolabel.stages.scene import SceneOptions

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


def _extract_options(window_s: float = DEFAULT_WINDOW_S) -> None:
    """The extract stage's options beyond `ExtractOptions` (how it splits its work)."""


def _fieldmap_options(window: float = DEFAULT_WINDOW, plot: bool = True) -> None:
    """The fieldmap stage's options beyond `Geometry`."""


def _views_options(
    preset: str | None = None,
    exact: bool = False,
    geometry: str | None = None,
    extent: float | None = None,
    attitude: bool | None = None,
) -> None:
    """The views stage's options beyond `Sampling` (the ground: default the project's)."""


def _project_options(
    refine: bool = False,
    cue: str = "learned",
    refine_range: tuple[float, float] | None = None,
    refine_window: float = 3.0,
    ignore_band: str | None = None,
    boundary: str = "strips",
    boundary_band: float = DEFAULT_BAND,
    boundary_uncertain: str = "keep",
) -> None:
    """The project stage's refinement, ignore band and boundaries, as on the command line."""


PROJECT_CLI_ONLY = (
    "refine",
    "cue",
    "refine_range",
    "refine_window",
    "ignore_band",
    "boundary",
    "boundary_band",
    "boundary_uncertain",
)
"""The project table's keys that `project_refine` and `project_boundary` turn into objects."""


@dataclasses.dataclass(frozen=True)
class Key:
    """One key of a `[pipeline.<stage>]` table: the stage parameter it sets, and its type."""

    param: str
    hint: Any
    note: str | None = None
    """What the key means where the command-line option's help does not say it."""


_RENAMED = {
    "views": {"fov": "fov_deg", "yaw": "yaw_deg", "pitch": "pitch_deg", "roll": "roll_deg",
              "yaw-range": "yaw_ranges"},
}  # fmt: skip
"""Keys (command-line option names) whose stage parameter has another name."""
_NOTES = {
    ("fieldmap", "plot"): "Draw the map with the track to field.png (true or false) [true].",
    ("preview", "video"): "Also render the drive to this file in the dataset (NAME.mp4).",
    ("project", "overlay"): "Also write colour overlays to overlays/... (true or false).",
}
"""Keys whose value is not the command-line option's (a switch instead of a file name)."""


def pipeline_keys() -> dict[str, dict[str, Key]]:
    """Return every stage's `[pipeline.<stage>]` keys: {stage: {key: Key}}.

    A key is the command-line option's name without `--`; `size` sets the views' `width`
    and `height`.
    """
    out: dict[str, dict[str, Key]] = {}
    for stage, hints in option_names(by="param").items():
        back = {v: k for k, v in _RENAMED.get(stage, {}).items()}
        keys: dict[str, Key] = {}
        for param, hint in hints.items():
            if stage == "views" and param in ("width", "height"):
                continue
            key = back.get(param, param.replace("_", "-"))
            keys[key] = Key(param, hint, _NOTES.get((stage, key)))
        if stage == "views":
            keys["size"] = Key("size", tuple[int, int])
        out[stage] = dict(sorted(keys.items()))
    return out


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


def option_names(by: str = "key") -> dict[str, dict[str, Any]]:
    """Return the options of every stage: {stage: {key: type hint}}.

    `by="key"`: the `[pipeline.<stage>]` keys (the command-line names); `by="param"`: the
    stage parameters they set.
    """
    if by == "key":
        return {st: {k: v.hint for k, v in keys.items()} for st, keys in pipeline_keys().items()}
    project = _hints(SceneOptions, skip=("field",)) | _hints(
        project_dataset,
        skip=(
            "dataset",
            "scene",
            "jobs",
            "advance",
            "overwrite",
            "refine",
            "ignore_band",
            "boundary",
        ),
    )
    return {
        "extract": {
            **_hints(ExtractOptions, skip=("field", "track_only")),
            **_hints(_extract_options),
        },
        "fieldmap": {**_hints(Geometry), **_hints(_fieldmap_options)},
        "project": {**project, **_hints(_project_options)},
        "views": {**_hints(_views_options), **_hints(Sampling)},
        "preview": _hints(_preview_options),
    }


def _loosen(value: Any, hint: Any, where: str) -> Any:
    """Return a value in the command line's syntax as TOML values: `"640x480"` -> [640, 480].

    Numbers become one-element lists where a list is expected, `"a,b"` lists, `"lo:hi"`
    intervals and `WxH` sizes; TOML datetimes ISO 8601 text. Anything else is left for
    `_coerce` to check.
    """
    if isinstance(value, datetime.datetime | datetime.date):
        return value.isoformat()
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        alts = [a for a in typing.get_args(hint) if a is not type(None)]
        return _loosen(value, alts[0], where) if len(alts) == 1 else value
    if origin is not tuple:
        return value
    args = typing.get_args(hint)
    variadic = len(args) == 2 and args[1] is Ellipsis
    if variadic and typing.get_origin(args[0]) is tuple:  # a list of intervals
        items = value if isinstance(value, list | tuple) else [value]
        return [_loosen(v, args[0], where) for v in items]
    if isinstance(value, str):
        sep = "x" if args == (int, int) else (":" if ":" in value else ",")
        try:
            kind = int if args and args[0] is int else float
            return [kind(v) for v in value.lower().split(sep)]
        except ValueError:
            raise PipelineError(f"{where}: cannot read {value!r} (see docs/cli.md)") from None
    if variadic and isinstance(value, int | float) and not isinstance(value, bool):
        return [value]
    return value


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
    known = pipeline_keys()
    stage_opts: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {"stages": STAGES, "field": None, "jobs": None}
    run_on: dict[str, str | None] = {"executor": None, "scheduler": None}
    for key, value in table.items():
        here = f"{where}: [pipeline].{key}"
        if key in known:
            if not isinstance(value, dict):
                raise PipelineError(f"{where}: [pipeline.{key}] must be a table")
            stage_opts[key] = {}
            seen: dict[str, str] = {}
            for name, v in value.items():
                spot = f"{where}: [pipeline.{key}].{name}"
                k = name.replace("_", "-")
                if k not in known[key]:
                    renamed = {p.param: n for n, p in known[key].items()}.get(name)
                    if key == "views" and name in ("width", "height"):
                        renamed = "size"
                    hint = f"; it is named {renamed} (the command line's --{renamed})"
                    raise PipelineError(
                        f"{spot}: unknown option"
                        + (hint if renamed else f"; expected one of {', '.join(known[key])}")
                    )
                if k in seen:
                    raise PipelineError(f"{spot}: given twice (as {seen[k]} too)")
                seen[k] = name
                option = known[key][k]
                loose = _loosen(v, option.hint, spot)
                stage_opts[key][option.param] = _coerce(loose, option.hint, spot)
            if "size" in stage_opts[key]:
                w, h = stage_opts[key].pop("size")
                stage_opts[key] |= {"width": w, "height": h}
            if key == "project":
                _check_project(stage_opts[key], f"{where}: [pipeline.project]")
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


def _check_project(opts: dict[str, Any], where: str) -> None:
    """Check the project table's refinement and band now, not after extract has run."""
    try:
        project_refine(opts)
        project_boundary(opts)
        check_far_field(opts.get("far_field"))
    except AutolabelError as err:
        raise PipelineError(f"{where}: {err}") from err


def project_refine(
    opts: dict[str, Any],
) -> tuple[DriveRefine | None, Band | Literal[False] | None]:
    """Return the refinement and the ignore band that a project table's options give.

    `opts` holds `refine`, `cue`, `refine_range` (m, deg), `refine_window` (s) and
    `ignore_band` ("0.05", "3px", "none") as the command line gives them; absent ones take
    their defaults. The band is None when not given and False for "none".
    """
    refine = bool(opts.get("refine", False))
    extra = [k for k in ("refine_range", "refine_window") if opts.get(k) is not None]
    if opts.get("cue") is not None and opts.get("boundary") != "image":
        extra.insert(0, "cue")
    if not refine and extra:
        need = "--refine or --boundary image" if extra[0] == "cue" else "--refine"
        raise ProjectError(f"--{extra[0].replace('_', '-')} needs {need}")
    drive = None
    if refine:
        cue = Cue.parse(str(opts.get("cue") or "learned"))
        window = opts.get("refine_window")
        drive = DriveRefine(cue=str(cue), window_s=3.0 if window is None else float(window))
        span = opts.get("refine_range")
        if span is not None:
            m, deg = (float(v) for v in span)
            if not (m > 0 and deg > 0):
                raise ProjectError(
                    f"--refine-range {m:g} {deg:g}: give two values > 0 (m, degrees)"
                )
            drive = dataclasses.replace(drive, lateral_m=m, heading_deg=deg)
    text = opts.get("ignore_band")
    band: Band | Literal[False] | None = None
    if text is not None:
        band = False if str(text).strip().lower() == "none" else Band.parse(str(text))
    return drive, band


def project_boundary(opts: dict[str, Any]) -> Boundary | None:
    """Return the boundaries that a project table's options give; None when none is given.

    `opts` holds `boundary` (strips, image), `boundary_band` (m), `boundary_uncertain`
    (keep, ignore) and `cue` as the command line gives them.
    """
    mode = opts.get("boundary")
    extra = [k for k in ("boundary_band", "boundary_uncertain") if opts.get(k) is not None]
    if extra and mode != "image":
        raise ProjectError(f"--{extra[0].replace('_', '-')} needs --boundary image")
    if mode is None:
        return None
    band = opts.get("boundary_band")
    return Boundary(
        str(mode),
        DEFAULT_BAND if band is None else float(band),
        str(opts.get("cue") or "learned"),
        str(opts.get("boundary_uncertain") or "keep"),
    )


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
            if isinstance(value, dict):  # one spelling of each key, so a file can update it
                value = {k.replace("_", "-"): v for k, v in value.items()}
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                value = {**merged[key], **value}
            merged[key] = value
    return parse_options(merged, where=" + ".join(t[1] for t in tables))
