"""The report folder: report.json, evaluation.parquet, report.md and worst.png.

`report.md` lays the numbers out like Paper III's tables; `worst.png` is a contact sheet of
the lowest-IoU frames with the reference's outlines (cyan) and the scored masks' (red) drawn
over the image. Every file is written atomically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa

from autolabel.dataset import Dataset, write_bytes, write_json, write_png, write_table
from autolabel.evaluate.metrics import CLASSES, TOLERANCES, Mask, boundary
from autolabel.evaluate.pose import PoseFit
from autolabel.evaluate.tally import FrameScore

REPORT, TABLE, SUMMARY, SHEET = "report.json", "evaluation.parquet", "report.md", "worst.png"
_TILE = 320
"""Width of a frame on the contact sheet, px."""


@dataclass
class FrameRow:
    """One frame's line of evaluation.parquet."""

    frame_id: str
    recording: str
    image_path: str
    reference: str | None = None
    scored: str | None = None
    score: FrameScore | None = None
    pose: PoseFit | None = None


def clean(value: Any) -> Any:
    """Return a JSON-safe copy: NaN and infinities become null, numpy scalars Python ones."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def frame_table(rows: list[FrameRow]) -> pa.Table:
    """Return evaluation.parquet: one row per frame scored or pose-fitted."""
    nan = math.nan
    metrics = [r.score.metrics() if r.score else None for r in rows]

    def col(f: Any) -> pa.Array:
        return pa.array([nan if m is None else f(m) for m in metrics], pa.float64())

    out: dict[str, Any] = {
        "frame_id": pa.array([str(r.frame_id) for r in rows], pa.string()),
        "recording": pa.array([r.recording for r in rows], pa.string()),
        "image_path": pa.array([r.image_path for r in rows], pa.string()),
        "reference": pa.array([r.reference for r in rows], pa.string()),
        "scored": pa.array([r.scored for r in rows], pa.string()),
    }
    for name in CLASSES:
        out[f"iou_{name}"] = col(lambda m, n=name: m["classes"][n]["iou"])
    out["miou"] = col(lambda m: m["miou"])
    out["fwiou"] = col(lambda m: m["fwiou"])
    out["pixel_accuracy"] = col(lambda m: m["pixel_accuracy"])
    for t in TOLERANCES:
        out[f"boundary_f1_{t}px"] = col(lambda m, t=t: m["boundary_f1"][f"{t}px"])
    fits = [r.pose for r in rows]
    out["lateral_error_m"] = pa.array([f.lateral if f else nan for f in fits], pa.float64())
    out["heading_error_deg"] = pa.array(
        [math.degrees(f.heading) if f else nan for f in fits], pa.float64()
    )
    out["pose_agreement"] = pa.array([f.agreement if f else nan for f in fits], pa.float64())
    return pa.table(out)


def _f(v: Any, digits: int = 4, scale: float = 1.0) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v * scale:.{digits}f}"


def _segmentation(title: str, r: dict[str, Any]) -> list[str]:
    lines = [
        f"## {title}",
        "",
        "| class | IoU | precision | recall | pixels |",
        "|---|---|---|---|---|",
    ]
    for name in ("crop", "lane", "background"):
        c = r["classes"][name]
        lines.append(
            f"| {name} | {_f(c['iou'])} | {_f(c['precision'])} | {_f(c['recall'])} | "
            f"{c['pixels']} |"
        )
    bf = r.get("boundary_f1") or {}
    lines += [
        "",
        f"{r['frames']} frames: mIoU (crop, lane) {_f(r['miou'])}, fwIoU {_f(r['fwiou'])}, "
        f"pixel accuracy {_f(r['pixel_accuracy'])}, boundary F1 "
        + ", ".join(f"{_f(bf.get(f'{t}px'))} ({t} px)" for t in TOLERANCES),
        "",
    ]
    return lines


def markdown(report: dict[str, Any]) -> str:
    """Return report.md."""
    lines = [f"# Evaluation of {report['dataset']}", ""]
    if report.get("auto_labels"):
        lines += _segmentation("Table I: auto labels against hand labels", report["auto_labels"])
    if report["scored"] is not None:
        name = "Table I" if report["scored"] == "auto labels" else "Table II"
        lines += _segmentation(f"{name}: {report['scored']} against {report['reference']}", report)
        band = report.get("ignore_band")
        if band:
            lines += [
                f"Without the pixels within {band['px']:g} px of a reference boundary: "
                f"crop IoU {_f(band['classes']['crop']['iou'])}, lane IoU "
                f"{_f(band['classes']['lane']['iou'])}, mIoU {_f(band['miou'])}, "
                f"fwIoU {_f(band['fwiou'])}.",
                "",
            ]
        per = report.get("per_recording") or {}
        if len(per) > 1:
            lines += [
                "| recording | frames | crop IoU | lane IoU | mIoU |",
                "|---|---|---|---|---|",
            ]
            for rec, r in per.items():
                c = r["classes"]
                lines.append(
                    f"| {rec} | {r['frames']} | {_f(c['crop']['iou'])} | "
                    f"{_f(c['lane']['iou'])} | {_f(r['miou'])} |"
                )
            lines.append("")
    pose = report.get("pose")
    if pose:
        lines += [
            "## Table III: row pose read from the predicted masks against GNSS",
            "",
            "| frames | heading MAE (deg) | heading RMS (deg) | lateral MAE (cm) "
            "| lateral RMS (cm) |",
            "|---|---|---|---|---|",
            f"| {pose['frames']} | {_f(pose['heading_mae_deg'], 2)} | "
            f"{_f(pose['heading_rms_deg'], 2)} | {_f(pose['lateral_mae_m'], 1, 100)} | "
            f"{_f(pose['lateral_rms_m'], 1, 100)} |",
            "",
        ]
    views = report.get("views")
    if views:
        lines += [
            "## Views: predicted row angles and classes against views.parquet",
            "",
            f"{views['views']} views: angle MAE {_f(views['angle_mae_deg'], 2)} deg, RMS "
            f"{_f(views['angle_rms_deg'], 2)} deg; class accuracy {_f(views['class_accuracy'])}",
            "",
        ]
        conf = views.get("confusion")
        if conf:
            labels = conf["labels"]
            lines += ["| true \\ predicted | " + " | ".join(labels) + " |"]
            lines += ["|---" * (len(labels) + 1) + "|"]
            for name, counts in zip(labels, conf["matrix"], strict=True):
                lines.append(f"| {name} | " + " | ".join(str(c) for c in counts) + " |")
            lines.append("")
    for key in ("labels", "predictions"):
        src = report.get(key)
        if src:
            lines.append(
                f"{key}: {src['files']} files ({src['format']}), {src['matched']} matched to "
                f"frames, {len(src['unmatched'])} unmatched, {src['frames_without']} frames "
                "without."
            )
    lines += [f"- {n}" for n in report.get("notes", [])]
    return "\n".join(lines).rstrip() + "\n"


def _bgr8(image: np.ndarray) -> np.ndarray:
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    return np.ascontiguousarray(image[..., :3])


def contact_sheet(ds: Dataset, worst: list[tuple[FrameRow, Mask, Mask]]) -> np.ndarray:
    """Return the contact sheet of frames with reference (cyan) and scored (red) outlines."""
    tiles = []
    for row, ref, got in worst:
        h, w = ref.shape
        size = (_TILE, max(1, round(h * _TILE / w)))
        image = cv2.imread(str(ds.path(row.image_path)), cv2.IMREAD_UNCHANGED)
        image = np.zeros((h, w, 3), np.uint8) if image is None else _bgr8(image)
        tile = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        for mask, colour, width in ((ref, (255, 255, 0), 3), (got, (0, 0, 255), 1)):
            small = np.asarray(cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST), np.uint8)
            # The reference is drawn wider, so it shows beside the scored outline on top.
            edges = cv2.dilate(boundary(small).astype(np.uint8), np.ones((width, width), np.uint8))
            tile[edges > 0] = colour
        miou = row.score.metrics()["miou"] if row.score else math.nan
        text = f"{row.frame_id}  mIoU {_f(miou)}"
        cv2.putText(tile, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        tiles.append(tile)
    height = max(t.shape[0] for t in tiles)
    tiles = [
        cv2.copyMakeBorder(t, 0, height - t.shape[0], 0, 0, cv2.BORDER_CONSTANT) for t in tiles
    ]
    cols = min(4, len(tiles))
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (-len(tiles) % cols)
    return np.vstack([np.hstack(tiles[i : i + cols]) for i in range(0, len(tiles), cols)])


def write_report(
    out: Path,
    ds: Dataset,
    report: dict[str, Any],
    rows: list[FrameRow],
    worst: list[tuple[FrameRow, Mask, Mask]],
) -> None:
    """Write the report folder (worst.png only when frames were scored)."""
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / REPORT, clean(report))
    write_table(out / TABLE, frame_table(rows))
    write_bytes(out / SUMMARY, markdown(report).encode())
    if worst:
        write_png(out / SHEET, contact_sheet(ds, worst))
