"""CVAT "CVAT for images 1.1" exports: `annotations.xml` with polygons, boxes and masks.

Each `<image name width height>` holds shapes painted in `z_order` (then file order; a later
shape covers an earlier one): `<polygon points="x,y;x,y;...">`, `<box xtl ytl xbr ybr>` and
`<mask rle left top width height>` (CVAT's row-major run lengths, starting with a run of
zeros). CVAT's pixel (u, v) spans u..u+1, so polygon vertices are moved by half a pixel onto
the pixel-centre convention of the Labelme reader. Unpainted pixels are background; `polyline`
and `points` cover no area and are skipped. Images are keyed by their file stem.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autolabel.errors import EvaluateError
from autolabel.evaluate.formats.labelme import paint
from autolabel.evaluate.labels import Classes, Mask, check_shape, unique_keys

XML = "annotations.xml"
_AREA = ("polygon", "box", "mask")


def read_tree(path: Path) -> ET.Element:
    """Parse a CVAT XML file, with a one-line error naming it."""
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as err:
        raise EvaluateError(f"{path}: not a readable CVAT XML file ({err})") from err


def _float(el: ET.Element, name: str, where: str) -> float:
    try:
        return float(el.attrib[name])
    except (KeyError, ValueError) as err:
        raise EvaluateError(f"{where}: a <{el.tag}> without a number {name!r}") from err


def _paint_rle(out: Mask, el: ET.Element, value: int, where: str) -> None:
    left, top = (round(_float(el, k, where)) for k in ("left", "top"))
    w, h = (round(_float(el, k, where)) for k in ("width", "height"))
    try:
        counts = np.array([int(v) for v in el.attrib["rle"].split(",")], dtype=np.int64)
    except (KeyError, ValueError) as err:
        raise EvaluateError(f"{where}: a <mask> without a usable 'rle'") from err
    if counts.sum() != w * h or min(left, top) < 0:
        raise EvaluateError(f"{where}: a <mask> whose rle does not fill its {w}x{h} box")
    if top + h > out.shape[0] or left + w > out.shape[1]:
        raise EvaluateError(f"{where}: a <mask> of {w}x{h} px at ({left}, {top}) leaves the image")
    bits = np.repeat(np.arange(counts.size) % 2 == 1, counts).reshape(h, w)
    out[top : top + h, left : left + w][bits] = value


@dataclass(frozen=True)
class CvatXmlLabels:
    """A CVAT for images 1.1 `annotations.xml` (or a folder holding one), keyed by image stem."""

    path: Path
    images: dict[str, ET.Element]
    classes: Classes
    format: str = "cvat"

    @classmethod
    def open(cls, root: Path, classes: Classes) -> CvatXmlLabels:
        """Read the XML file's images (their shapes are painted when read)."""
        path = root / XML if root.is_dir() else root
        tree = read_tree(path)
        if tree.tag != "annotations":
            raise EvaluateError(f"{path}: not CVAT for images XML (no <annotations> root)")
        found = tree.findall("image")
        by_key = unique_keys(
            ((Path(i.get("name", "")).stem, Path(str(n))) for n, i in enumerate(found)), "image"
        )
        return cls(path, {k: found[int(v.name)] for k, v in by_key.items()}, classes)

    def keys(self) -> list[str]:
        """Return the images' file stems."""
        return list(self.images)

    def source(self, key: str) -> str:
        """Return the XML file and the image named."""
        return f"{self.path} ({self.images[key].get('name')})"

    def read(self, key: str, shape: tuple[int, int]) -> Mask:
        """Return a key's mask: its area shapes painted in z_order."""
        image = self.images[key]
        where = self.source(key)
        size = (round(_float(image, "height", where)), round(_float(image, "width", where)))
        check_shape(size, shape, where)
        out = np.zeros(size, dtype=np.uint8)
        shapes = [el for el in image if el.tag in _AREA]
        shapes.sort(key=lambda el: int(el.get("z_order", "0")))  # stable: file order on ties
        for el in shapes:
            value = self.classes.id_of(el.get("label", ""), where)
            if el.tag == "mask":
                _paint_rle(out, el, value, where)
                continue
            if el.tag == "box":
                x0, y0, x1, y1 = (_float(el, k, where) for k in ("xtl", "ytl", "xbr", "ybr"))
                pts = [[x0, y0], [x1 - 1, y1 - 1]]  # the pixels whose centres lie inside
                paint(out, {"shape_type": "rectangle", "points": pts}, value, where)
                continue
            try:
                xy = [
                    [float(v) - 0.5 for v in p.split(",")] for p in el.attrib["points"].split(";")
                ]
            except (KeyError, ValueError) as err:
                raise EvaluateError(f"{where}: a <polygon> without usable 'points'") from err
            paint(out, {"shape_type": "polygon", "points": xy}, value, where)
        return out
