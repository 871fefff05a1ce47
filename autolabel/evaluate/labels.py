"""Hand labels in the common annotation formats, read as masks of autolabel's label ids.

`open_labels(path)` detects the format from the files (or takes it), and returns a `LabelSet`:
the keys it holds (file stems, matched to the frames' image stems or frame ids) and a reader of
one key's mask at the frame's size. Each format is one module in `autolabel.evaluate.formats`.
Class names map to ids through `Classes` (the defaults and their synonyms, or `--classes`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from autolabel.errors import EvaluateError
from autolabel.field.ground import BACKGROUND, CROP, IGNORE, LANE

Mask = NDArray[np.uint8]
FORMATS = ("png", "labelme", "cvat", "coco")
IDS = (BACKGROUND, CROP, LANE, IGNORE)
SYNONYMS: dict[str, int] = {
    **dict.fromkeys(("background", "_background_", "bg", "other", "sky"), BACKGROUND),
    **dict.fromkeys(("crop", "crops", "crop_row", "row", "plant", "plants"), CROP),
    **dict.fromkeys(("lane", "lanes", "path", "track", "inter_row", "interrow"), LANE),
    **dict.fromkeys(("ignore", "void", "unlabeled", "unlabelled", "unknown"), IGNORE),
}
"""Default class names (compared case-insensitively, spaces and hyphens as underscores)."""


def _norm(name: str) -> str:
    return name.strip().lower().replace(" ", "_").replace("-", "_")


@dataclass(frozen=True)
class Classes:
    """Class names to label ids: 0 background, 1 crop, 2 lane, 255 not scored."""

    ids: Mapping[str, int]

    @classmethod
    def parse(cls, text: str | None) -> Classes:
        """Return the defaults extended (and overridden) by `NAME=ID,...` (`--classes`)."""
        ids = dict(SYNONYMS)
        for item in (text or "").split(","):
            if not item.strip():
                continue
            name, sep, value = item.rpartition("=")
            try:
                k = int(value)
            except ValueError:
                k = -1
            if not sep or not name.strip() or k not in IDS:
                raise EvaluateError(
                    f"--classes {item.strip()!r}: give NAME=ID with ID 0 (background), 1 (crop), "
                    f"2 (lane) or 255 (not scored), e.g. --classes weed=0,soil=2"
                )
            ids[_norm(name)] = k
        return cls(ids)

    def id_of(self, name: str, where: str) -> int:
        """Return the id of a class name; `where` (a file) is named when it is unknown."""
        k = self.ids.get(_norm(name))
        if k is None:
            raise EvaluateError(
                f"{where}: unknown class {name!r}; map it with --classes {_norm(name)}=ID "
                "(0 background, 1 crop, 2 lane, 255 not scored)"
            )
        return k


class LabelSet(Protocol):
    """Hand-labelled masks addressed by key (the stem of the labelled image)."""

    @property
    def format(self) -> str:
        """Return the format's name (one of `FORMATS`)."""
        ...

    def keys(self) -> list[str]:
        """Return the keys, in a stable order."""
        ...

    def source(self, key: str) -> str:
        """Return the file a key's labels come from (named in messages)."""
        ...

    def read(self, key: str, shape: tuple[int, int]) -> Mask:
        """Return the (H, W) uint8 mask of a key, checked against the frame's (H, W)."""
        ...


def check_shape(got: tuple[int, ...], want: tuple[int, int], where: str) -> None:
    """Raise unless a label image of shape `got` is the frame's (H, W)."""
    if tuple(got[:2]) != tuple(want):
        raise EvaluateError(
            f"{where}: the labels are {got[1]}x{got[0]} px but the frame is {want[1]}x{want[0]}; "
            "label the frame at its recorded size"
        )


def unique_keys(files: Iterable[tuple[str, Path]], what: str) -> dict[str, Path]:
    """Return key -> file, refusing two files with one key (a frame must not be guessed)."""
    out: dict[str, Path] = {}
    for key, path in files:
        if key in out:
            raise EvaluateError(
                f"{path}: {what} {key!r} is also labelled by {out[key]}; keep one of them"
            )
        out[key] = path
    return out


EXPORT_RECORD = "export.json"
"""What `autolabel export` writes beside the annotations it exports: not an annotation file."""


def label_jsons(root: Path) -> list[Path]:
    """Return the JSON files under a folder, without the export record `autolabel export` adds."""
    return [p for p in sorted(root.rglob("*.json")) if p.name != EXPORT_RECORD]


def detect(path: Path) -> str:
    """Return the format of a labels file or folder (see `FORMATS`)."""
    if path.is_file():
        if path.name == "labelmap.txt" or path.suffix.lower() == ".xml":
            return "cvat"
        if path.suffix.lower() == ".png":
            return "png"
        if path.suffix.lower() == ".json":
            return _json_kind(path)
    elif path.is_dir():
        if (path / "labelmap.txt").is_file() or (path / "annotations.xml").is_file():
            return "cvat"
        jsons = label_jsons(path)
        if len(jsons) == 1 and _json_kind(jsons[0]) == "coco":
            return "coco"
        if jsons:
            return "labelme"
        if any(path.rglob("*.png")):
            return "png"
    raise EvaluateError(
        f"{path}: cannot tell the labels' format (PNG masks, Labelme JSON, a CVAT export: "
        "annotations.xml or a mask export with labelmap.txt, or COCO JSON); give --format"
    )


def _json_kind(path: Path) -> str:
    data = read_json(path)
    if isinstance(data, dict) and "images" in data and "annotations" in data:
        return "coco"
    if isinstance(data, dict) and "shapes" in data:
        return "labelme"
    raise EvaluateError(f"{path}: neither COCO (images, annotations) nor Labelme (shapes) JSON")


def read_json(path: Path) -> object:
    """Read a JSON file, with a one-line error naming it."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise EvaluateError(f"{path}: not a readable JSON file ({err})") from err


def open_labels(path: str | Path, format: str = "auto", classes: Classes | None = None) -> LabelSet:
    """Open hand labels: a file or folder of PNG masks, Labelme, CVAT or COCO annotations.

    Raises:
        EvaluateError: for a missing path, an unknown format, or a file that does not parse.
    """
    from autolabel.evaluate.formats import coco, cvat, cvat_xml, labelme, png

    root = Path(path)
    if not root.exists():
        raise EvaluateError(f"{root}: labels not found")
    kind = detect(root) if format == "auto" else format
    names = classes or Classes.parse(None)
    readers: dict[str, Callable[[Path, Classes], LabelSet]] = {
        "png": png.PngLabels.open,
        "labelme": labelme.LabelmeLabels.open,
        "cvat": cvat_xml.CvatXmlLabels.open if _is_cvat_xml(root) else cvat.CvatLabels.open,
        "coco": coco.CocoLabels.open,
    }
    if kind not in readers:
        raise EvaluateError(f"--format {kind!r}: give auto, {', '.join(FORMATS)}")
    return readers[kind](root, names)


def _is_cvat_xml(root: Path) -> bool:
    """Tell a CVAT for images XML export from a Segmentation mask export."""
    return root.suffix.lower() == ".xml" or (root.is_dir() and (root / "annotations.xml").is_file())
