"""`evaluate_dataset`: score a dataset's labels or a network's predictions, write the report.

What is compared with what is `autolabel.evaluate.compare`; this module runs it over the
frames, sums the scores and writes the report folder. With `jobs` > 1 the frames run in the
stages' worker processes (`stages.runtime.run_tasks`): a frame's work is many short array
operations that hold the GIL (2 threads ran at 0.4-1.2x the speed of 1), and a frame's result
is small (its scores and pose; the contact sheet's few masks are read again at the end).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.dataset import FRAMES, Dataset
from autolabel.dataset.freshness import require_current
from autolabel.errors import AutolabelError, EvaluateError
from autolabel.evaluate.compare import Comparison, FrameResult, Frames
from autolabel.evaluate.formats.png import PngLabels
from autolabel.evaluate.geometry import DatasetGeometry
from autolabel.evaluate.labels import Classes, LabelSet, open_labels
from autolabel.evaluate.report import FrameRow, write_report
from autolabel.evaluate.tally import Tally
from autolabel.evaluate.views import score_views
from autolabel.stages.runtime import run_tasks

Advance = Callable[[int], None]
Progress = Callable[[str, int | None], AbstractContextManager[Advance]]
"""A progress factory: (name, total units) -> a context yielding `advance(n)`."""


def _no_step(n: int = 1) -> None:
    """Advance no bar."""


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
    jobs: int = 1,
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
        jobs: Worker processes reading, scoring and fitting frames (1: this process).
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
    # Masks and poses of the project stage (scored, and the geometry the poses are fit with).
    reads = ("project",) if labels is not None or predictions is not None else ()
    require_current(
        ds, (*reads, *(("views",) if views_predictions else ())), EvaluateError, "evaluate"
    )
    frames = Frames.of(ds)
    report: dict[str, Any] = {"dataset": str(ds.root)}
    hand: LabelSet | None = None
    hand_rows: dict[int, str] = {}
    if labels is not None:
        hand = open_labels(labels, format, Classes.parse(classes))
        hand_rows, unmatched = frames.match(hand.keys())
        n = len(hand.keys())
        report["labels"] = frames.entry(Path(labels), hand.format, n, hand_rows, unmatched)
    pred: PngLabels | None = None
    pred_rows: dict[int, str] = {}
    if predictions is not None:
        if not Path(predictions).is_dir():
            raise EvaluateError(f"{predictions}: give a folder of PNG class-id masks")
        pred = PngLabels.open(Path(predictions), Classes.parse(None))
        pred_rows, unmatched = frames.match(pred.keys())
        n = len(pred.keys())
        report["predictions"] = frames.entry(Path(predictions), "png", n, pred_rows, unmatched)
    report.setdefault("labels", None)
    report.setdefault("predictions", None)
    job = Comparison(ds, frames, hand, hand_rows, pred, pred_rows, ignore_band)
    report["scored"], report["reference"] = job.kind
    notes: list[str] = []
    if pred is not None:
        try:
            job.fit_poses(DatasetGeometry.of(ds.root))
        except AutolabelError as err:
            notes.append(f"no pose table: {err}")
    main = Tally(ignore_band)
    table_one = Tally() if (pred is not None and hand is not None) else None
    per_rec: dict[str, Tally] = {}
    rows: list[FrameRow] = []
    sheet: list[tuple[float, int, FrameRow]] = []
    no_auto = 0
    candidates = job.candidates
    bar = progress("evaluate", len(candidates)) if progress else nullcontext(_no_step)
    with bar as step:
        results = run_tasks(candidates, _frame, _set_job, (job,), jobs, shared=ds.root)
        for i, r in zip(candidates, _done(results), strict=True):
            no_auto += r.no_auto
            if table_one is not None and r.table_one is not None:
                table_one.add(r.table_one)
            if r.row.score is not None:
                main.add(r.row.score)
                per_rec.setdefault(r.row.recording, Tally()).add(r.row.score)
                _keep_worst(sheet, (i, r.row), worst)
            if r.row.score is not None or r.row.pose is not None:
                rows.append(r.row)
            step(1)
    shown = [(row, *m) for _, i, row in sheet if (m := job.masks(i)) is not None]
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
    report["pose"] = _pose_summary(rows) if job.geometry is not None else None
    report["views"] = score_views(ds, views_predictions) if views_predictions else None
    report["notes"] = notes
    try:
        write_report(Path(out), ds, report, rows, shown)
    except OSError as err:
        raise EvaluateError(f"{out}: cannot write the report ({err.strerror or err})") from err
    return report


_JOB: list[Comparison] = []
"""The comparison a worker process runs frames of (set by `_set_job`)."""


def _set_job(job: Comparison) -> None:
    """Keep the comparison this process scores frames of."""
    _JOB[:] = [job]


def _done(results: Iterator[FrameResult]) -> Iterator[FrameResult]:
    """Yield the results, then forget the comparison of this process (the serial run's)."""
    try:
        yield from results
    finally:
        _JOB.clear()


def _frame(i: int) -> FrameResult:
    """Score and fit frame `i` of the comparison set by `_set_job`."""
    return _JOB[0].frame(i)


def _keep_worst(
    sheet: list[tuple[float, int, FrameRow]], item: tuple[int, FrameRow], k: int
) -> None:
    """Keep the k frames of lowest mIoU (in order), for the contact sheet."""
    score = item[1].score
    miou = score.metrics()["miou"] if score is not None else math.nan
    sheet.append((miou if math.isfinite(miou) else math.inf, *item))
    sheet.sort(key=lambda t: (t[0], t[1]))
    del sheet[k:]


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
