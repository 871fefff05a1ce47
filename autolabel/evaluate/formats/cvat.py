"""CVAT "Segmentation mask 1.1" exports: colour masks and the `labelmap.txt` naming each colour.

The export is a folder holding `labelmap.txt` (lines `name:r,g,b:parts:actions`),
`ImageSets/Segmentation/default.txt` and `SegmentationClass/<image>.png`, one RGB mask per
image painted in the label colours (and `SegmentationObject/`, the instances, not used here).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from autolabel.errors import EvaluateError
from autolabel.evaluate.labels import Classes, Mask, check_shape, unique_keys

LABELMAP = "labelmap.txt"
MASKS = "SegmentationClass"


def read_labelmap(path: Path, classes: Classes) -> dict[int, int]:
    """Return packed RGB colour (r << 16 | g << 8 | b) -> label id of a CVAT labelmap.txt."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise EvaluateError(f"{path}: not readable ({err})") from err
    colours: dict[int, int] = {}
    for n, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        name, _, rest = line.partition(":")
        try:
            r, g, b = (int(v) for v in rest.split(":")[0].split(","))
        except ValueError:
            raise EvaluateError(
                f"{path}:{n}: expected 'name:r,g,b:parts:actions', got {line.strip()!r}"
            ) from None
        colours[(r << 16) | (g << 8) | b] = classes.id_of(name, f"{path}:{n}")
    if not colours:
        raise EvaluateError(f"{path}: no labels; export the task as Segmentation mask 1.1")
    return colours


def packed_rgb(image: np.ndarray) -> np.ndarray:
    """Return (H, W) uint32 r << 16 | g << 8 | b of an OpenCV BGR image."""
    bgr = image.astype(np.uint32)
    return (bgr[..., 2] << 16) | (bgr[..., 1] << 8) | bgr[..., 0]


@dataclass(frozen=True)
class CvatLabels:
    """A CVAT Segmentation mask 1.1 export folder, keyed by the masks' file stems."""

    files: dict[str, Path]
    colours: dict[int, int]
    format: str = "cvat"

    @classmethod
    def open(cls, root: Path, classes: Classes) -> CvatLabels:
        """Read the labelmap and index `SegmentationClass/` of an export folder."""
        folder = root.parent if root.is_file() else root
        colours = read_labelmap(folder / LABELMAP, classes)
        masks = folder / MASKS
        if not masks.is_dir():
            raise EvaluateError(
                f"{folder}: no {MASKS}/ folder; is this a Segmentation mask export?"
            )
        found = sorted(masks.rglob("*.png"))
        return cls(unique_keys(((p.stem, p) for p in found), "frame"), colours)

    def keys(self) -> list[str]:
        """Return the mask file stems."""
        return list(self.files)

    def source(self, key: str) -> str:
        """Return the mask file of a key."""
        return str(self.files[key])

    def read(self, key: str, shape: tuple[int, int]) -> Mask:
        """Return a key's mask, its colours mapped through the labelmap."""
        path = self.files[key]
        image = cv2.imdecode(np.fromfile(str(path), dtype=np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise EvaluateError(f"{path}: not a readable PNG")
        check_shape(image.shape, shape, str(path))
        rgb = packed_rgb(image)
        out = np.zeros(rgb.shape, dtype=np.uint8)
        known = np.zeros(rgb.shape, dtype=bool)
        for colour, k in self.colours.items():
            hit = rgb == colour
            out[hit] = k
            known |= hit
        if not known.all():
            c = int(rgb[~known][0])
            raise EvaluateError(
                f"{path}: colour ({c >> 16},{(c >> 8) & 255},{c & 255}) is not in {LABELMAP}"
            )
        return out
