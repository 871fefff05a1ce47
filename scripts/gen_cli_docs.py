"""Regenerate docs/cli.md from the commands' own --help (tests/test_docs.py keeps it in step)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from autolabel.cli import main

HEADER = """# Command-line reference

Generated from each command's `--help` by `python scripts/gen_cli_docs.py`; a test fails when
this page and the commands drift apart. Angles are degrees and distances metres at the command
line; see [conventions](conventions.md).

Exit codes, the same for every command:

- 0: done.
- 1: a bug in autolabel; the traceback is printed (please report it).
- 2: a mistake in the input or a problem of the machine (a bad option or file, a missing
  topic, a full disk); one line on stderr says what, where, and what to do.
- 130: interrupted (Ctrl-C); finished work is kept, re-run the same command to resume.

Progress goes to stderr: a live bar on a terminal, a plain line every 30 s elsewhere (a log
file, CI, a cluster job); `-q` silences it and the summary lines.
"""


def command_help(name: str | None) -> str:
    """Return the --help text of `autolabel NAME` (or of the group) at a fixed width."""
    cmd: click.Command = main if name is None else main.commands[name]
    settings = {"terminal_width": 100, "max_content_width": 100, **main.context_settings}
    parent = click.Context(main, info_name="autolabel", **settings) if name is not None else None
    ctx = click.Context(cmd, info_name=name or "autolabel", parent=parent, **settings)
    return cmd.get_help(ctx)


def render() -> str:
    """Return the whole reference page."""
    parts = [HEADER, "## autolabel\n", "```text", command_help(None), "```\n"]
    for name in sorted(main.commands):
        parts += [f"## autolabel {name}\n", "```text", command_help(name), "```\n"]
    return "\n".join(parts)


if __name__ == "__main__":
    out = Path(__file__).resolve().parents[1] / "docs" / "cli.md"
    out.write_text(render(), encoding="utf-8")
    sys.stderr.write(f"wrote {out}\n")
