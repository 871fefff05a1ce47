"""What a re-run may skip: a stage recorded complete whose inputs and outputs are unchanged.

A stage that completed records its parameters, its counts and what its field map was made
from (`field_inputs`); a later run with the same ones, whose outputs all still exist, returns
those counts at once (`completed_counts`), so a complete dataset resumes without building a
field map or a camera table, starting a worker or decoding a file.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from autolabel.dataset import FRAMES, Dataset
from autolabel.field.geometry import Geometry
from autolabel.field.io import is_field_geojson
from autolabel.rig import parse_field


def completed_counts(
    ds: Dataset,
    stage: str,
    params: dict[str, Any],
    redo: bool,
    inputs: dict[str, Any],
    outputs: Callable[[], Iterable[str] | None],
) -> dict[str, Any] | None:
    """Return the counts a stage recorded when it completed with `params`, if still so.

    That is: the stage is marked complete with these very parameters and `inputs` (as
    `field_inputs`), nothing is to be redone and every file `outputs()` lists (paths relative
    to the dataset; None: cannot tell) exists. Else None: the stage has work to do. A complete
    dataset then resumes without building a field map or a camera table, starting a worker or
    decoding a file.
    """
    entry = ds.stage(stage) or {}
    if redo or not entry.get("complete") or entry.get("params") != params:
        return None
    if entry.get("inputs") != inputs:
        return None
    counts = entry.get("counts")
    files = outputs()
    if not isinstance(counts, dict) or files is None:
        return None
    if not all(ds.path(f).is_file() for f in files):
        return None
    return dict(counts)


def field_inputs(manifest: dict[str, Any], field: str | Path, where: str) -> dict[str, Any]:
    """Return what `dataset_field` builds its map from beyond the file, without building it.

    For a raw survey, the geometry from the dataset's copy of the rig (checked as
    `dataset_field` checks it). The file itself is in the stage's parameters already, by its
    SHA-256 (`runtime.input_hashes`). A stage records this when it completes, so a later run
    can tell that its map is unchanged.
    """
    out: dict[str, Any] = {}
    if not is_field_geojson(Path(field)):
        rig = manifest.get("rig")
        defaults = parse_field(rig, f"{where} (its copy of the rig)") if rig else None
        out["geometry"] = json.loads(json.dumps(Geometry().resolved(defaults), default=str))
    return out


def mask_outputs(ds: Dataset, overlay: bool) -> list[str] | None:
    """Return the files a complete run wrote (masks, and overlays if asked), None if unknown."""
    table = ds.read(FRAMES)
    if not {"mask_path", "background_fraction", "crop_fraction", "lane_fraction"} <= set(
        table.column_names
    ):
        return None
    masks = [m for m in table.column("mask_path").to_pylist() if m is not None]
    if overlay:
        overlays = [f"overlays/{m.removeprefix('masks/').removesuffix('.png')}.jpg" for m in masks]
        return masks + overlays
    return masks
