"""The Hugging Face dataset card (README.md) of an hf export: what a user of the data must know.

Front matter the Hub reads (the splits' files, the task, a licence to fill in), then the class
ids and names, every column with its type and unit, how the data was split (the method and its
parameters, as `autolabel split` recorded them), and a citation section to fill in. Units come
from the columns' suffixes (`_m` metres, `_deg` degrees, `_ns` nanoseconds ...), as
docs/dataset.md names them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa

from autolabel.atomic import write_bytes
from autolabel.export.hf import HF_SPLITS
from autolabel.export.samples import CLASSES

SUFFIX_UNITS = (
    ("_m_s", "m/s"),
    ("_ns", "ns since the Unix epoch"),
    ("_fraction", "fraction of the pixels, 0-1"),
    ("_deg", "degrees"),
    ("_m", "metres"),
    ("_s", "seconds"),
)
UNITS = {
    "image": "JPEG or PNG bytes (the frame or view as stored)",
    "mask": "PNG, uint8 label ids (the classes above)",
    "width": "px",
    "height": "px",
    "lat_deg": "degrees, WGS84",
    "lon_deg": "degrees, WGS84",
    "alt_m": "metres, ellipsoidal height",
    "refine_score": "bits per pixel",
    "refine_score_before": "bits per pixel",
}
MEANINGS = {
    "image": "the frame (or virtual view)",
    "mask": "per-pixel labels",
    "frame_id": "the frame, unique in the dataset",
    "view_id": "the view, unique in the dataset",
    "recording": "the drive",
    "stamp_ns": "the frame's time",
    "x_m": "base position east (local frame)",
    "y_m": "base position north (local frame)",
    "z_m": "base position up (local frame)",
    "roll_deg": "roll (REP 103)",
    "pitch_deg": "pitch (REP 103, positive nose or view down)",
    "yaw_deg": "heading or the view's yaw (counter-clockwise positive)",
    "row": "the field row the base is over",
    "lateral_offset_m": "offset from the row's centreline, positive left",
    "heading_error_deg": "heading relative to the row, counter-clockwise positive",
    "along_row_m": "distance along the row",
    "row_angle_deg": "direction of the row seen from the view",
    "class": "left / straight / right, from row_angle_deg",
    "fov_deg": "horizontal field of view",
}


def unit_of(name: str) -> str:
    """Return the unit of a column (by name, else by suffix), or '-' for none."""
    if name in UNITS:
        return UNITS[name]
    for suffix, unit in SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return "-"


def card_text(
    table: str,
    files: dict[str, list[str]],
    schema: pa.Schema,
    split: dict[str, Any] | None,
) -> str:
    """Return the README.md of an hf export of `table` (frames or views)."""
    front = ["---", "configs:", "- config_name: default", "  data_files:"]
    for name in files:
        hub = HF_SPLITS.get(name, name)
        front += [f"  - split: {hub}", f"    path: data/{hub}-*.parquet"]
    front += [
        "task_categories:",
        "- image-segmentation",
        "license: unknown  # fill in: the licence of your recordings and labels, e.g. cc-by-4.0",
        "---",
        "",
    ]
    what = "frame" if table == "frames" else "virtual pinhole view"
    body = [
        f"# autolabel export ({table})",
        "",
        f"Robot-supervised crop-row labels made with autolabel: each sample is a {what} and its "
        "mask, projected from the robot's GNSS pose and a surveyed field map.",
        "",
        "## Classes",
        "",
        "| mask id | name |",
        "|---|---|",
        "| 0 | background |",
        "| 1 | crop |",
        "| 2 | lane |",
        "| 255 | ignore (not labelled: `--ignore-band`, outside the image circle) |",
    ]
    if table == "views":
        body += ["", "`class` is a class label: " + ", ".join(
            f"{k} {name}" for k, name in enumerate(CLASSES)) + "."]  # fmt: skip
    body += ["", "## Columns", "", "| column | type | unit | meaning |", "|---|---|---|---|"]
    for f in schema:
        meaning = MEANINGS.get(f.name, "see autolabel's docs/dataset.md")
        body.append(f"| `{f.name}` | {_type(f.type)} | {unit_of(f.name)} | {meaning} |")
    body += ["", "## Split", ""]
    if split:
        params = ", ".join(f"{k} {v}" for k, v in split.items() if k != "by")
        body.append(
            f"`autolabel split --by {split.get('by')}`: {params}. Whole groups (drives, rows "
            "or stretches of row) go to one split, and frames near a change of split are left "
            "out, so no ground labelled in a training sample is labelled in a test sample."
        )
    else:
        body.append("Not split: every sample is `train` (run `autolabel split` first).")
    body += [
        "",
        "## Citation",
        "",
        "Fill in how to cite this dataset. The labelling method:",
        "",
        "```bibtex",
        "@inproceedings{bakken2021robot,",
        "  title = {Robot-supervised Learning of Crop Row Segmentation},",
        "  author = {Bakken, Marianne and Ponnambalam, Vignesh Raja and Moore, Richard J. D.",
        "            and Gjevestad, Jon Glenn Omholt and From, P{\\aa}l Johan},",
        "  booktitle = {IEEE International Conference on Robotics and Automation (ICRA)},",
        "  year = {2021}",
        "}",
        "```",
    ]
    return "\n".join(front + body) + "\n"


def _type(t: pa.DataType) -> str:
    """Return a column's type as the card shows it."""
    if pa.types.is_struct(t):
        return "image"
    return str(t)


def write_card(
    out: Path,
    table: str,
    files: dict[str, list[str]],
    schema: pa.Schema,
    split: dict[str, Any] | None,
) -> None:
    """Write README.md, the Hub's dataset card (see `card_text`)."""
    write_bytes(out / "README.md", card_text(table, files, schema, split).encode())
