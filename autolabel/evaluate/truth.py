"""A synthetic recording's true masks as Labelme JSON: hand labels to try `evaluate` on.

`autolabel demo --labelme` calls this on its dataset and `truth/` folder (`poses.parquet`
with each frame's stamp and true mask, as `autolabel.synth.record` writes it). Each frame of
the dataset is matched to the truth by its header stamp (as the demo's score does), and its
true mask is written as `<frame_id>.json` with exact Labelme `mask` shapes and `imagePath`
pointing at the frame's image, so Labelme opens it beside the picture.
"""

from __future__ import annotations

import os
from pathlib import Path

from autolabel.dataset import FRAMES, Dataset, read_png, read_table
from autolabel.evaluate.formats.labelme import write_labelme

LABELS = "labels"
"""The folder of the demo's Labelme files, beside its dataset."""


def write_truth_labelme(dataset: str | Path, truth: str | Path, out: str | Path) -> int:
    """Write the true mask of every dataset frame as Labelme JSON into `out`; return the count."""
    ds, truth, out = Dataset(dataset), Path(truth), Path(out)
    poses = {r["stamp_ns"]: r for r in read_table(truth / "poses.parquet").to_pylist()}
    n = 0
    for row in ds.read(FRAMES).to_pylist():
        pose = poses.get(row["stamp_ns"])
        if pose is None:
            continue
        image = os.path.relpath(ds.path(row["image_path"]), out)
        mask = read_png(truth / pose["mask_path"])
        write_labelme(out / f"{row['frame_id']}.json", mask, Path(image).as_posix())
        n += 1
    return n
