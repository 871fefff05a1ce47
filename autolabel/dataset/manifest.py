"""The dataset folder: Parquet tables, PNG files and a `dataset.json` manifest.

Every file is written atomically (a temporary file in the same folder, then a rename), so an
interrupted run leaves each file either complete or absent. Stages record their parameters
and state in the manifest; a stage is complete only when its entry says so.
"""

from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from autolabel.atomic import remove_temporaries
from autolabel.dataset.files import read_table, write_json, write_table
from autolabel.dataset.tables import FRAMES, VIEWS
from autolabel.errors import AutolabelError, DatasetError

MANIFEST = "dataset.json"
STAGES = ("extract", "fieldmap", "project", "views", "preview", "split")
"""The stages in the order data flows: each one's outputs depend on those before it."""
OUTPUTS = {
    "extract": ("frames", "camera", "frames.parquet", "gnss.parquet"),
    "fieldmap": (),
    "project": ("masks", "overlays", "cache/boundary"),
    "views": ("views", "views.parquet"),
    "preview": (),
    "split": (),
}
"""Files and folders each stage writes at fixed places; a stage whose outputs are named by the
user (the field map, the contact sheet, a video) records them in its entry's `outputs`."""
COLUMNS = {
    "fieldmap": ("row", "lateral_offset_m", "heading_error_deg", "along_row_m", "on_row"),
    "project": (
        "mask_path",
        "background_fraction",
        "crop_fraction",
        "lane_fraction",
        "refined_lateral_offset_m",
        "refined_heading_error_deg",
        "refined_roll_deg",
        "refined_pitch_deg",
        "refine_score",
        "refine_score_before",
        "refine_separation",
        "refine_status",
        "ground",
        "ground_note",
        "boundary_separation",
        "boundary_fallback",
        "boundary_moved_fraction",
        "crop_width_fit_m",
        "boundary_drive_model",
    ),
    "split": ("split",),
}
"""Columns later stages add to frames.parquet (docs/dataset.md); they go with the stage."""
VIEW_COLUMNS_OF = {"split": ("split",)}
"""Columns later stages add to views.parquet; they go with the stage too."""


