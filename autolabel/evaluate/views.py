"""Predicted view row angles and classes against views.parquet (Papers I, II and V)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv

from autolabel.dataset import VIEWS, Dataset, read_table
from autolabel.errors import AutolabelError, EvaluateError
from autolabel.transform import wrap_angle

VIEW_CLASSES = ("left", "straight", "right")
ANGLE_COLUMNS = ("row_angle_deg", "angle_deg")
"""Column names accepted for a predicted row angle, degrees."""


def read_predictions(path: str | Path) -> pa.Table:
    """Read a CSV or Parquet file of view predictions, with a one-line error naming it."""
    p = Path(path)
    if not p.is_file():
        raise EvaluateError(f"{p}: view predictions not found")
    try:
        table = read_table(p) if p.suffix.lower() == ".parquet" else pcsv.read_csv(p)
    except (pa.ArrowInvalid, OSError, AutolabelError) as err:
        raise EvaluateError(f"{p}: not a readable CSV or Parquet table ({err})") from err
    if "view_id" not in table.column_names:
        raise EvaluateError(f"{p}: no view_id column (columns: {', '.join(table.column_names)})")
    if not {"class", *ANGLE_COLUMNS} & set(table.column_names):
        raise EvaluateError(f"{p}: give a row_angle_deg and/or a class column beside view_id")
    return table


def score_views(ds: Dataset, path: str | Path) -> dict[str, Any]:
    """Return the angle errors, class accuracy and confusion matrix of view predictions."""
    if not ds.path(VIEWS).is_file():
        raise EvaluateError(f"{ds.root}: no {VIEWS}; run 'autolabel views' first")
    table = read_predictions(path)
    views = {r["view_id"]: r for r in ds.read(VIEWS).to_pylist()}
    ids = [str(v) for v in table.column("view_id").to_pylist()]
    unmatched = sorted(v for v in ids if v not in views)
    names = table.column_names
    angle_col = next((c for c in ANGLE_COLUMNS if c in names), None)
    out: dict[str, Any] = {
        "views": len(ids) - len(unmatched),
        "unmatched": unmatched,
        "angle_mae_deg": None,
        "angle_rms_deg": None,
        "class_accuracy": None,
        "confusion": None,
    }
    if angle_col is not None:
        got = table.column(angle_col).to_pylist()
        err = [
            math.degrees(float(wrap_angle(math.radians(float(g) - views[v]["row_angle_deg"]))))
            for v, g in zip(ids, got, strict=True)
            if v in views and g is not None and views[v].get("row_angle_deg") is not None
        ]
        if err:
            e = np.asarray(err)
            out["angle_mae_deg"] = float(np.mean(np.abs(e)))
            out["angle_rms_deg"] = float(np.sqrt(np.mean(e * e)))
    if "class" in names:
        index = {c: k for k, c in enumerate(VIEW_CLASSES)}
        matrix = np.zeros((3, 3), dtype=np.int64)
        for v, g in zip(ids, table.column("class").to_pylist(), strict=True):
            want = views[v].get("class") if v in views else None
            if want is None or g is None:
                continue
            if str(g) not in index:
                raise EvaluateError(f"{path}: view {v}: class {g!r} is not one of {VIEW_CLASSES}")
            matrix[index[want], index[str(g)]] += 1
        total = int(matrix.sum())
        out["class_accuracy"] = float(np.trace(matrix) / total) if total else None
        out["confusion"] = {"labels": list(VIEW_CLASSES), "matrix": matrix.tolist()}
    return out
