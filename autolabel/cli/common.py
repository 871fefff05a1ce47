"""Pieces every command shares: the error boundary, progress bars and common options."""

from __future__ import annotations

import contextlib
import errno
import importlib
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import click
from tqdm import tqdm

from autolabel.errors import AutolabelError

F = TypeVar("F", bound=Callable[..., Any])

Advance = Callable[[int], None]
"""A progress callback: advance the bar by n units of work."""


class Group(click.Group):
    """A click group that turns `AutolabelError` into one line on stderr and exit code 1.

    Its commands can be registered lazily (`lazy`: name -> "module:attribute"): a command's
    module, and the libraries it needs, are imported only when that command runs, so
    `autolabel project` does not pay for the demo's or the exports' imports.
    """

    def __init__(
        self,
        *args: Any,
        lazy: dict[str, str] | None = None,
        summaries: dict[str, str] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.lazy: dict[str, str] = dict(lazy or {})
        self.summaries: dict[str, str] = dict(summaries or {})

    def list_commands(self, ctx: click.Context) -> list[str]:
        """Return every command's name, loaded or not."""
        return sorted({*self.commands, *self.lazy})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        """Return a command, importing its module the first time it is asked for."""
        if cmd_name not in self.commands and cmd_name in self.lazy:
            module, attr = self.lazy[cmd_name].split(":")
            command = getattr(importlib.import_module(module), attr)
            self.add_command(command, cmd_name)
        return self.commands.get(cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """List the commands as click does, from `summaries` for those not imported yet.

        So `autolabel --help` imports no command's module (0.2 s instead of 1.2 s).
        """
        names = self.list_commands(ctx)
        if not names:
            return
        limit = formatter.width - 6 - max(len(n) for n in names)
        rows = []
        for name in names:
            if name not in self.commands and name in self.summaries:
                summary = click.Command(name, help=self.summaries[name])
                rows.append((name, summary.get_short_help_str(limit)))
                continue
            command = self.get_command(ctx, name)
            if command is not None and not command.hidden:
                rows.append((name, command.get_short_help_str(limit)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def loaded(self) -> dict[str, click.Command]:
        """Return every command, all imported (for the docs and the tests)."""
        ctx = click.Context(self)
        return {name: c for name in self.list_commands(ctx) if (c := self.get_command(ctx, name))}

    def invoke(self, ctx: click.Context) -> Any:
        """Run the command; report user mistakes as one line instead of a traceback.

        Exit codes (docs/cli.md): 0 ok, 1 an input or data problem the user can fix, 2 a usage
        error (click's own), 3 the environment (disk full, permission, the OS), 130 interrupted.
        """
        try:
            return super().invoke(ctx)
        except AutolabelError as err:
            click.echo(f"autolabel: error: {err}", err=True)
            ctx.exit(exit_code(err))
        except OSError as err:
            click.echo(f"autolabel: error: {os_error_line(err)}", err=True)
            ctx.exit(exit_code(err))
        except KeyboardInterrupt:
            click.echo("autolabel: interrupted; finished work is kept, re-run to resume", err=True)
            ctx.exit(INTERRUPTED)


OK, DATA, USAGE, ENVIRONMENT, INTERRUPTED = 0, 1, 2, 3, 130
"""The exit codes every command uses (docs/cli.md)."""
_INPUT_ERRNOS = {errno.ENOENT, errno.ENOTDIR, errno.EISDIR}
"""OS errors that name a missing or mistaken input path: the user's to fix (exit 1)."""


def exit_code(err: BaseException) -> int:
    """Return the exit code of an error (docs/cli.md).

    3 when an OS error of the machine is behind it (a full disk, a permission, a read-only
    filesystem), else 1: an autolabel error (input or data the user can fix), or an OS error
    naming a missing path.
    """
    seen: BaseException | None = err
    while seen is not None:
        if isinstance(seen, OSError):
            return DATA if seen.errno in _INPUT_ERRNOS else ENVIRONMENT
        seen = seen.__cause__
    return DATA


_OS_HINTS = {
    errno.ENOSPC: "free space and re-run to resume",
    errno.EDQUOT: "free space (the disk quota is full) and re-run to resume",
    errno.EFBIG: "the file is larger than this filesystem or a limit allows; write elsewhere",
    errno.EROFS: "the filesystem is read-only; give an output folder you can write",
    errno.EACCES: "permission denied; give an output folder you can write, or fix its mode",
    errno.EPERM: "not permitted; give an output folder you can write, or fix its mode",
    errno.EMFILE: "too many open files; raise the limit (ulimit -n) or use fewer --jobs",
}


def os_error_line(err: OSError) -> str:
    """Return one line for an error of the operating system: the path, the cause, what to do."""
    where = err.filename or "a file"
    if err.filename2:
        where = f"{where} -> {err.filename2}"
    cause = err.strerror or str(err)
    hint = _OS_HINTS.get(err.errno or 0, "fix the cause and re-run; finished work is kept")
    return f"{where}: {cause.lower()}: {hint}"


def as_recorded(
    ctx: click.Context, given: dict[str, Any], recorded: dict[str, Any] | None
) -> dict[str, Any]:
    """Return a stage's options: those given, and for the rest the ones it last ran with.

    An option counts as given when it came from the command line (or the environment), not
    from its default; `recorded` is what the stage recorded (None: it has not run), keyed as
    `given`. So a plain re-run resumes with the recorded options instead of refusing.
    """
    if not recorded:
        return given
    out = dict(given)
    for name in given:
        source = ctx.get_parameter_source(name)
        if name in recorded and source in (None, click.core.ParameterSource.DEFAULT):
            out[name] = recorded[name]
    return out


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
    """Show progress on stderr and yield its advance callback; nothing when quiet.

    On a terminal a live bar; elsewhere (a log file, CI, a cluster job) a plain line now and
    then (`LINE_EVERY_S`), so logs stay readable.
    """
    if quiet:
        yield _no_progress
        return
    if not sys.stderr.isatty():
        lines = _Lines(total, desc, unit)
        yield lines.update
        lines.close()
        return
    with tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True) as bar:
        yield bar.update


LINE_EVERY_S = 30.0
"""Seconds between progress lines when stderr is not a terminal."""


class _Lines:
    """Progress as plain lines: one at the start, at most one per `LINE_EVERY_S`, one at the end."""

    def __init__(self, total: int | None, desc: str, unit: str) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.n = 0
        self.start = self.last = time.monotonic()
        of = f" of {total}" if total else ""
        click.echo(f"{desc}: started{of} {unit}", err=True)

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self.last >= LINE_EVERY_S:
            self.last = now
            self._say(now)

    def close(self) -> None:
        if self.n:
            self._say(time.monotonic())

    def _say(self, now: float) -> None:
        done = f"{self.n}/{self.total}" if self.total else str(self.n)
        rate = self.n / max(now - self.start, 1e-9)
        click.echo(f"{self.desc}: {done} {self.unit} ({rate:.1f} {self.unit}/s)", err=True)


def frame_total(dataset: Path) -> int | None:
    """Return a dataset's frame count, a progress bar's total (`Dataset.frame_count`)."""
    from autolabel.dataset import Dataset  # here: `autolabel --help` needs no pyarrow

    return Dataset(dataset).frame_count()


def say(quiet: bool, message: str) -> None:
    """Print a summary line on stderr unless quiet."""
    if not quiet:
        click.echo(message, err=True)


def _no_progress(n: int = 1) -> None:
    """Advance no bar (quiet)."""
