"""Options several commands share, as small decorators (each takes the command's own help).

A shared option keeps one name, type and meaning on every command; the help text says what it
does for that command. Path types: an existing file or folder to read, or one to write.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, TypeVar

import click

from autolabel import png
from autolabel.errors import ExtractError
from autolabel.field.terrain_fit import GROUNDS
from autolabel.stages.executors import EXECUTORS, use_executor
from autolabel.stages.extract.frames import parse_time_bound

F = TypeVar("F", bound=Callable[..., Any])


class Decorator(Protocol):
    """What an option factory returns: a decorator that keeps the command's type."""

    def __call__(self, f: F, /) -> F:
        """Return the command `f` with the option added."""
        ...


FILE = click.Path(dir_okay=False, exists=True, path_type=Path)
"""An existing file to read."""
FOLDER = click.Path(file_okay=False, exists=True, path_type=Path)
"""An existing folder to read."""
NEW_FILE = click.Path(dir_okay=False, path_type=Path)
"""A file to write."""
NEW_FOLDER = click.Path(file_okay=False, path_type=Path)
"""A folder to write (or resume)."""


msg_dir_option = click.option(
    "--msg-dir",
    type=FOLDER,
    default=None,
    help="Folder of .msg files (<package>/msg/<Name>.msg) for ROS 2 bags without definitions.",
)
"""Add `--msg-dir`: message definitions for bags that carry none (info, extract)."""


def _quiet(ctx: click.Context, param: click.Parameter, value: bool) -> bool:
    """Return the command's --quiet, or the group's (`autolabel -q COMMAND`)."""
    return bool(value or ctx.find_root().params.get("quiet"))


def quiet_option(f: F) -> F:
    """Add `--quiet`: no progress bars, no summary (also `autolabel -q COMMAND`)."""
    return click.option(
        "--quiet", "-q", is_flag=True, callback=_quiet, help="Silence progress bars and summaries."
    )(f)


class TimeBoundType(click.ParamType):  # type: ignore[type-arg]
    """Seconds from a recording's start, or an absolute ISO 8601 time."""

    name = "S|TIME"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        """Return the seconds (float) or the checked ISO 8601 text."""
        name = param.name if param is not None and param.name else "start"
        try:
            return parse_time_bound(value, name)
        except ExtractError as err:
            self.fail(str(err).split(": ", 1)[-1], param, ctx)


def time_window_options(what: str) -> Decorator:
    """Add `--start` and `--end`: seconds from the start of `what`, or absolute times."""

    def add(f: F) -> F:
        for flag, verb in (("--end", "after"), ("--start", "before")):
            f = click.option(
                flag,
                type=TimeBoundType(),
                default=None,
                metavar="S|TIME",
                help=f"Skip frames {verb} S seconds from the start of {what}, or {verb} an "
                "absolute TIME (2024-06-01T10:15:30Z; UTC unless it names a zone, as "
                "`autolabel info` prints).",
            )(f)
        return f

    return add


def jobs_option(f: F) -> F:
    """Add `--jobs N`: worker processes (default: all cores)."""
    return click.option(
        "--jobs",
        "-j",
        type=click.IntRange(min=1),
        default=None,
        help="Worker processes (default: all cores).",
    )(f)


def recordings_from_option(f: F) -> F:
    """Add `--recordings-from FILE`: a list of recordings, one path or glob a line."""
    return click.option(
        "--recordings-from",
        type=FILE,
        default=None,
        help="File listing recordings, one path or glob pattern a line (# comments); "
        "added after the RECORDINGS given.",
    )(f)


def png_level_option(f: F) -> F:
    """Add `--png-level N`: the compression of every PNG the command writes (0-9)."""

    def set_level(ctx: click.Context, param: click.Parameter, value: int | None) -> None:
        if value is not None:
            png.set_level(value)

    return click.option(
        "--png-level",
        type=click.IntRange(0, 9),
        default=None,
        expose_value=False,
        callback=set_level,
        help=f"PNG compression, 0 (fastest, largest) to 9 (smallest) (default "
        f"{png.DEFAULT_LEVEL}); lossless at every level.",
    )(f)


