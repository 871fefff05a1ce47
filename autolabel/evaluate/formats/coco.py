"""COCO JSON: polygons and RLE (compressed or not), decoded by pycocotools.

Annotations of an image are painted in file order (a later one covers an earlier one);
unpainted pixels are background. Images are keyed by their `file_name` stem. pycocotools is an
optional dependency: `pip install 'autolabel[coco]'`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.errors import EvaluateError
from autolabel.evaluate.labels import (
    Classes,
    Mask,
    check_shape,
    label_jsons,
    read_json,
    unique_keys,
)


def _mask_api() -> Any:
    try:
        from pycocotools import mask
    except ImportError as err:
        raise EvaluateError(
            f"COCO labels need pycocotools ({err}); pip install 'autolabel[coco]'"
        ) from err
    return mask


def decode(segmentation: Any, height: int, width: int, where: str) -> np.ndarray:
    """Return the (H, W) bool mask of one COCO segmentation (polygons or RLE)."""
    api = _mask_api()
    try:
        if isinstance(segmentation, list):
            rle = api.merge(api.frPyObjects(segmentation, height, width))
        elif isinstance(segmentation.get("counts"), list):
            rle = api.frPyObjects(segmentation, height, width)
        else:
            counts = segmentation["counts"]
            rle = {"size": segmentation["size"], "counts": counts.encode("ascii")}
        with warnings.catch_warnings():
            # pycocotools 2.0.x under numpy 2 warns about its own __array__; nothing to act on.
            warnings.simplefilter("ignore", DeprecationWarning)
            bits = api.decode(rle)
    except (AttributeError, KeyError, TypeError, ValueError, IndexError) as err:
        raise EvaluateError(f"{where}: a segmentation pycocotools cannot decode ({err})") from err
    if bits.shape[:2] != (height, width):
        raise EvaluateError(f"{where}: an RLE of size {bits.shape[:2]}, not the image's")
    return np.asarray(bits.reshape(height, width), dtype=bool)


@dataclass(frozen=True)
class CocoLabels:
    """A COCO JSON file (or a folder holding one), keyed by image file stem."""

    path: Path
    images: dict[str, dict[str, Any]]
    annotations: dict[int, list[dict[str, Any]]]
    category: dict[int, int]
    """COCO category id -> label id."""
    format: str = "coco"

    @classmethod
    def open(cls, root: Path, classes: Classes) -> CocoLabels:
        """Read a COCO file's images, categories and annotations (decoded when read)."""
        path = root
        if root.is_dir():
            found = label_jsons(root)
            if len(found) != 1:
                raise EvaluateError(f"{root}: {len(found)} JSON files; give the COCO file itself")
            path = found[0]
        data = read_json(path)
        try:
            assert isinstance(data, dict)
            images = [dict(i) for i in data["images"]]
            categories = {int(c["id"]): str(c["name"]) for c in data.get("categories", [])}
            anns = [dict(a) for a in data["annotations"]]
            by_key = unique_keys(
                ((Path(i["file_name"]).stem, Path(str(i["id"]))) for i in images), "image"
            )
        except (AssertionError, KeyError, TypeError, ValueError) as err:
            raise EvaluateError(f"{path}: not a COCO file (images, annotations) ({err})") from err
        ids = {str(i["id"]): i for i in images}
        where = f"{path} (categories)"
        category = {c: classes.id_of(name, where) for c, name in categories.items()}
        grouped: dict[int, list[dict[str, Any]]] = {}
        for a in anns:
            if int(a.get("category_id", -1)) not in category:
                raise EvaluateError(f"{path}: annotation {a.get('id')} has an unknown category_id")
            grouped.setdefault(int(a["image_id"]), []).append(a)
        keyed = {k: ids[v.name] for k, v in by_key.items()}
        return cls(path, keyed, grouped, category)

    def keys(self) -> list[str]:
        """Return the images' file stems."""
        return list(self.images)

    def source(self, key: str) -> str:
        """Return the COCO file and the image named."""
        return f"{self.path} ({self.images[key]['file_name']})"

    def read(self, key: str, shape: tuple[int, int]) -> Mask:
        """Return a key's mask: its annotations decoded and painted in order."""
        image = self.images[key]
        where = self.source(key)
        try:
            size = (int(image["height"]), int(image["width"]))
        except (KeyError, TypeError, ValueError) as err:
            raise EvaluateError(f"{where}: no width and height ({err})") from err
        check_shape(size, shape, where)
        out = np.zeros(size, dtype=np.uint8)
        for a in self.annotations.get(int(image["id"]), []):
            out[decode(a.get("segmentation"), *size, where)] = self.category[int(a["category_id"])]
        return out
