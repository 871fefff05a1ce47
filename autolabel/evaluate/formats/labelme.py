"""Labelme JSON: one file per image, shapes painted in order (a later shape covers an earlier).

Area shapes are read: `polygon` (the default type), `rectangle` (two corners), `circle` (centre
and a point on it) and `mask` (a base64 PNG of the box between its two points, Labelme 5).
Points are pixel coordinates, integer at pixel centres; unpainted pixels are background. Line
and point shapes cover no area and are skipped. `write_labelme` writes a mask as `mask` shapes,
which read back exactly.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from autolabel.dataset import encode_png, write_json
from autolabel.errors import EvaluateError
from autolabel.evaluate.labels import (
    Classes,
    Mask,
    check_shape,
    label_jsons,
    read_json,
    unique_keys,
)
from autolabel.evaluate.metrics import CLASSES
from autolabel.field.ground import IGNORE

_SHIFT = 4
"""Fractional bits of polygon vertices handed to cv2.fillPoly."""
_NO_AREA = ("point", "points", "line", "linestrip")


def _points(shape: dict[str, Any], where: str) -> np.ndarray:
    try:
        pts = np.asarray(shape["points"], dtype=np.float64).reshape(-1, 2)
    except (KeyError, TypeError, ValueError) as err:
        raise EvaluateError(f"{where}: a shape without usable 'points' ({err})") from err
    if not np.isfinite(pts).all():
        raise EvaluateError(f"{where}: a shape with non-finite points")
    return pts


def paint(out: Mask, shape: dict[str, Any], value: int, where: str) -> None:
    """Paint one Labelme area shape into `out` with a label id."""
    kind = shape.get("shape_type") or "polygon"
    pts = _points(shape, where)
    fixed = np.rint(pts * (1 << _SHIFT)).astype(np.int32)
    if kind == "polygon":
        if len(pts) >= 3:
            cv2.fillPoly(out, [fixed], value, cv2.LINE_8, _SHIFT)
    elif kind == "rectangle" and len(pts) == 2:
        (x0, y0), (x1, y1) = fixed
        box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.int32)
        cv2.fillPoly(out, [box], value, cv2.LINE_8, _SHIFT)
    elif kind == "circle" and len(pts) == 2:
        radius = float(np.hypot(*(pts[1] - pts[0])))
        cv2.circle(
            out, tuple(fixed[0]), round(radius * (1 << _SHIFT)), value, -1, cv2.LINE_8, _SHIFT
        )
    elif kind == "mask":
        _paint_mask(out, shape, pts, value, where)
    elif kind not in _NO_AREA:
        raise EvaluateError(
            f"{where}: unknown Labelme shape type {kind!r} (with {len(pts)} points)"
        )


def _paint_mask(out: Mask, shape: dict[str, Any], pts: np.ndarray, value: int, where: str) -> None:
    try:
        data = base64.b64decode(shape["mask"])
    except (KeyError, TypeError, ValueError) as err:
        raise EvaluateError(f"{where}: a mask shape without a base64 'mask' ({err})") from err
    bits = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if bits is None:
        raise EvaluateError(f"{where}: a mask shape whose 'mask' is not a PNG")
    x0, y0 = (int(v) for v in np.rint(pts[0]))
    h, w = bits.shape
    if x0 < 0 or y0 < 0 or y0 + h > out.shape[0] or x0 + w > out.shape[1]:
        raise EvaluateError(f"{where}: a mask shape of {w}x{h} px at ({x0}, {y0}) leaves the image")
    out[y0 : y0 + h, x0 : x0 + w][bits > 0] = value


def read_labelme(path: Path, classes: Classes, shape: tuple[int, int] | None = None) -> Mask:
    """Return the mask of one Labelme file, checked against the frame's (H, W) when given."""
    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("shapes"), list):
        raise EvaluateError(f"{path}: not a Labelme file (no 'shapes' list)")
    try:
        size = (int(data["imageHeight"]), int(data["imageWidth"]))
    except (KeyError, TypeError, ValueError) as err:
        raise EvaluateError(f"{path}: no imageHeight and imageWidth ({err})") from err
    if shape is not None:
        check_shape(size, shape, str(path))
    out = np.zeros(size, dtype=np.uint8)
    for s in data["shapes"]:
        if not isinstance(s, dict):
            raise EvaluateError(f"{path}: a shape that is not an object")
        paint(out, s, classes.id_of(str(s.get("label", "")), str(path)), str(path))
    return out


@dataclass(frozen=True)
class LabelmeLabels:
    """A folder of Labelme JSON files (or one file), keyed by file stem."""

    files: dict[str, Path]
    classes: Classes
    format: str = "labelme"

    @classmethod
    def open(cls, root: Path, classes: Classes) -> LabelmeLabels:
        """Index the JSON files under `root`."""
        found = [root] if root.is_file() else label_jsons(root)
        return cls(unique_keys(((p.stem, p) for p in found), "frame"), classes)

    def keys(self) -> list[str]:
        """Return the file stems."""
        return list(self.files)

    def source(self, key: str) -> str:
        """Return the JSON file of a key."""
        return str(self.files[key])

    def read(self, key: str, shape: tuple[int, int]) -> Mask:
        """Return a key's mask, checked against the frame's (H, W)."""
        return read_labelme(self.files[key], self.classes, shape)


def labelme_document(mask: Mask, image_path: str) -> dict[str, Any]:
    """Return a Labelme document of a mask: one `mask` shape per class present (exact)."""
    shapes: list[dict[str, Any]] = []
    for k, name in [*enumerate(CLASSES), (IGNORE, "ignore")]:
        if k == 0:
            continue  # unpainted pixels are background
        rows, cols = np.nonzero(mask == k)
        if rows.size == 0:
            continue
        y0, y1, x0, x1 = rows.min(), rows.max(), cols.min(), cols.max()
        bits = (mask[y0 : y1 + 1, x0 : x1 + 1] == k).astype(np.uint8)
        shapes.append(
            {
                "label": name,
                "points": [[float(x0), float(y0)], [float(x1), float(y1)]],
                "group_id": None,
                "description": "",
                "shape_type": "mask",
                "flags": {},
                "mask": base64.b64encode(encode_png(bits)).decode("ascii"),
            }
        )
    h, w = mask.shape
    return {
        "version": "5.5.0",
        "flags": {},
        "shapes": shapes,
        "imagePath": image_path,
        "imageData": None,
        "imageHeight": int(h),
        "imageWidth": int(w),
    }


def write_labelme(path: str | Path, mask: Mask, image_path: str) -> None:
    """Write a mask as a Labelme JSON file (atomically); `image_path` relative to the file."""
    write_json(path, labelme_document(mask, image_path))
