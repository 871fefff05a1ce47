"""Hand-label formats and metrics: real files written from known masks, IoUs computed apart."""

import base64
import json
import math

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from pycocotools import mask as coco_mask

from autolabel.dataset import FRAMES, write_png, write_table
from autolabel.errors import EvaluateError
from autolabel.evaluate.formats.labelme import labelme_document
from autolabel.evaluate.labels import Classes, detect, open_labels
from autolabel.evaluate.metrics import boundary, boundary_counts, boundary_f1, confusion, scores
from autolabel.evaluate.run import evaluate_dataset

H, W = 48, 64
CROP, LANE, IGNORE = 1, 2, 255


def reference_mask():
    """Rectangles and a triangle whose rasterisation is unambiguous at pixel centres."""
    m = np.zeros((H, W), np.uint8)
    m[10:40, 5:20] = CROP  # rows 10..39, cols 5..19
    m[10:40, 20:45] = LANE
    v, u = np.mgrid[0:H, 0:W]
    m[(u >= 45) & (u <= 60) & (v >= 10) & (v <= 10 + (u - 45))] = CROP  # right triangle
    return m


def auto_mask():
    """A shifted, imperfect labelling of the same scene."""
    m = np.zeros((H, W), np.uint8)
    m[12:42, 7:22] = CROP
    m[12:42, 22:47] = LANE
    return m


def iou(a, b, k, keep=None):
    keep = np.ones(a.shape, bool) if keep is None else keep
    x, y = (a == k) & keep, (b == k) & keep
    return np.count_nonzero(x & y) / np.count_nonzero(x | y)


def write_dataset(root, masks, recordings=None):
    """A minimal dataset: frames.parquet, frame images and the project stage's masks."""
    rows = []
    for i, m in enumerate(masks):
        rec = recordings[i] if recordings else "drive"
        fid = f"{rec}-{i:06d}"
        write_png(root / f"frames/{rec}/{fid}.png", np.full((H, W, 3), 90, np.uint8))
        write_png(root / f"masks/{rec}/{fid}.png", m)
        rows.append(
            {
                "frame_id": fid,
                "recording": rec,
                "image_path": f"frames/{rec}/{fid}.png",
                "width": W,
                "height": H,
                "mask_path": f"masks/{rec}/{fid}.png",
            }
        )
    write_table(root / FRAMES, pa.Table.from_pylist(rows))
    return [r["frame_id"] for r in rows]


def test_confusion_and_scores_match_independent_counts():
    ref, got = reference_mask(), auto_mask()
    ref[0:3, 0:3] = IGNORE
    cm = confusion(ref, got)
    keep = ref != IGNORE
    assert cm.sum() == keep.sum()
    s = scores(cm)
    for k, name in ((CROP, "crop"), (LANE, "lane")):
        assert s["classes"][name]["iou"] == pytest.approx(iou(ref, got, k, keep), abs=1e-12)
        tp = np.count_nonzero((ref == k) & (got == k))
        assert s["classes"][name]["precision"] == pytest.approx(tp / np.count_nonzero(got == k))
        assert s["classes"][name]["recall"] == pytest.approx(tp / np.count_nonzero(ref == k))
    ious = [iou(ref, got, k, keep) for k in (CROP, LANE)]
    assert s["miou"] == pytest.approx(np.mean(ious))
    n = [np.count_nonzero(ref == k) for k in (CROP, LANE)]
    assert s["fwiou"] == pytest.approx(np.dot(n, ious) / sum(n))
    assert s["pixel_accuracy"] == pytest.approx(np.count_nonzero((ref == got) & keep) / keep.sum())


def test_ids_that_would_wrap_into_real_cells_are_refused(tmp_path):
    """uint8 reference * 3 + scored: a scored 3 read as (crop, background), a reference 85 as
    (background, ...) after wrapping; neither may land in the matrix."""
    ref, got = reference_mask(), auto_mask()
    assert confusion(ref, got).sum() == ref.size
    for bad_ref, bad_got, match in (
        (ref, np.where(got == LANE, 3, got).astype(np.uint8), r"scored label id 3"),
        (np.where(ref == CROP, 85, ref).astype(np.uint8), got, r"reference label id 85"),
    ):
        with pytest.raises(ValueError, match=match):
            confusion(bad_ref, bad_got)
    ignored = ref.copy()
    ignored[:4] = IGNORE  # 255 is the one id above 2 a reference may hold
    assert confusion(ignored, got).sum() == ref.size - 4 * W
    # Auto labels may say "not scored" too (--ignore-band): those pixels leave the matrix, and
    # the rest count as they would without them (a wrapped 255 would add 3 * 85 + ...).
    unsure = got.copy()
    unsure[-3:] = IGNORE
    want = confusion(ref[:-3], got[:-3])
    np.testing.assert_array_equal(confusion(ref, unsure), want)
    both = ignored.copy()
    both[-3:] = ref[-3:]
    np.testing.assert_array_equal(confusion(both, unsure), confusion(ref[4:-3], got[4:-3]))
    # A project mask with such ids (a foreign or damaged file) is named, not scored.
    root = tmp_path / "ds"
    ids = write_dataset(root, [got, got])
    write_png(root / "masks" / "drive" / f"{ids[1]}.png", np.where(got == LANE, 7, got))
    write_png(tmp_path / "labels" / f"{ids[0]}.png", ref)
    write_png(tmp_path / "labels" / f"{ids[1]}.png", ref)
    with pytest.raises(EvaluateError, match=rf"{ids[1]}\.png: label id 7 in a project mask"):
        evaluate_dataset(root, tmp_path / "report", labels=tmp_path / "labels")


