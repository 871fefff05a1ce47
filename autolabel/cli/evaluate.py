"""`autolabel evaluate`: label quality against hand labels, and networks against labels."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from autolabel.cli.common import default_jobs, say
from autolabel.cli.options import FILE, FOLDER, output_option, quiet_option
from autolabel.cli.run import bars
from autolabel.evaluate.labels import FORMATS
from autolabel.evaluate.run import evaluate_dataset


def summary_lines(report: dict[str, Any], out: Path) -> list[str]:
    """Return the lines printed after an evaluation."""
    lines = []
    if report["scored"] is not None:
        c = report["classes"]
        lines.append(
            f"evaluate: {report['frames']} frames, {report['scored']} against "
            f"{report['reference']}: IoU crop {c['crop']['iou']:.4f}, lane "
            f"{c['lane']['iou']:.4f}; mIoU {report['miou']:.4f}, fwIoU {report['fwiou']:.4f}"
        )
    if report.get("auto_labels"):
        a = report["auto_labels"]
        lines.append(
            f"auto labels against hand labels: mIoU {a['miou']:.4f} ({a['frames']} frames)"
        )
    pose = report.get("pose")
    if pose and pose["frames"]:
        lines.append(
            f"pose from the predictions against GNSS ({pose['frames']} frames): heading MAE "
            f"{pose['heading_mae_deg']:.2f} deg, lateral MAE {100 * pose['lateral_mae_m']:.1f} cm"
        )
    views = report.get("views")
    if views:
        angle = views["angle_mae_deg"]
        acc = views["class_accuracy"]
        lines.append(
            f"views: {views['views']} matched"
            + (f", row angle MAE {angle:.2f} deg" if angle is not None else "")
            + (f", class accuracy {acc:.3f}" if acc is not None else "")
        )
    for key in ("labels", "predictions"):
        src = report.get(key)
        if src and (src["unmatched"] or src["frames_without"]):
            lines.append(
                f"{key}: {len(src['unmatched'])} files match no frame, "
                f"{src['frames_without']} frames have none (listed in report.json)"
            )
    lines += [f"note: {n}" for n in report.get("notes", [])]
    lines.append(f"report: {out / 'report.md'}")
    return lines


@click.command()
@click.argument("dataset", type=FOLDER)
@click.option(
    "--labels",
    type=click.Path(exists=True, path_type=Path),
    default=None,
    help="Hand labels: PNG masks, Labelme JSON, a CVAT mask export or COCO JSON (file or folder).",
)
@click.option(
    "--predictions",
    type=FOLDER,
    default=None,
    help="A network's PNG class-id masks, named like the frames (Tables II and III).",
)
@click.option(
    "--views-predictions",
    type=FILE,
    default=None,
    help="CSV or Parquet of view_id and a predicted row_angle_deg and/or class.",
)
@click.option(
    "--format",
    "label_format",
    type=click.Choice(["auto", *FORMATS]),
    default="auto",
    show_default=True,
    help="Format of --labels (auto: detected from the files).",
)
@click.option(
    "--classes",
    default=None,
    metavar="NAME=ID,...",
    help="Label names beyond crop/lane/background and their synonyms, e.g. weed=0,soil=2 "
    "(255: not scored).",
)
@click.option(
    "--ignore-band",
    type=click.FloatRange(min=0),
    default=None,
    metavar="PX",
    help="Also score without the pixels within PX of a reference class boundary.",
)
@output_option(
    "The report folder: report.json, evaluation.parquet, report.md, worst.png.",
    folder=True,
    required=True,
)
@click.option(
    "--jobs",
    "-j",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes reading, scoring and fitting frames (default: all cores).",
)
@quiet_option
def evaluate(
    dataset: Path,
    labels: Path | None,
    predictions: Path | None,
    views_predictions: Path | None,
    label_format: str,
    classes: str | None,
    ignore_band: float | None,
    output: Path,
    jobs: int | None,
    quiet: bool,
) -> None:
    """Score DATASET's labels against hand labels, or a network's predictions against labels.

    With --labels only, the dataset's masks are scored against the hand labels (Table I).
    With --predictions, the predictions are scored against the hand labels, else against the
    dataset's masks (Table II), and the row pose read from each predicted mask is compared with
    the frame's GNSS pose (Table III). Frames are matched by image stem or frame_id.
    """
    report = evaluate_dataset(
        dataset,
        output,
        labels=labels,
        predictions=predictions,
        views_predictions=views_predictions,
        format=label_format,
        classes=classes,
        ignore_band=ignore_band,
        jobs=default_jobs(jobs),
        progress=bars(quiet),
    )
    for line in summary_lines(report, output):
        say(quiet, line)
