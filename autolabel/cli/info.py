"""`autolabel info`: what recordings hold, topic by topic, and what extract would use."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import click

from autolabel.cli.common import progress
from autolabel.cli.options import msg_dir_option, quiet_option
from autolabel.recording.info import describe_recordings
from autolabel.recording.msgdefs import types_from_dir
from autolabel.recording.topics import spelled

_recordings = click.argument("recordings", nargs=-1, required=True, type=click.Path(path_type=Path))


def _time(ns: int | None) -> str:
    if ns is None:
        return "-"
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]


def _clock(ns: int | None) -> str:
    """Return a time of day, UTC, to the millisecond (a topic's first or last message)."""
    return _time(ns)[11:] if ns is not None else "-"


@click.command()
@_recordings
@msg_dir_option
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@quiet_option
def info(recordings: tuple[Path, ...], msg_dir: Path | None, as_json: bool, quiet: bool) -> None:
    """List the topics of RECORDINGS with types, counts, rates and time ranges.

    The last column marks what `autolabel extract` can use (image, camera_info, fix, heading)
    and the summary says which topic it would pick when none is given.
    """
    types = types_from_dir(msg_dir) if msg_dir else None
    with progress(None, "reading", quiet, unit="msg") as advance:
        summaries = describe_recordings(recordings, types, advance)
    if as_json:
        click.echo(json.dumps([s.to_dict() for s in summaries], indent=2))
        return
    for s in summaries:
        span = (
            ""
            if s.start_ns is None or s.end_ns is None
            else f" ({(s.end_ns - s.start_ns) / 1e9:.1f} s)"
        )
        click.echo(f"{s.recording.name}  [{s.recording.container}]  {s.recording}")
        click.echo(f"  {_time(s.start_ns)} .. {_time(s.end_ns)} UTC{span}")
        for line in s.damage:
            click.echo(f"  cut short or damaged: {line}")
        names = [spelled(t.msgtype, s.recording.container) for t in s.topics]
        width = max([len(t.name) for t in s.topics] + [5])
        twidth = max([len(t) for t in names] + [4])
        click.echo(
            f"  {'topic':<{width}}  {'type':<{twidth}}  {'count':>7}  {'rate':>9}  "
            f"{'first .. last (UTC)':<28}  use"
        )
        for t, kind in zip(s.topics, names, strict=True):
            rate = "" if t.rate_hz is None else f"{t.rate_hz:.2f} Hz"
            span = f"{_clock(t.first_ns)} .. {_clock(t.last_ns)}" if t.count else ""
            click.echo(
                f"  {t.name:<{width}}  {kind:<{twidth}}  {t.count:>7}  {rate:>9}  "
                f"{span:<28}  {t.use}"
            )
        if len(s.headings) > 1:
            click.echo("  heading candidates, best first:")
        for i, c in enumerate(s.headings if len(s.headings) > 1 else [], 1):
            earth = "earth-referenced" if c.earth_referenced else "not earth-referenced"
            frames = f"frame {c.frame_id or '(none)'!r}"
            if c.world_frame:
                frames += f" in {c.world_frame!r}"
            click.echo(f"    {i}. {c.topic}: {c.source}, {frames}, {earth}")
        for kind, chosen in s.choice.items():
            click.echo(f"  {kind}: {chosen}")
    timed = [s for s in summaries if s.start_ns is not None]
    if len(timed) > 1:
        spans = ", ".join(
            f"{s.recording.name} {_time(s.start_ns)} .. {_time(s.end_ns)}" for s in timed
        )
        click.echo(
            f"{len(timed)} separate drives (their times do not overlap; extract keeps each "
            f"as its own recording): {spans} UTC"
        )