class Dataset:
    """A dataset folder: its manifest, tables and files, addressed relative to `root`."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, relative: str) -> Path:
        """Return the absolute path of a file given relative to the dataset."""
        return self.root / relative

    @property
    def manifest_path(self) -> Path:
        """Path of `dataset.json`."""
        return self.root / MANIFEST

    def store_path(self, path: str | Path) -> str:
        """Return `path` as the manifest keeps it: relative when inside the dataset.

        A dataset that refers to its own files relatively can be moved or copied and still
        resume; files outside it are kept absolute.
        """
        p = Path(path).resolve()
        try:
            return p.relative_to(self.root.resolve()).as_posix()
        except ValueError:
            return str(p)

    def portable_path(self, path: str | Path) -> str:
        """Return how a portable record names a file: relative inside the dataset, else its name.

        dataset.json never holds an absolute path of the machine that made it, so a dataset can
        be moved, copied or unpacked elsewhere; a file outside it is known by its name here and
        by its SHA-256 beside it (a moved recording with the same bytes is the same input).
        """
        p = Path(path).resolve()
        try:
            return p.relative_to(self.root.resolve()).as_posix()
        except ValueError:
            return p.name

    def stored_path(self, value: str | None) -> Path | None:
        """Return the path a manifest value names (inverse of `store_path`), None for None."""
        if value is None:
            return None
        p = Path(value)
        return p if p.is_absolute() else self.root / p

    def exists(self) -> bool:
        """Return True when the folder holds a manifest."""
        return self.manifest_path.is_file()

    def manifest(self) -> dict[str, Any]:
        """Return the parsed manifest, or raise DatasetError when there is none."""
        if not self.exists():
            raise DatasetError(
                f"{self.root}: not a dataset (no {MANIFEST}); run 'autolabel extract' first"
            )
        try:
            data: dict[str, Any] = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise DatasetError(f"{self.manifest_path}: corrupt manifest ({err})") from err
        return data

    def update_manifest(self, **entries: Any) -> dict[str, Any]:
        """Merge top-level `entries` into the manifest (creating it) and write it atomically."""
        data = self.manifest() if self.exists() else {}
        data.update(entries)
        write_json(self.manifest_path, data)
        return data

    def stage(self, name: str) -> dict[str, Any] | None:
        """Return the manifest entry of stage `name`, or None when it never ran."""
        if not self.exists():
            return None
        entry: dict[str, Any] | None = self.manifest().get("stages", {}).get(name)
        return entry

    def frame_count(self) -> int | None:
        """Return the rows of frames.parquet from its footer alone; None without a readable one.

        For progress-bar totals: the stage that reads the table reports a missing or broken one.
        """
        try:
            return int(pq.read_metadata(self.path(FRAMES)).num_rows)
        except (pa.ArrowInvalid, OSError):
            return None

    def stage_params(self, name: str) -> dict[str, Any]:
        """Return the parameters stage `name` last ran with ({} when it never ran)."""
        params: dict[str, Any] = (self.stage(name) or {}).get("params") or {}
        return params

    def last_params(self, name: str) -> dict[str, Any]:
        """Return the parameters stage `name` last ran with, even if `clear_from` removed it.

        A stage re-run after an upstream change (whose `--overwrite` cleared it) takes the
        options it is not given from here, as it would from its own entry.
        """
        params = self.stage_params(name)
        if params:
            return params
        cleared: dict[str, Any] = (self.manifest().get("cleared") or {}) if self.exists() else {}
        return dict(cleared.get(name) or {})

    def portable_command(self, line: str) -> str:
        """Return a command line with its absolute paths named portably (`portable_path`)."""
        try:
            tokens = shlex.split(line)
        except ValueError:
            return line
        out = []
        for token in tokens:
            key, eq, value = (
                token.partition("=") if token[:2] == "--" and "=" in token else ("", "", token)
            )
            if Path(value).is_absolute():
                value = self.portable_path(value)
            out.append(f"{key}={value}" if eq else value)
        return shlex.join(out)

    def set_stage(self, name: str, entry: dict[str, Any]) -> None:
        """Record the state of stage `name` (its parameters, `complete` flag and counts).

        Its `command_line` is kept with absolute paths named portably, as every path here is.
        """
        if isinstance(entry.get("command_line"), str):
            entry = {**entry, "command_line": self.portable_command(entry["command_line"])}
        data = self.manifest() if self.exists() else {}
        data.setdefault("stages", {})[name] = entry
        write_json(self.manifest_path, data)

    def clear_from(self, name: str) -> list[str]:
        """Remove what stage `name` and every stage after it wrote, and their manifest entries.

        Run when a stage is redone with other parameters (`--overwrite`), so that no later
        stage is left complete with outputs of the old ones; the columns those stages added
        to frames.parquet (`COLUMNS`) go too. Returns the removed paths (a column as
        `frames.parquet:<name>`).
        """
        later = STAGES[STAGES.index(name) :] if name in STAGES else (name,)
        entries = self.manifest().get("stages", {}) if self.exists() else {}
        removed: list[str] = []
        for stage in later:
            recorded = (entries.get(stage) or {}).get("outputs") or []
            for rel in (*OUTPUTS.get(stage, ()), *recorded):
                p = self.stored_path(rel)
                if p is None or not (p.exists() or p.is_symlink()):
                    continue
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()
                removed.append(str(rel))
        for name, added in ((FRAMES, COLUMNS), (VIEWS, VIEW_COLUMNS_OF)):
            columns = {c for stage in later for c in added.get(stage, ())}
            table = self.path(name)
            if columns and table.is_file():
                data = read_table(table)
                stale = [c for c in data.column_names if c in columns]
                if stale:  # e.g. mask_path would name masks just removed
                    write_table(table, data.drop_columns(stale))
                    removed += [f"{name}:{c}" for c in stale]
        if self.exists() and any(s in entries for s in later):
            manifest = self.manifest()
            manifest["stages"] = {k: v for k, v in entries.items() if k not in later}
            cleared = manifest.get("cleared") or {}
            for stage in later:  # a re-run keeps its options unless told otherwise
                if (entries.get(stage) or {}).get("params") is not None:
                    cleared[stage] = entries[stage]["params"]
            manifest["cleared"] = cleared
            write_json(self.manifest_path, manifest)
        return removed

    def check_params(
        self, name: str, params: dict[str, Any], overwrite: bool, error: type[AutolabelError]
    ) -> tuple[dict[str, Any], bool]:
        """Compare a stage's parameters with those it last ran with.

        Returns the parameters as the manifest will hold them (JSON types) and whether the
        stage must redo its finished work: on its first run, or with new parameters and
        `overwrite`. With new parameters and no `overwrite`, raises `error` naming what changed.
        A stage begins here, so the temporaries that a killed run's writes of the tables or the
        manifest left at the top level go (the stage sweeps its own folders).
        """
        remove_temporaries(self.root, recursive=False)
        params = json.loads(json.dumps(params, default=str))
        previous = self.stage(name)
        old = None if previous is None else previous.get("params")
        if old == params:
            return params, False
        if old is not None and not overwrite:
            raise error(
                f"{self.root}: the {name} stage ran here with other parameters "
                f"({', '.join(describe_changes(old, params))}); give --overwrite to redo it"
            )
        if old is not None:
            self.clear_from(name)
        return params, True

    def read(self, table: str = FRAMES) -> pa.Table:
        """Read one of the dataset's Parquet tables."""
        return read_table(self.root / table)

    def write(self, table: str, data: pa.Table) -> None:
        """Write one of the dataset's Parquet tables atomically."""
        write_table(self.root / table, data)


def describe_changes(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    """Return 'key: old -> new' for every changed scalar, and the key alone for lists.

    >>> describe_changes({"a": 1, "b": {"c": [1]}}, {"a": 2, "b": {"c": [2]}})
    ['a: 1 -> 2', 'b.c']
    """
    out: list[str] = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            out += describe_changes(a, b, f"{prefix}{key}.")
        elif isinstance(a, dict | list) or isinstance(b, dict | list):
            out.append(f"{prefix}{key}")
        else:
            out.append(f"{prefix}{key}: {a!r} -> {b!r}")
    return out
