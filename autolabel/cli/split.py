"""`autolabel split`: train/val/test splits without leakage, as a `split` column."""

from __future__ import annotations

from pathlib import Path

import click

from autolabel.cli.common import say
from autolabel.cli.options import FOLDER, overwrite_option, quiet_option
from autolabel.stages.split import DEFAULT_SECTION, MODES, SPLITS, split_dataset


def _fractions(ctx: click.Context, param: click.Parameter, value: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r}: give train,val,test, e.g. 0.7,0.15,0.15") from None


@click.command()
@click.argument("dataset", type=FOLDER)
@click.option(
    "--by",
    type=click.Choice(MODES),
    default="recording",
    show_default=True,
    help="Keep apart whole recordings, whole field rows, or stretches along the rows.",
)
@click.option(
    "--section-length",
    type=float,
    default=None,
    help=f"Length of the stretches of --by section, m [{DEFAULT_SECTION:g}].",
)
@click.option(
    "--fractions",
    default="0.7,0.15,0.15",
    show_default=True,
    callback=_fractions,
    help="Shares of the frames for train,val,test.",
)
@click.option(
    "--guard",
    type=float,
    default=None,
    help="Drop frames this close (m) to a change of split along a row (--by section; "
    "default: the labelled extent of the masks).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the draw (recorded).")
@overwrite_option("Split again with other parameters.")
@quiet_option
def split(
    dataset: Path,
    by: str,
    section_length: float | None,
    fractions: tuple[float, ...],
    guard: float | None,
    seed: int,
    overwrite: bool,
    quiet: bool,
) -> None:
    """Add a split column (train/val/test) to frames.parquet and views.parquet.

    Views inherit their frame's split. With --by section, frames near a boundary between
    stretches of different splits get no split (guard frames), so no labelled ground is in two.
    """
    r = split_dataset(
        dataset,
        by,
        section_length=section_length,
        fractions=fractions,
        seed=seed,
        guard=guard,
        overwrite=overwrite,
    )
    parts = ", ".join(
        f"{s} {r.frames[s]} frames" + (f" ({r.views[s]} views)" if r.views else "") for s in SPLITS
    )
    say(
        quiet,
        f"split by {by}: {parts}; {r.guard_frames} guard frames dropped, "
        f"{r.unassigned_frames} frames without a row pose",
    )