def output_option(help: str, *, folder: bool = False, required: bool = False) -> Decorator:
    """Add `-o/--output`: the file (or folder) the command writes."""
    kind = NEW_FOLDER if folder else NEW_FILE
    if required:  # no default at all: click 8.3+ takes an explicit None as a given value
        return click.option("-o", "--output", type=kind, required=True, help=help)
    return click.option("-o", "--output", type=kind, default=None, help=help)


def rig_option(help: str) -> Decorator:
    """Add `--rig RIG.toml`."""
    return click.option("--rig", type=FILE, default=None, help=help)


def ground_option(help: str) -> Decorator:
    """Add `--ground plane|track|survey`: the surface the rays meet (`stages.grounds`)."""
    return click.option("--ground", type=click.Choice(GROUNDS), default=None, help=help)


def field_option(help: str) -> Decorator:
    """Add `--field FILE`: a field map GeoJSON or a centreline survey (CSV/GeoJSON)."""
    return click.option("--field", type=FILE, default=None, help=help)


def overwrite_option(help: str) -> Decorator:
    """Add `--overwrite`: let the command replace work done with other parameters."""
    return click.option("--overwrite", is_flag=True, help=help)


def geometry_option(choices: tuple[str, ...], default: str | None, help: str) -> Decorator:
    """Add `--geometry local|map`: the ground labels' model."""
    return click.option(
        "--geometry", type=click.Choice(choices), default=default, show_default=True, help=help
    )


def extent_option(help: str) -> Decorator:
    """Add `--extent M`: the look-ahead of the labels, metres."""
    return click.option("--extent", type=float, default=None, help=help)


def row_options(spacing: str, width: str, each_side: str, *, strict: bool = False) -> Decorator:
    """Add `--lane-spacing`, `--crop-width` and `--rows-each-side` (metres, and a count).

    `strict` checks the ranges in click (widths > 0, a count >= 0); without it the library
    checks them and says what is wrong in its own words.
    """
    length: Any = click.FloatRange(min=0, min_open=True) if strict else float
    count: Any = click.IntRange(min=0) if strict else int

    def add(f: F) -> F:
        f = click.option("--rows-each-side", type=count, default=None, help=each_side)(f)
        f = click.option("--crop-width", type=length, default=None, help=width)(f)
        return click.option("--lane-spacing", type=length, default=None, help=spacing)(f)

    return add


def video_option(help: str, **kwargs: Any) -> Decorator:
    """Add `--video FILE.mp4`: also render the drive with its overlays."""
    kwargs.setdefault("type", NEW_FILE)
    return click.option("--video", default=None, help=help, **kwargs)


def _executor_flags(f: F) -> F:
    f = click.option(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="A running Dask scheduler (e.g. tcp://host:8786); implies --executor dask.",
    )(f)
    return click.option(
        "--executor",
        type=click.Choice(EXECUTORS),
        default=None,
        help="Where per-frame work runs: serial, process (default: --jobs processes) or dask "
        "(a local cluster of --jobs workers, or --scheduler's; pip install 'autolabel[dask]').",
    )(f)


def executor_options(f: F) -> F:
    """Add `--executor` and `--scheduler`, and run the command on that executor."""

    @functools.wraps(f)
    def run_on(*args: Any, executor: str | None, scheduler: str | None, **kwargs: Any) -> Any:
        with use_executor(executor or ("dask" if scheduler else "process"), scheduler):
            return f(*args, **kwargs)

    return _executor_flags(run_on)  # type: ignore[return-value]


def executor_flags(f: F) -> F:
    """Add `--executor` and `--scheduler` as plain parameters (for `run`, which plumbs them)."""
    return _executor_flags(f)