def test_boundary_f1_of_a_shifted_edge():
    ref = np.zeros((20, 20), np.uint8)
    ref[:, 10:] = CROP
    assert boundary_f1(boundary_counts(ref, ref)) == {"2px": 1.0, "5px": 1.0}
    shifted = np.zeros_like(ref)
    shifted[:, 14:] = CROP  # 4 px off (boundaries 2 px wide: 3 and 4 px apart)
    assert boundary_f1(boundary_counts(ref, shifted)) == {"2px": 0.0, "5px": 1.0}
    assert boundary(ref).sum() == 2 * 20  # both sides of the edge


def test_boundary_matches_agree_with_a_distance_transform():
    ref, got = reference_mask(), auto_mask()
    ref[30:34, 50:60] = IGNORE
    counts = boundary_counts(ref, got)
    got_masked = np.where(ref == IGNORE, IGNORE, got).astype(np.uint8)
    ref_b, got_b = boundary(ref), boundary(got_masked)

    def dist(edges):
        free = np.where(edges, 0, 255).astype(np.uint8)
        return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)

    for i, tol in enumerate((2, 5)):
        want = [
            np.count_nonzero(dist(ref_b)[got_b] <= tol),
            got_b.sum(),
            np.count_nonzero(dist(got_b)[ref_b] <= tol),
            ref_b.sum(),
        ]
        assert counts[i].tolist() == want


def test_png_masks(tmp_path):
    ref = reference_mask()
    ref[0:4, 0:4] = IGNORE
    write_png(tmp_path / "labels" / "drive-000000.png", ref)
    labels = open_labels(tmp_path / "labels")
    assert labels.format == "png"
    assert np.array_equal(labels.read("drive-000000", (H, W)), ref)
    with pytest.raises(EvaluateError, match=r"drive-000000\.png: the labels are 64x48 px"):
        labels.read("drive-000000", (H + 1, W))
    write_png(tmp_path / "bad" / "x.png", np.full((H, W), 7, np.uint8))
    with pytest.raises(EvaluateError, match=r"x\.png: label ids \[7\]"):
        open_labels(tmp_path / "bad").read("x", (H, W))


def _labelme_shapes():
    def shape(label, points, kind="polygon"):
        return {"label": label, "points": points, "shape_type": kind, "flags": {}}

    return [
        shape("Crop", [[5, 10], [19, 39]], "rectangle"),
        shape("lane", [[20, 10], [44, 10], [44, 39], [20, 39]]),
        shape("crop row", [[45, 10], [60, 25], [60, 10]]),
        shape("note", [[1, 1], [2, 2]], "line"),  # no area: skipped (and its label unknown)
    ]


def test_labelme_polygons_and_rectangles(tmp_path):
    doc = {"version": "5.5.0", "shapes": _labelme_shapes()[:3], "imageHeight": H, "imageWidth": W}
    (tmp_path / "drive-000000.json").write_text(json.dumps(doc))
    labels = open_labels(tmp_path)
    assert labels.format == "labelme"
    assert np.array_equal(labels.read("drive-000000", (H, W)), reference_mask())


def test_labelme_mask_shapes_round_trip(tmp_path):
    ref = reference_mask()
    ref[40:44, 0:10] = IGNORE
    doc = labelme_document(ref, "../frames/drive-000000.png")
    assert {s["shape_type"] for s in doc["shapes"]} == {"mask"}
    (tmp_path / "drive-000000.json").write_text(json.dumps(doc))
    assert np.array_equal(open_labels(tmp_path).read("drive-000000", (H, W)), ref)
    # Labelme's own reading of a mask shape: the PNG pasted at the first point.
    crop = next(s for s in doc["shapes"] if s["label"] == "crop")
    bits = cv2.imdecode(np.frombuffer(base64.b64decode(crop["mask"]), np.uint8), 0)
    (x1, y1), (x2, y2) = np.asarray(crop["points"]).astype(int)
    assert bits.shape == (y2 - y1 + 1, x2 - x1 + 1)


