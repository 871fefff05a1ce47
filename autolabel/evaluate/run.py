"""`evaluate_dataset`: score a dataset's labels or a network's predictions, write the report.

Which masks are scored against which (Paper III's tables):

- hand labels only: the dataset's own masks (project stage) against them (Table I);
- predictions: the predictions against the hand labels when given, else against the dataset's
  masks (Table II); with hand labels the dataset's masks are scored against them too (Table I);
  and the row pose read from every prediction is compared with the frame's GNSS pose (Table III);
- view predictions: their row angles and classes against views.parquet.

Frames are matched by their image's file stem or their frame_id; unmatched files and frames
without labels are counted and listed, never guessed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.dataset import FRAMES, Dataset, FramePoses, float_column, read_png
from autolabel.errors import AutolabelError, EvaluateError
from autolabel.evaluate.formats.png import PngLabels, read_index_mask
from autolabel.evaluate.geometry import DatasetGeometry
from autolabel.evaluate.labels import Classes, LabelSet, Mask, check_shape, open_labels
from autolabel.evaluate.report import FrameRow, write_report
from autolabel.evaluate.tally import Tally
from autolabel.evaluate.views import score_views

AUTO, HAND, PREDICTIONS = "auto labels", "hand labels", "predictions"
Advance = Callable[[int], None]
Progress = Callable[[str, int | None], AbstractContextManager[Advance]]
"""A progress factory: (name, total units) -> a context yielding `advance(n)`."""


def _no_step(n: int = 1) -> None:
    """Advance no bar."""


@dataclass
class _Frames:
    """The frames table, as plain columns, and the keys frames are matched by."""

    ids: list[str]
    recordings: list[str]
    images: list[str]
    masks: list[str | None]
    shapes: list[tuple[int, int]]
    key_to_row: dict[str, int] = field(default_factory=dict)

    @classmethod
    def of(cls, ds: Dataset) -> _Frames:
        table = ds.read(FRAMES)
        col = table.column_names
        ids = table.column("frame_id").to_pylist()
        images = table.column("image_path").to_pylist()
        w, h = float_column(table, "width"), float_column(table, "height")
        out = cls(
            ids,
            table.column("recording").to_pylist(),
            images,
            table.column("mask_path").to_pylist() if "mask_path" in col else [None] * len(ids),
            [(int(a), int(b)) for a, b in zip(h, w, strict=True)],
        )
        for i, (fid, image) in enumerate(zip(ids, images, strict=True)):
            out.key_to_row.setdefault(Path(image).stem, i)
            out.key_to_row.setdefault(fid, i)
        return out

    def match(self, keys: list[str]) -> tuple[dict[int, str], list[str]]:
        """Return frame row -> key of the keys that name a frame, and those that do not."""
        rows: dict[int, str] = {}
        unmatched = []
        for k in keys:
            if k in self.key_to_row:
                rows[self.key_to_row[k]] = k
            else:
                unmatched.append(k)
        return rows, unmatched


def _source_entry(
    path: Path, kind: str, n: int, rows: dict[int, str], unmatched: list[str], frames: _Frames
) -> dict[str, Any]:
    missing = [frames.ids[i] for i in range(len(frames.ids)) if i not in rows]
    return {
        "path": str(path),
        "format": kind,
        "files": n,
        "matched": len(rows),
        "unmatched": sorted(unmatched),
        "frames_without": len(missing),
        "frames_without_ids": missing,
    }


def evaluate_dataset(
    dataset: str | Path,
    out: str | Path,
    *,
    labels: str | Path | None = None,
    predictions: str | Path | None = None,
    views_predictions: str | Path | None = None,
    format: str = "auto",
    classes: str | None = None,
    ignore_band: float | None = None,
    worst: int = 8,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Score a dataset and write `report.json`, `evaluation.parquet`, `report.md`, `worst.png`.

    Args:
        dataset: The dataset folder.
        out: The report folder (created).
        labels: Hand labels: PNG masks, Labelme JSON, a CVAT mask export or COCO JSON.
        predictions: A folder of a network's PNG class-id masks, named like the frames.
        views_predictions: CSV or Parquet of view_id and predicted row_angle_deg and/or class.
        format: The labels' format, or `auto` (detected from the files).
        classes: `NAME=ID,...` class names of the labels beyond the default ones.
        ignore_band: Also score without pixels within this many px of a reference boundary.
        worst: Frames on the contact sheet of the lowest IoUs.
        progress: Progress bar factory: (name, total) -> a context yielding `advance(n)`;
            one unit per frame.

    Returns:
        The report (what `report.json` holds).

    Raises:
        EvaluateError: for nothing to score, unreadable or mis-sized labels, unknown classes.
    """
    ds = Dataset(dataset)
    if not ds.path(FRAMES).is_file():
        raise EvaluateError(f"{ds.root}: no {FRAMES}; give a dataset folder (autolabel extract)")
    if labels is None and predictions is None and views_predictions is None:
        raise EvaluateError("nothing to score: give --labels, --predictions or --views-predictions")
    if ignore_band is not None and not ignore_band >= 0:
        raise EvaluateError(f"--ignore-band {ignore_band}: give a distance >= 0 px")
    frames = _Frames.of(ds)
    report: dict[str, Any] = {"dataset": str(ds.root), "scored": None, "reference": None}
    hand: LabelSet | None = None
    hand_rows: dict[int, str] = {}
    notes: list[str] = []
    if labels is not None:
        hand = open_labels(labels, format, Classes.parse(classes))
        hand_rows, unmatched = frames.match(hand.keys())
        report["labels"] = _source_entry(
            Path(labels), hand.format, len(hand.keys()), hand_rows, unmatched, frames
        )
    pred: PngLabels | None = None
    pred_rows: dict[int, str] = {}
    if predictions is not None:
        if not Path(predictions).is_dir():
            raise EvaluateError(f"{predictions}: give a folder of PNG class-id masks")
        pred = PngLabels.open(Path(predictions), Classes.parse(None))
        pred_rows, unmatched = frames.match(pred.keys())
        report["predictions"] = _source_entry(
            Path(predictions), "png", len(pred.keys()), pred_rows, unmatched, frames
        )
    report.setdefault("labels", None)
    report.setdefault("predictions", None)

    def auto(i: int) -> Mask | None:
        rel = frames.masks[i]
        if rel is None or not ds.path(rel).is_file():
            return None
        mask = np.asarray(read_png(ds.path(rel)), dtype=np.uint8)
        check_shape(mask.shape, frames.shapes[i], str(ds.path(rel)))
        return mask

    def predicted(i: int) -> Mask:
        assert pred is not None
        path = pred.files[pred_rows[i]]
        mask = read_index_mask(path, allowed=(0, 1, 2))
        check_shape(mask.shape, frames.shapes[i], str(path))
        return mask

    if pred is not None:
        report["scored"], report["reference"] = PREDICTIONS, HAND if hand is not None else AUTO
    elif hand is not None:
        report["scored"], report["reference"] = AUTO, HAND
    main = Tally(ignore_band)
    table_one = Tally() if (pred is not None and hand is not None) else None
    per_rec: dict[str, Tally] = {}
    rows: list[FrameRow] = []
    sheet: list[tuple[FrameRow, Mask, Mask]] = []
    geometry, fitter, poses = _pose_inputs(ds, pred is not None, notes)
    candidates = sorted(set(hand_rows) | set(pred_rows))
    no_auto = 0
    bar = progress("evaluate", len(candidates)) if progress else nullcontext(_no_step)
    with bar as step:
        for i in candidates:
            row = FrameRow(frames.ids[i], frames.recordings[i], frames.images[i])
            ref_hand = (
                hand.read(hand_rows[i], frames.shapes[i]) if hand and i in hand_rows else None
            )
            got_pred = predicted(i) if i in pred_rows else None
            need_auto = (ref_hand is not None and (pred is None or table_one is not None)) or (
                hand is None and got_pred is not None
            )
            auto_mask = auto(i) if need_auto else None
            no_auto += need_auto and auto_mask is None
            if pred is None:
                ref, got, row.scored = ref_hand, auto_mask, frames.masks[i]
            elif hand is None:
                ref, got, row.reference = auto_mask, got_pred, frames.masks[i]
            else:
                ref, got = ref_hand, got_pred
                if table_one is not None and ref_hand is not None and auto_mask is not None:
                    table_one.add(ref_hand, auto_mask)
            if hand is not None and ref_hand is not None:
                row.reference = hand.source(hand_rows[i])
            if pred is not None and got_pred is not None:
                row.scored = str(pred.files[pred_rows[i]])
            if ref is not None and got is not None:
                row.score = main.add(ref, got)
                per_rec.setdefault(frames.recordings[i], Tally()).add(ref, got)
                _keep_worst(sheet, (row, ref, got), worst)
            if got_pred is not None and geometry is not None and poses is not None:
                p = poses[i]
                if all(math.isfinite(v) for v in p):
                    row.pose = geometry.fit(fitter, got_pred, p)
                    row.pose_reference = p
            if row.score is not None or row.pose is not None:
                rows.append(row)
            step(1)
    if no_auto:
        notes.append(f"{no_auto} frames have no mask of the project stage to compare with")
    if report["scored"] is not None:
        if main.frames == 0:
            raise EvaluateError(
                f"no frame of {ds.root} has both {report['scored']} and {report['reference']}; "
                "name the label files like the frames (their image stem or frame_id)"
            )
        report.update(main.summary())
        report["ignore_band"] = main.band_summary()
        report["per_recording"] = {k: per_rec[k].summary() for k in sorted(per_rec)}
    else:
        report.update(frames=0, classes=None, miou=None, fwiou=None, pixel_accuracy=None)
        report.update(boundary_f1=None, ignore_band=None, per_recording={})
    report["auto_labels"] = table_one.summary() if table_one is not None else None
    report["pose"] = _pose_summary(rows) if pred is not None and geometry is not None else None
    report["views"] = score_views(ds, views_predictions) if views_predictions else None
    report["notes"] = notes
    write_report(Path(out), ds, report, rows, sheet)
    return report


