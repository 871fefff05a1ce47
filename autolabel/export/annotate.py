"""Pre-annotations for annotation tools: a dataset's masks as Labelme, CVAT or COCO files.

Annotators then correct the auto labels instead of drawing them, and `autolabel evaluate
DATASET --labels OUT` reads the corrected (or uncorrected) files back. Every frame or view with
a mask is written, whatever its split, with its image byte for byte under a key safe in file
names (the frame_id or view_id, `/` as `_`), which `evaluate` matches to the frame again.

- `labelme`: `OUT/<key>.<ext>` and `OUT/<key>.json` side by side (Labelme opens the folder),
  one polygon per region, painted in file order; vertices at pixel centres.
- `cvat`: `OUT/annotations.xml` in CVAT for images 1.1 and `OUT/images/`; polygons with
  `z_order` in paint order, vertices at pixel centres (CVAT's pixel (u, v) spans u..u+1, so
  the vertices are written at u+0.5, v+0.5).
- `coco`: `OUT/annotations.json` and `OUT/images/`; one RLE annotation (`iscrowd` 1) per class
  present in an image, exact.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from autolabel.atomic import write_bytes
from autolabel.dataset import Dataset, read_png, write_json
from autolabel.errors import ExportError
from autolabel.export.polygons import NAMES, coco_rle, mask_polygons
from autolabel.export.samples import read_stored

ANNOTATION_FORMATS = ("labelme", "cvat", "coco")
CVAT_XML = "annotations.xml"
COCO_JSON = "annotations.json"
IMAGES = "images"


@dataclass(frozen=True)
class Item:
    """One frame or view to annotate: its key, image file and bytes, mask."""

    key: str
    ext: str
    image: bytes
    mask: np.ndarray


def file_key(table: str, row: dict[str, Any]) -> str:
    """Return the key of a row's files: its frame_id or view_id, safe in a file name."""
    ident = str(row["view_id"] if table == "views" else row["frame_id"])
    return ident.replace("/", "_").replace("\\", "_")


def annotated_rows(data: pa.Table) -> list[dict[str, Any]]:
    """Return the rows that have a mask (those an annotator can correct)."""
    if "mask_path" not in data.column_names:
        return []
    return [r for r in data.to_pylist() if r.get("mask_path")]


def _items(ds: Dataset, table: str, rows: list[dict[str, Any]]) -> Iterator[Item]:
    seen: set[str] = set()
    for row in rows:
        key = file_key(table, row)
        if key in seen:
            raise ExportError(f"{table}: two rows have the key {key!r}; their files would clash")
        seen.add(key)
        suffix = Path(row["image_path"]).suffix.lower()
        yield Item(
            key,
            "jpg" if suffix in (".jpg", ".jpeg") else "png",
            read_stored(ds, row["image_path"]),
            read_png(ds.path(row["mask_path"])),
        )


def write_annotations(
    ds: Dataset,
    table: str,
    rows: list[dict[str, Any]],
    fmt: str,
    out: Path,
    step: Callable[[int], None],
) -> list[str]:
    """Write the rows' images and masks as `fmt` pre-annotations in `out`; return the files."""
    items = _items(ds, table, rows)
    if fmt == "labelme":
        return _labelme(items, out, step)
    if fmt == "cvat":
        return _cvat(items, out, step)
    if fmt == "coco":
        return _coco(items, out, step)
    raise ExportError(f"--format {fmt!r}: give one of {', '.join(ANNOTATION_FORMATS)}")


def _labelme(items: Iterator[Item], out: Path, step: Callable[[int], None]) -> list[str]:
    files = []
    for it in items:
        image = f"{it.key}.{it.ext}"
        write_bytes(out / image, it.image)
        h, w = it.mask.shape
        shapes = [
            {
                "label": NAMES[o.label],
                "points": o.points.tolist(),
                "group_id": None,
                "description": "autolabel",
                "shape_type": "polygon",
                "flags": {},
            }
            for o in mask_polygons(it.mask)
        ]
        doc: dict[str, Any] = {
            "version": "5.5.0",
            "flags": {},
            "shapes": shapes,
            "imagePath": image,
            "imageData": None,
            "imageHeight": int(h),
            "imageWidth": int(w),
        }
        write_json(out / f"{it.key}.json", doc)
        files += [image, f"{it.key}.json"]
        step(1)
    return files


def _cvat(items: Iterator[Item], out: Path, step: Callable[[int], None]) -> list[str]:
    root = ET.Element("annotations")
    ET.SubElement(root, "version").text = "1.1"
    meta = ET.SubElement(ET.SubElement(root, "meta"), "task")
    labels = ET.SubElement(meta, "labels")
    for name in NAMES.values():
        label = ET.SubElement(labels, "label")
        ET.SubElement(label, "name").text = name
        ET.SubElement(label, "type").text = "polygon"
    files = []
    for n, it in enumerate(items):
        name = f"{IMAGES}/{it.key}.{it.ext}"
        write_bytes(out / name, it.image)
        h, w = it.mask.shape
        image = ET.SubElement(root, "image", id=str(n), name=name, width=str(w), height=str(h))
        for z, o in enumerate(mask_polygons(it.mask)):
            points = ";".join(f"{x + 0.5:.1f},{y + 0.5:.1f}" for x, y in o.points)
            ET.SubElement(
                image,
                "polygon",
                label=NAMES[o.label],
                source="auto",
                occluded="0",
                points=points,
                z_order=str(z),
            )
        files.append(name)
        step(1)
    ET.indent(root)
    write_bytes(out / CVAT_XML, ET.tostring(root, encoding="utf-8", xml_declaration=True))
    return [CVAT_XML, *files]


def _coco(items: Iterator[Item], out: Path, step: Callable[[int], None]) -> list[str]:
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    classes = [k for k in NAMES if k != 0]
    for n, it in enumerate(items, start=1):
        name = f"{IMAGES}/{it.key}.{it.ext}"
        write_bytes(out / name, it.image)
        h, w = it.mask.shape
        images.append({"id": n, "file_name": name, "width": int(w), "height": int(h)})
        for k in classes:
            bits = it.mask == k
            if not bits.any():
                continue
            rows, cols = np.nonzero(bits)
            x0, y0 = int(cols.min()), int(rows.min())
            box = [x0, y0, int(cols.max()) - x0 + 1, int(rows.max()) - y0 + 1]
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": n,
                    "category_id": k,
                    "segmentation": coco_rle(bits),
                    "area": int(bits.sum()),
                    "bbox": box,
                    "iscrowd": 1,
                }
            )
        step(1)
    doc = {
        "info": {"description": "autolabel pre-annotations"},
        "images": images,
        "annotations": annotations,
        "categories": [{"id": k, "name": NAMES[k], "supercategory": ""} for k in classes],
    }
    write_bytes(out / COCO_JSON, json.dumps(doc).encode())
    return [COCO_JSON, *(i["file_name"] for i in images)]