def test_labelme_unknown_class_and_classes_option(tmp_path):
    doc = {"shapes": [{"label": "weed", "points": [[1, 1], [9, 1], [9, 9]]}]}
    doc.update(imageHeight=H, imageWidth=W)
    (tmp_path / "f.json").write_text(json.dumps(doc))
    with pytest.raises(
        EvaluateError, match=r"f\.json: unknown class 'weed'; map it with --classes"
    ):
        open_labels(tmp_path).read("f", (H, W))
    mask = open_labels(tmp_path, classes=Classes.parse("weed=2")).read("f", (H, W))
    assert mask[5, 8] == LANE
    with pytest.raises(EvaluateError, match="--classes 'weed=3'"):
        Classes.parse("weed=3")


def write_cvat(root, masks):
    """A CVAT Segmentation mask 1.1 export, laid out as CVAT writes it."""
    colours = {0: (0, 0, 0), CROP: (250, 50, 83), LANE: (51, 221, 255), IGNORE: (255, 255, 255)}
    (root / "ImageSets" / "Segmentation").mkdir(parents=True)
    (root / "labelmap.txt").write_text(
        "# label:color_rgb:parts:actions\nbackground:0,0,0::\ncrop:250,50,83::\n"
        "lane:51,221,255::\nignore:255,255,255::\n"
    )
    (root / "ImageSets" / "Segmentation" / "default.txt").write_text("\n".join(masks) + "\n")
    for name, m in masks.items():
        rgb = np.zeros((*m.shape, 3), np.uint8)
        for k, c in colours.items():
            rgb[m == k] = c
        write_png(root / "SegmentationClass" / f"{name}.png", rgb[..., ::-1])  # OpenCV is BGR


def test_cvat_export(tmp_path):
    ref = reference_mask()
    ref[0:5, 0:5] = IGNORE
    write_cvat(tmp_path / "export", {"drive-000000": ref})
    labels = open_labels(tmp_path / "export")
    assert labels.format == "cvat"
    assert np.array_equal(labels.read("drive-000000", (H, W)), ref)
    bad = tmp_path / "export" / "SegmentationClass" / "drive-000000.png"
    write_png(bad, np.full((H, W, 3), 7, np.uint8))
    with pytest.raises(EvaluateError, match=r"colour \(7,7,7\) is not in labelmap\.txt"):
        labels.read("drive-000000", (H, W))


def write_coco(path, masks, rle=False, uncompressed=False):
    """COCO JSON of masks: rectangles as polygons, or every class as an RLE (pycocotools)."""
    images, anns = [], []
    for i, (name, m) in enumerate(masks.items(), start=1):
        images.append({"id": i, "file_name": f"images/{name}.png", "width": W, "height": H})
        for k in (CROP, LANE):
            if rle:
                bits = np.asfortranarray((m == k).astype(np.uint8))
                enc = coco_mask.encode(bits)
                seg = {"size": enc["size"], "counts": enc["counts"].decode("ascii")}
                if uncompressed:  # COCO's iscrowd form: run lengths, column-major
                    flat = bits.ravel(order="F")
                    edges = np.flatnonzero(np.diff(np.concatenate([[0], flat, [2]])))
                    counts = np.diff(np.concatenate([[0], edges]))
                    seg = {"size": [H, W], "counts": [int(c) for c in counts]}
                anns.append({"image_id": i, "category_id": 10 + k, "segmentation": seg})
                continue
            rows, cols = np.nonzero(m == k)
            x0, x1, y0, y1 = cols.min(), cols.max() + 1, rows.min(), rows.max() + 1
            # COCO coordinates are pixel corners: the box covers pixels x0 .. x1 - 1.
            poly = [float(v) for v in (x0, y0, x1, y0, x1, y1, x0, y1)]
            anns.append({"image_id": i, "category_id": 10 + k, "segmentation": [poly]})
    for n, a in enumerate(anns):
        a.update(id=n + 1, iscrowd=0)
    cats = [{"id": 11, "name": "crop"}, {"id": 12, "name": "lane"}]
    path.write_text(json.dumps({"images": images, "annotations": anns, "categories": cats}))


@pytest.mark.parametrize(("rle", "uncompressed"), [(False, False), (True, False), (True, True)])
def test_coco_polygons_and_rle(tmp_path, rle, uncompressed):
    ref = reference_mask() if rle else auto_mask()  # polygons: rectangles only
    write_coco(tmp_path / "instances_default.json", {"drive-000000": ref}, rle, uncompressed)
    assert detect(tmp_path) == "coco"
    labels = open_labels(tmp_path / "instances_default.json")
    assert labels.keys() == ["drive-000000"]
    assert np.array_equal(labels.read("drive-000000", (H, W)), ref)


