"""PNG index masks: one uint8 image per frame, 0 background, 1 crop, 2 lane, 255 not scored."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autolabel.errors import EvaluateError
from autolabel.evaluate.decode import read_image
from autolabel.evaluate.labels import IDS, Classes, Mask, check_shape, unique_keys


def read_index_mask(path: Path, allowed: tuple[int, ...] = IDS) -> Mask:
    """Read a grey 8-bit PNG of label ids, refusing colour images and unknown ids."""
    image = read_image(path)
    if image is None:
        raise EvaluateError(f"{path}: not a readable PNG")
    if image.ndim != 2 or image.dtype != np.uint8:
        raise EvaluateError(
            f"{path}: a {'colour' if image.ndim == 3 else image.dtype} image; give grey 8-bit "
            "masks of label ids (0 background, 1 crop, 2 lane, 255 not scored), or a CVAT "
            "export (--format cvat) for colour masks"
        )
    top = int(image.max())
    if top in allowed and all(k in allowed for k in range(top + 1)):
        return np.asarray(image, dtype=np.uint8)  # the common case, one pass
    lut = np.ones(256, dtype=bool)
    lut[list(allowed)] = False
    bad = lut[image]
    if bad.any():
        values = sorted({int(v) for v in np.unique(image[bad])})[:5]
        raise EvaluateError(
            f"{path}: label ids {values} are not {', '.join(map(str, allowed))}; "
            "write 0 background, 1 crop, 2 lane" + (", 255 not scored" if 255 in allowed else "")
        )
    return np.asarray(image, dtype=np.uint8)


@dataclass(frozen=True)
class PngLabels:
    """A folder (searched recursively) or one file of PNG index masks, keyed by file stem."""

    files: dict[str, Path]
    format: str = "png"

    @classmethod
    def open(cls, root: Path, classes: Classes) -> PngLabels:
        """Index the PNGs under `root` (class names do not apply to index masks)."""
        found = [root] if root.is_file() else sorted(root.rglob("*.png"))
        return cls(unique_keys(((p.stem, p) for p in found), "frame"))

    def keys(self) -> list[str]:
        """Return the file stems."""
        return list(self.files)

    def source(self, key: str) -> str:
        """Return the mask file of a key."""
        return str(self.files[key])

    def read(self, key: str, shape: tuple[int, int]) -> Mask:
        """Return a key's mask, checked against the frame's (H, W)."""
        mask = read_index_mask(self.files[key])
        check_shape(mask.shape, shape, str(self.files[key]))
        return mask