def _miou(row: FrameRow) -> float:
    m = row.score.metrics()["miou"] if row.score else math.nan
    return m if math.isfinite(m) else math.inf


def _keep_worst(
    sheet: list[tuple[FrameRow, Mask, Mask]], item: tuple[FrameRow, Mask, Mask], k: int
) -> None:
    """Keep the k frames of lowest mIoU (in order) with their masks, for the contact sheet."""
    sheet.append(item)
    sheet.sort(key=lambda t: _miou(t[0]))
    del sheet[k:]


def _pose_inputs(
    ds: Dataset, wanted: bool, notes: list[str]
) -> tuple[DatasetGeometry | None, Any, list[tuple[float, ...]] | None]:
    """Return the project geometry, a pose fitter and every frame's pose, when poses are fitted."""
    if not wanted:
        return None, None, None
    try:
        geometry = DatasetGeometry.of(ds.root)
    except AutolabelError as err:
        notes.append(f"no pose table: {err}")
        return None, None, None
    p = FramePoses.of(ds.read(FRAMES))
    poses = list(zip(p.x, p.y, p.yaw, p.roll, p.pitch, strict=True))
    return geometry, geometry.fitter(), [tuple(float(v) for v in q) for q in poses]


def _pose_summary(rows: list[FrameRow]) -> dict[str, Any]:
    """Return Table III: mean absolute and RMS heading (deg) and lateral (m) errors."""
    fits = [r.pose for r in rows if r.pose is not None]
    lat = np.array([f.lateral for f in fits], dtype=np.float64)
    head = np.degrees(np.array([f.heading for f in fits], dtype=np.float64))
    ok = np.isfinite(lat) & np.isfinite(head)
    lat, head = lat[ok], head[ok]

    def mae(x: np.ndarray) -> float | None:
        return float(np.mean(np.abs(x))) if x.size else None

    def rms(x: np.ndarray) -> float | None:
        return float(np.sqrt(np.mean(x * x))) if x.size else None

    return {
        "frames": int(ok.sum()),
        "unfitted": int((~ok).sum()),
        "heading_mae_deg": mae(head),
        "heading_rms_deg": rms(head),
        "lateral_mae_m": mae(lat),
        "lateral_rms_m": rms(lat),
    }


__all__ = ["evaluate_dataset"]