@pytest.mark.parametrize("kind", ["png", "labelme", "cvat", "coco"])
def test_each_format_scores_the_ious_of_its_masks(tmp_path, kind):
    refs = [reference_mask(), np.roll(reference_mask(), 3, axis=1)]
    autos = [auto_mask(), auto_mask()]
    ids = write_dataset(tmp_path / "ds", autos)
    labels = tmp_path / "labels"
    labels.mkdir()
    if kind == "png":
        for fid, m in zip(ids, refs, strict=True):
            write_png(labels / f"{fid}.png", m)
    elif kind == "labelme":
        for fid, m in zip(ids, refs, strict=True):
            (labels / f"{fid}.json").write_text(json.dumps(labelme_document(m, f"{fid}.png")))
    elif kind == "cvat":
        write_cvat(labels / "export", dict(zip(ids, refs, strict=True)))
        labels = labels / "export"
    else:
        write_coco(labels / "coco.json", dict(zip(ids, refs, strict=True)), rle=True)
    report = evaluate_dataset(tmp_path / "ds", tmp_path / "out", labels=labels, format=kind)
    ref, got = np.stack(refs), np.stack(autos)
    assert report["frames"] == 2
    assert report["scored"] == "auto labels"
    assert report["reference"] == "hand labels"
    for k, name in ((CROP, "crop"), (LANE, "lane")):
        assert report["classes"][name]["iou"] == pytest.approx(iou(ref, got, k), abs=1e-12)
    assert report["per_recording"]["drive"]["miou"] == pytest.approx(report["miou"])
    assert (tmp_path / "out" / "worst.png").is_file()


def test_unmatched_files_and_frames_are_listed(tmp_path):
    ids = write_dataset(tmp_path / "ds", [auto_mask()] * 3)
    write_png(tmp_path / "labels" / f"{ids[1]}.png", reference_mask())
    write_png(tmp_path / "labels" / "somewhere-else.png", reference_mask())
    report = evaluate_dataset(tmp_path / "ds", tmp_path / "out", labels=tmp_path / "labels")
    assert report["frames"] == 1
    assert report["labels"]["unmatched"] == ["somewhere-else"]
    assert report["labels"]["frames_without_ids"] == [ids[0], ids[2]]
    assert report["labels"]["frames_without"] == 2


def test_ignore_band_drops_pixels_near_reference_edges(tmp_path):
    ref, got = reference_mask(), auto_mask()
    write_dataset(tmp_path / "ds", [got])
    write_png(tmp_path / "labels" / "drive-000000.png", ref)
    report = evaluate_dataset(
        tmp_path / "ds", tmp_path / "out", labels=tmp_path / "labels", ignore_band=3
    )
    d = cv2.distanceTransform(
        np.where(boundary(ref), 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )
    keep = d > 3
    band = report["ignore_band"]
    assert band["px"] == 3
    assert band["classes"]["crop"]["iou"] == pytest.approx(iou(ref, got, CROP, keep))
    assert band["classes"]["crop"]["iou"] > report["classes"]["crop"]["iou"]
    assert math.isfinite(report["boundary_f1"]["2px"])


def test_per_recording_sums_and_dataset_sums(tmp_path):
    refs = [reference_mask(), np.roll(reference_mask(), 5, axis=0), reference_mask()]
    autos = [auto_mask(), auto_mask(), np.roll(auto_mask(), -4, axis=1)]
    ids = write_dataset(tmp_path / "ds", autos, ["a", "b", "a"])
    for fid, m in zip(ids, refs, strict=True):
        write_png(tmp_path / "labels" / f"{fid}.png", m)
    report = evaluate_dataset(tmp_path / "ds", tmp_path / "out", labels=tmp_path / "labels")
    per = report["per_recording"]
    assert sorted(per) == ["a", "b"]
    assert per["a"]["frames"] == 2
    ref_a, got_a = np.stack([refs[0], refs[2]]), np.stack([autos[0], autos[2]])
    assert per["a"]["classes"]["lane"]["iou"] == pytest.approx(iou(ref_a, got_a, LANE))
    # The dataset's IoU is of the summed counts, not the mean of the frames' IoUs.
    ref, got = np.stack(refs), np.stack(autos)
    assert report["classes"]["crop"]["iou"] == pytest.approx(iou(ref, got, CROP))
    frames = pq.read_table(tmp_path / "out" / "evaluation.parquet").to_pylist()
    assert [r["frame_id"] for r in frames] == ids
    for r, a, b in zip(frames, refs, autos, strict=True):
        assert r["iou_crop"] == pytest.approx(iou(a, b, CROP))
