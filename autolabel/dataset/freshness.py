"""Whether a stage's outputs still hold: commands that read them refuse stale or cut-short ones.

A stage entry that is not `complete` (a run cut short, or marked `stale` when an input it used
changed, as `calibrate --apply` does for the mount) has outputs that do not match the dataset:
exporting, scoring or drawing them would ship labels of the old inputs without a word. A split
by section holds for the labelled extent it guarded: masks made later with a longer look-ahead
label ground across its guard band, so the kept frames of two splits would share ground.
"""

from __future__ import annotations

from collections.abc import Iterable

from autolabel.dataset.manifest import Dataset
from autolabel.errors import AutolabelError

REDO = {
    "extract": "autolabel extract",
    "fieldmap": "autolabel fieldmap --dataset",
    "project": "autolabel project",
    "views": "autolabel views",
    "preview": "autolabel preview",
    "split": "autolabel split",
}
"""The command that brings each stage up to date."""
EXTENT_STAGES = ("project", "views")
"""Stages whose masks label ground up to their `extent_m` ahead of the base."""
DEFAULT_EXTENT = 5.0
"""The look-ahead (m) the stages use when none is recorded."""


def require_current(
    ds: Dataset, stages: Iterable[str], error: type[AutolabelError], reading: str
) -> None:
    """Raise `error` when one of `stages` ran but is stale or incomplete.

    Args:
        ds: The dataset.
        stages: The stages whose outputs the caller reads (a stage that never ran passes).
        error: The caller's error class.
        reading: What the caller does with them, for the message (e.g. 'export').
    """
    for name in stages:
        entry = ds.stage(name)
        if entry is None or entry.get("complete"):
            continue
        why = entry.get("stale")
        state = f"stale ({why})" if why else "incomplete (a run was cut short or failed)"
        command = f"{REDO.get(name, f'autolabel {name}')} {ds.root}"
        fix = f"'{command} --overwrite'" if why else f"'{command}' (it resumes)"
        raise error(
            f"{ds.root}: the {name} stage is {state}, so {reading} would read outputs that do "
            f"not match the dataset; run {fix} first"
        )


def labelled_extent(ds: Dataset) -> float:
    """Return the longest look-ahead (m) any stage's masks were, or are being, made with.

    Before any stage labelled: the rig's `[field] extent_m`, which the project stage defaults to.
    """
    extents = [
        float(ds.stage_params(name).get("extent_m") or DEFAULT_EXTENT)
        for name in EXTENT_STAGES
        if ds.stage(name) is not None
    ]
    if extents:
        return max(extents)
    rig_field = (ds.manifest().get("rig") or {}).get("field") or {}
    return float(rig_field.get("extent_m") or DEFAULT_EXTENT)  # what project will default to


def require_split_guard(ds: Dataset, error: type[AutolabelError]) -> None:
    """Raise `error` when a section split guarded less ground than the masks now label."""
    params = ds.stage_params("split")
    if params.get("by") != "section":
        return
    guarded = float(params.get("extent_m", params.get("guard_m", 0.0)))
    extent = labelled_extent(ds)
    if extent > guarded + 1e-9:
        raise error(
            f"{ds.root}: the split guarded {guarded:g} m of labelled ground, but the masks now "
            f"label {extent:g} m ahead, so kept frames of two splits could share labelled "
            f"ground; run 'autolabel split {ds.root} --by section --overwrite' "
            "(its guard follows the extent)"
        )
