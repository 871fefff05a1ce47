"""The dataset folder: Parquet tables, PNG files and a `dataset.json` manifest.

Every file is written atomically (a temporary file in the same folder, then a rename), so an
interrupted run leaves each file either complete or absent. Stages record their parameters
and state in the manifest; a stage is complete only when its entry says so.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from autolabel.dataset import png
from autolabel.errors import AutolabelError, DatasetError

MANIFEST = "dataset.json"
FRAMES = "frames.parquet"
GNSS = "gnss.parquet"
VIEWS = "views.parquet"


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` when the block succeeds."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates the file 0600; give it the mode an ordinary open() would.
        umask = os.umask(0)
        os.umask(umask)
        tmp_path.chmod(0o666 & ~umask)
        tmp_path.replace(target)
    finally:
        tmp_path.unlink(missing_ok=True)


def remove_temporaries(folder: str | Path) -> int:
    """Delete the temporary files that writes cut short (a killed process) left under `folder`.

    Returns how many were removed. Only names `atomic_path` makes (`.<name>.<random>.tmp`)
    are touched; call it before a stage writes into `folder`, never while another run does.
    """
    root = Path(folder)
    if not root.is_dir():
        return 0
    stale = [p for p in root.rglob(".*.tmp") if p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return len(stale)


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json(path: str | Path, obj: Any) -> None:
    """Write `obj` as indented JSON atomically."""
    write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n").encode())


def encode_png(image: NDArray[Any]) -> bytes:
    """Return PNG bytes of an 8- or 16-bit image (grey, BGR or BGRA, OpenCV channel order).

    The fast lossless writer of `autolabel.dataset.png`, at its `DEFAULT_LEVEL`.
    """
    return png.encode_png(image)


def write_png(path: str | Path, image: NDArray[Any]) -> None:
    """Write an image (OpenCV channel order) as PNG atomically."""
    write_bytes(path, encode_png(image))


def read_png(path: str | Path) -> NDArray[Any]:
    """Read a PNG (or any image OpenCV decodes) unchanged: grey stays 2-D, 16-bit stays 16-bit."""
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"{path}: cannot decode the image; delete it and re-run the stage")
    return image


def write_table(path: str | Path, table: pa.Table) -> None:
    """Write a pyarrow table as Parquet atomically."""
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def read_table(path: str | Path) -> pa.Table:
    """Read a Parquet table, with a clear error when it is missing or unreadable."""
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{p}: not found; run the stage that writes it first")
    try:
        return pq.read_table(p)
    except (pa.ArrowInvalid, OSError) as err:
        raise DatasetError(f"{p}: not a readable Parquet file ({err}); re-run its stage") from err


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

    def set_stage(self, name: str, entry: dict[str, Any]) -> None:
        """Record the state of stage `name` (its parameters, `complete` flag and counts)."""
        data = self.manifest() if self.exists() else {}
        data.setdefault("stages", {})[name] = entry
        write_json(self.manifest_path, data)

    def check_params(
        self, name: str, params: dict[str, Any], overwrite: bool, error: type[AutolabelError]
    ) -> tuple[dict[str, Any], bool]:
        """Compare a stage's parameters with those it last ran with.

        Returns the parameters as the manifest will hold them (JSON types) and whether the
        stage must redo its finished work: on its first run, or with new parameters and
        `overwrite`. With new parameters and no `overwrite`, raises `error` naming what changed.
        """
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
        return params, True

    def read(self, table: str = FRAMES) -> pa.Table:
        """Read one of the dataset's Parquet tables."""
        return read_table(self.root / table)

    def write(self, table: str, data: pa.Table) -> None:
        """Write one of the dataset's Parquet tables atomically."""
        write_table(self.root / table, data)


def replace_columns(table: pa.Table, columns: dict[str, pa.Array | list[Any]]) -> pa.Table:
    """Return `table` with `columns` set (added, or replaced where the name exists)."""
    for name, values in columns.items():
        array = values if isinstance(values, pa.Array | pa.ChunkedArray) else pa.array(values)
        idx = table.schema.get_field_index(name)
        table = table.append_column(name, array) if idx < 0 else table.set_column(idx, name, array)
    return table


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


def float_column(table: pa.Table, name: str) -> NDArray[np.float64]:
    """Return a numeric column as float64, NaN for nulls, all NaN where the column is absent."""
    if name not in table.column_names:
        return np.full(table.num_rows, np.nan)
    column = table.column(name).cast(pa.float64()).fill_null(np.nan)
    return np.asarray(column.to_numpy(), dtype=np.float64)


@dataclass(frozen=True)
class FramePoses:
    """The base poses of a frames table in the local frame: metres and radians, NaN if none."""

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    yaw: NDArray[np.float64]
    roll: NDArray[np.float64]
    """Measured roll, 0 where the heading source measured none."""
    pitch: NDArray[np.float64]
    """Measured pitch, 0 where the heading source measured none."""

    @classmethod
    def of(cls, table: pa.Table) -> FramePoses:
        """Read the pose columns written by the extract stage."""
        return cls(
            float_column(table, "x_m"),
            float_column(table, "y_m"),
            np.radians(float_column(table, "yaw_deg")),
            np.nan_to_num(np.radians(float_column(table, "roll_deg"))),
            np.nan_to_num(np.radians(float_column(table, "pitch_deg"))),
        )

    @property
    def posed(self) -> NDArray[np.bool_]:
        """True for frames that have a pose."""
        return np.isfinite(self.x) & np.isfinite(self.y) & np.isfinite(self.yaw)
