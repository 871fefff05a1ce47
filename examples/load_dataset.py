"""Load an autolabel dataset for training, with pyarrow and pandas.

    python examples/load_dataset.py DATASET

A dataset folder holds Parquet tables (one row per frame, one per view) and PNG/JPEG files
whose paths in the tables are relative to the folder (see docs/dataset.md). This script
shows the usual first steps: read the tables, keep the rows that have labels, look at the
class balance, split by drive position (neighbouring frames are near-duplicates, so a random
split would leak), and read one image with its mask.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pyarrow.dataset as pads
import pyarrow.parquet as pq

LABELS = {0: "background (ignore in training)", 1: "crop", 2: "lane"}


def frames_table(root: Path) -> pd.DataFrame:
    """Return the frames that have a mask, with absolute image and mask paths."""
    # Read only the columns needed; Parquet is columnar, so the rest is never decoded.
    columns = [
        "frame_id",
        "recording",
        "stamp_ns",
        "image_path",
        "mask_path",
        "crop_fraction",
        "lane_fraction",
        "lateral_offset_m",
        "heading_error_deg",
        "along_row_m",
    ]
    available = set(pq.read_schema(root / "frames.parquet").names)
    table = pq.read_table(root / "frames.parquet", columns=[c for c in columns if c in available])
    frames = table.to_pandas()
    if "mask_path" not in frames:
        sys.exit(f"{root}: no masks yet; run 'autolabel project' first")
    frames = frames[frames.mask_path.notna()].copy()
    frames["image_file"] = [root / p for p in frames.image_path]
    frames["mask_file"] = [root / p for p in frames.mask_path]
    return frames


def views_table(root: Path) -> pd.DataFrame | None:
    """Return the views that have a row angle, filtered while reading (pyarrow dataset)."""
    path = root / "views.parquet"
    if not path.is_file():
        return None
    dataset = pads.dataset(path)
    table = dataset.to_table(filter=pads.field("row_angle_deg").is_valid())
    return table.to_pandas()


def split_by_position(frames: pd.DataFrame, block_m: float = 2.0, every: int = 5) -> pd.Series:
    """Return 'train'/'val' per frame: every `every`-th block of `block_m` metres is val."""
    if "along_row_m" not in frames or frames.along_row_m.isna().all():
        block = np.arange(len(frames)) // 25  # no row position: blocks of 25 frames
    else:
        block = np.floor(frames.along_row_m.fillna(0.0) / block_m).astype(int)
    key = frames.recording.astype(str) + ":" + pd.Series(block, index=frames.index).astype(str)
    ids = key.astype("category").cat.codes
    return pd.Series(np.where(ids % every == every - 1, "val", "train"), index=frames.index)


def main(root: Path) -> None:
    """Print what a dataset holds and read one labelled frame."""
    manifest = json.loads((root / "dataset.json").read_text())
    stages = {k: v.get("complete") for k, v in manifest.get("stages", {}).items()}
    print(f"{root}: stages {stages}")

    frames = frames_table(root)
    print(f"{len(frames)} frames with masks from {frames.recording.nunique()} recording(s)")
    print(
        "mean label fractions:",
        frames[["crop_fraction", "lane_fraction"]].mean().round(3).to_dict(),
    )
    frames["split"] = split_by_position(frames)
    print("split:", frames.split.value_counts().to_dict())

    first = frames.iloc[0]
    image = cv2.imread(str(first.image_file), cv2.IMREAD_COLOR)  # BGR, as OpenCV reads it
    mask = cv2.imread(str(first.mask_file), cv2.IMREAD_UNCHANGED)  # uint8 class ids
    ids, counts = np.unique(mask, return_counts=True)
    print(
        f"{first.frame_id}: image {image.shape}, mask {mask.shape} {mask.dtype}, "
        + ", ".join(f"{LABELS[int(i)]} {c}" for i, c in zip(ids, counts, strict=True))
    )

    views = views_table(root)
    if views is not None:
        print(
            f"{len(views)} views with a row angle; classes:",
            views["class"].value_counts().to_dict(),
        )
        print("row angle (deg):", views.row_angle_deg.describe().round(2).to_dict())


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(Path(sys.argv[1]))
