"""PyTorch `Dataset` classes over an autolabel dataset (an example: torch is not a dependency).

    pip install torch        # or a CPU-only build (a few hundred MB instead of several GB
                             # of CUDA libraries): PyTorch's install page gives the pip
                             # command for "CPU"; any torch >= 2 works
    python examples/torch_dataset.py DATASET

`CropRowSegmentation` yields (image, mask) pairs of the fisheye frames (or, with
`views=True`, of the virtual views) for semantic segmentation; label 0 (background: sky,
beyond the look-ahead, outside the lens) is meant to be ignored by the loss, which
`ignore_index=0` does. `RowAngleViews` yields (image, row angle) pairs of the views for
heading regression, and the class (left / straight / right) for classification.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow.parquet as pq
import torch
from torch.utils.data import DataLoader, Dataset

CLASSES = ("right", "straight", "left")


def _image(path: Path) -> torch.Tensor:
    """Return an image file as a float tensor (3, H, W) in [0, 1], RGB."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(path)
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))).float() / 255.0


class CropRowSegmentation(Dataset):
    """Images and their label masks: 0 background (ignore), 1 crop, 2 lane.

    Args:
        root: The dataset folder.
        views: Use the virtual views (views.parquet) instead of the fisheye frames.
        transform: Optional callable applied to (image, mask) tensors, e.g. a joint flip.
    """

    def __init__(
        self,
        root: str | Path,
        views: bool = False,
        transform: Callable[[torch.Tensor, torch.Tensor], Any] | None = None,
    ) -> None:
        self.root = Path(root)
        table = pq.read_table(
            self.root / ("views.parquet" if views else "frames.parquet"),
            columns=["image_path", "mask_path"],
        ).to_pandas()
        self.rows = table[table.mask_path.notna()].reset_index(drop=True)
        self.transform = transform

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        row = self.rows.iloc[i]
        image = _image(self.root / row.image_path)
        mask = cv2.imread(str(self.root / row.mask_path), cv2.IMREAD_UNCHANGED)
        target = torch.from_numpy(mask.astype(np.int64))
        if self.transform is not None:
            return self.transform(image, target)
        return image, target


class RowAngleViews(Dataset):
    """Virtual views with their row angle (degrees, positive: the row runs to the left)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        table = pq.read_table(
            self.root / "views.parquet", columns=["image_path", "row_angle_deg", "class"]
        ).to_pandas()
        self.rows = table[table.row_angle_deg.notna()].reset_index(drop=True)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor, int]:
        row = self.rows.iloc[i]
        angle = torch.tensor(row.row_angle_deg, dtype=torch.float32)
        return _image(self.root / row.image_path), angle, CLASSES.index(row["class"])


def main(root: Path) -> None:
    """Load a batch of each kind and compute the losses a training loop would."""
    seg = CropRowSegmentation(root)
    images, masks = next(iter(DataLoader(seg, batch_size=4, shuffle=True)))
    print(f"segmentation: {len(seg)} frames; batch {tuple(images.shape)}, {tuple(masks.shape)}")
    logits = torch.zeros(masks.shape[0], 3, *masks.shape[1:])  # a model's output
    loss = torch.nn.functional.cross_entropy(logits, masks, ignore_index=0)
    print(f"  cross entropy of a uniform guess, background ignored: {loss.item():.3f} (ln 3)")
    if (root / "views.parquet").is_file():
        angles = RowAngleViews(root)
        images, angle, label = next(iter(DataLoader(angles, batch_size=8, shuffle=True)))
        print(
            f"row angle: {len(angles)} views; batch {tuple(images.shape)}, angles {angle.tolist()}"
        )
        print(f"  classes {[CLASSES[k] for k in label.tolist()]}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(Path(sys.argv[1]))
