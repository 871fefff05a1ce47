"""Dataset files: JSON, PNG images and Parquet tables, each written atomically."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from autolabel.atomic import atomic_path, write_bytes
from autolabel.errors import DatasetError
from autolabel.png import encode_png


def sha256_of(path: str | Path) -> str:
    """Return the hex SHA-256 of a file's bytes (an input's identity in stage parameters)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()


def write_json(path: str | Path, obj: Any) -> None:
    """Write `obj` as indented JSON atomically."""
    write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n").encode())


def write_png(path: str | Path, image: NDArray[Any]) -> None:
    """Write an image (OpenCV channel order) as PNG atomically."""
    write_bytes(path, encode_png(image))


def read_png(path: str | Path) -> NDArray[Any]:
    """Read a PNG (or any image OpenCV decodes) unchanged: grey stays 2-D, 16-bit stays 16-bit."""
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except FileNotFoundError as err:
        raise DatasetError(f"{path}: not found; re-run the stage that writes it") from err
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
        # One file: ParquetFile reads it as read_table would, without importing
        # pyarrow.dataset (and with it pandas: over a second of a resume's start-up).
        with pq.ParquetFile(p) as file:
            return file.read()
    except (pa.ArrowInvalid, OSError) as err:
        raise DatasetError(f"{p}: not a readable Parquet file ({err}); re-run its stage") from err
