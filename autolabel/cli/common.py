"""Pieces every command shares: the error boundary, progress bars and common options."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import click
from tqdm import tqdm

from autolabel.dataset import Dataset
from autolabel.errors import AutolabelError

F = TypeVar("F", bound=Callable[..., Any])

Advance = Callable[[int], None]
"""A progress callback: advance the bar by n units of work."""


class Group(click.Group):
    """A click group that turns `AutolabelError` into one line on stderr and exit code 2."""

    def invoke(self, ctx: click.Context) -> Any:
        """Run the command; report user mistakes as one line instead of a traceback."""
        try:
            return super().invoke(ctx)
        except AutolabelError as err:
            click.echo(f"autolabel: error: {err}", err=True)
            ctx.exit(2)
        except KeyboardInterrupt:
            click.echo("autolabel: interrupted; finished work is kept, re-run to resume", err=True)
            ctx.exit(130)


def default_jobs(jobs: int | None) -> int:
    """Return `jobs`, or the number of cores this process may use."""
    if jobs:
        return jobs
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def progress(total: int | None, desc: str, quiet: bool, unit: str = "it") -> Iterator[Advance]:
    """Show a progress bar on stderr (none when quiet) and yield its advance callback."""
    if quiet:
        yield _no_progress
        return
    with tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True) as bar:
        yield bar.update


def frame_total(dataset: Path) -> int | None:
    """Return a dataset's frame count, a progress bar's total (`Dataset.frame_count`)."""
    return Dataset(dataset).frame_count()


def say(quiet: bool, message: str) -> None:
    """Print a summary line on stderr unless quiet."""
    if not quiet:
        click.echo(message, err=True)


def _no_progress(n: int = 1) -> None:
    """Advance no bar (quiet)."""
