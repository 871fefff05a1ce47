"""Regenerate docs/cli.md from the commands' own --help (tests/test_docs.py keeps it in step)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from autolabel.cli import main
from autolabel.stages.options import pipeline_keys

HEADER = """# Command-line reference

Generated from each command's `--help` by `python scripts/gen_cli_docs.py`; a test fails when
this page and the commands drift apart. Angles are degrees and distances metres at the command
line; see [conventions](conventions.md).

Exit codes, the same for every command:

| code | meaning | what to do |
|---|---|---|
| 0 | done | |
| 1 | a problem of the input or the data the user can fix: a file that is not a recording, a missing topic, a malformed rig or survey, a dataset that lacks a stage, a split or export that would be empty | one line on stderr names the file, topic or option and says what to do |
| 2 | a usage error: an unknown option, a missing argument, a value of the wrong type (click's own message and usage line) | see `autolabel COMMAND --help` |
| 3 | the environment: a full disk or quota, a permission, a read-only filesystem, too many open files | free space or fix the permission and re-run; finished work is kept |
| 130 | interrupted (Ctrl-C) | re-run the same command to resume; finished work is kept |

A bug in autolabel is none of these: Python prints its traceback (and exits with 1); please
report it. `autolabel -q COMMAND ...` is `COMMAND ... -q` for every command.

Progress goes to stderr: a live bar on a terminal, a plain line every 30 s elsewhere (a log
file, CI, a cluster job); `-q` silences it and the summary lines.
"""


def command_help(name: str | None) -> str:
    """Return the --help text of `autolabel NAME` (or of the group) at a fixed width."""
    cmd: click.Command = main if name is None else main.loaded()[name]
    settings = {"terminal_width": 100, "max_content_width": 100, **main.context_settings}
    parent = click.Context(main, info_name="autolabel", **settings) if name is not None else None
    ctx = click.Context(cmd, info_name=name or "autolabel", parent=parent, **settings)
    return cmd.get_help(ctx)


PIPELINE = """## The `[pipeline]` table of `autolabel run`

`autolabel run` (and `autolabel demo`) take each stage's options from the rig's `[pipeline]`
table, or from `--options FILE.toml` holding the same table. Top-level keys: `field` (the
survey, relative to the file), `stages` (a list), `jobs`, `executor`, `scheduler`. Each stage
has its own table, `[pipeline.<stage>]`, whose keys are that command's options without `--`
(`every-distance`, or `every_distance`), with the same units and the same value syntax
(`size = "640x480"`, `yaw-range = ["-15:-5", "5:15"]`) or the TOML equivalent (`size = [640,
480]`, `yaw-range = [[-15, -5], [5, 15]]`; a switch is `true`/`false`). A misspelt key is an
error that lists the valid ones. A key left out takes its default (where the help says "as
last run", that is the command's re-run; the table is the whole run). The meaning of each key
is its option's help:
"""


def pipeline_tables() -> str:
    """Return the `[pipeline]` section: every stage's keys with their option's help."""
    parts = [PIPELINE]
    for stage, keys in pipeline_keys().items():
        helps = {
            o.removeprefix("--"): (p.help or "")
            for p in main.loaded()[stage].params
            if isinstance(p, click.Option)
            for o in p.opts
        }
        parts += [f"### `[pipeline.{stage}]`\n", "| key | meaning |", "|---|---|"]
        for key, option in keys.items():
            text = (option.note or helps[key]).replace("|", "\\|")
            parts.append(f"| `{key}` | {text} |")
        parts.append("")
    return "\n".join(parts)


def render() -> str:
    """Return the whole reference page."""
    parts = [HEADER, "## autolabel\n", "```text", command_help(None), "```\n"]
    for name in sorted(main.loaded()):
        parts += [f"## autolabel {name}\n", "```text", command_help(name), "```\n"]
    parts.append(pipeline_tables())
    return "\n".join(parts)


if __name__ == "__main__":
    out = Path(__file__).resolve().parents[1] / "docs" / "cli.md"
    out.write_text(render(), encoding="utf-8")
    sys.stderr.write(f"wrote {out}\n")
