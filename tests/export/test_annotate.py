"""Pre-annotations for Labelme, CVAT and COCO: written from the masks, read back by evaluate."""

import json
import warnings

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from projection_fixtures import make_dataset

from autolabel.cli import main
from autolabel.dataset import FRAMES, VIEWS, Dataset
from autolabel.errors import ExportError
from autolabel.evaluate.labels import Classes, open_labels
from autolabel.evaluate.run import evaluate_dataset
from autolabel.export import export_dataset
from autolabel.export.annotate import file_key
from autolabel.export.polygons import coco_rle, mask_polygons, paint_outlines

FORMATS = ("labelme", "cvat", "coco")


def blobs(seed, shape=(90, 130)):
    """A mask of every id, with holes, islands in holes and single pixels."""
    rng = np.random.default_rng(seed)
    smooth = cv2.GaussianBlur(rng.random(shape), (0, 0), 3)
    mask = (np.argsort(np.argsort(smooth.ravel())).reshape(shape) * 3 // smooth.size).astype(
        np.uint8
    )
    mask[rng.random(shape) < 0.01] = 255
    mask[40:50, 40:80] = 1
    mask[43:47, 50:70] = 0  # a background hole ...
    mask[44:46, 55:60] = 2  # ... holding a lane island
    return mask


@pytest.mark.parametrize("seed", range(4))
def test_outlines_paint_the_mask_back_exactly(seed):
    mask = blobs(seed)
    outlines = mask_polygons(mask)
    assert {o.label for o in outlines} == {0, 1, 2, 255}
    assert np.array_equal(paint_outlines(outlines, mask.shape), mask)
    areas = [o.area for o in outlines]
    assert areas == sorted(areas, reverse=True)


def test_coco_rle_decodes_with_pycocotools():
    api = pytest.importorskip("pycocotools.mask")
    bits = blobs(1) == 1
    rle = coco_rle(bits)
    assert sum(rle["counts"]) == bits.size
    with warnings.catch_warnings():  # pycocotools 2.0.x under numpy 2, about itself
        warnings.simplefilter("ignore", DeprecationWarning)
        decoded = api.decode(api.frPyObjects(rle, *bits.shape))
    assert np.array_equal(decoded.astype(bool), bits)
    starts_on = np.zeros((3, 4), dtype=bool)
    starts_on[0, 0] = True
    assert coco_rle(starts_on)["counts"][:2] == [0, 1]


@pytest.mark.parametrize("fmt", FORMATS)
def test_uncorrected_frames_round_trip_through_evaluate(split_ds, tmp_path, fmt):
    if fmt == "coco":
        pytest.importorskip("pycocotools")
    out = tmp_path / fmt
    r = export_dataset(split_ds, fmt, out)
    frames = Dataset(split_ds).read(FRAMES).to_pylist()
    with_mask = [f for f in frames if f.get("mask_path")]
    assert r.samples == {"all": len(with_mask)}
    assert r.skipped == len(frames) - len(with_mask)
    record = json.loads((out / "export.json").read_text())
    assert not record["dataset"].startswith("/")  # relative: the pair moves together
    assert (out / record["dataset"]).resolve() == split_ds.resolve()
    report = evaluate_dataset(split_ds, tmp_path / "eval", labels=out)
    assert report["frames"] == len(with_mask)
    assert report["labels"]["unmatched"] == []
    for name in ("crop", "lane"):
        assert report["classes"][name]["iou"] >= 0.999
    assert report["miou"] >= 0.999


@pytest.mark.parametrize("fmt", FORMATS)
def test_views_round_trip_key_by_key(split_ds, tmp_path, fmt):
    if fmt == "coco":
        pytest.importorskip("pycocotools")
    out = tmp_path / fmt
    export_dataset(split_ds, fmt, out, table="views")
    ds = Dataset(split_ds)
    views = [v for v in ds.read(VIEWS).to_pylist() if v["mask_path"]]
    labels = open_labels(out, "auto", Classes.parse(None))
    assert sorted(labels.keys()) == sorted(file_key("views", v) for v in views)
    for v in views:
        want = cv2.imread(str(split_ds / v["mask_path"]), cv2.IMREAD_UNCHANGED)
        got = labels.read(file_key("views", v), want.shape)
        assert np.array_equal(got, want)
    image = out / ("" if fmt == "labelme" else "images") / f"{file_key('views', views[0])}.png"
    assert image.read_bytes() == (split_ds / views[0]["image_path"]).read_bytes()


def test_cvat_xml_reader_paints_boxes_masks_in_z_order(tmp_path):
    """A hand-written CVAT for images file: a box under a polygon, an RLE mask on top."""
    (tmp_path / "annotations.xml").write_text(
        '<?xml version="1.0"?><annotations><version>1.1</version>'
        '<image id="0" name="a/f1.jpg" width="8" height="6">'
        '<polygon label="crop" points="1.2,1.2;4.8,1.2;4.8,3.8;1.2,3.8" z_order="1"/>'
        '<box label="lane" xtl="0" ytl="0" xbr="8" ybr="6" z_order="0"/>'
        '<mask label="background" rle="1,2" left="5" top="5" width="3" height="1" z_order="2"/>'
        "</image></annotations>"
    )
    labels = open_labels(tmp_path, "auto", Classes.parse(None))
    assert labels.format == "cvat"
    assert labels.keys() == ["f1"]
    got = labels.read("f1", (6, 8))
    want = np.full((6, 8), 2, np.uint8)
    want[1:4, 1:5] = 1  # the pixels whose centres (u + 0.5, v + 0.5) the polygon holds
    want[5, 6:8] = 0  # rle 1,2 over x 5..7: one off, then two on
    assert np.array_equal(got, want)


def test_export_refuses_a_dataset_without_masks_and_leaves_nothing(tmp_path):
    root = make_dataset(tmp_path / "ds")  # extracted, never projected
    out = tmp_path / "deep" / "out"
    with pytest.raises(ExportError, match="no frames have a mask; nothing to export"):
        export_dataset(root, "labelme", out)
    assert not (tmp_path / "deep").exists()
    res = CliRunner().invoke(main, ["export", str(root), "--format", "cvat", "-o", str(out)])
    assert res.exit_code == 1
    assert "nothing to export" in res.output
    assert not (tmp_path / "deep").exists()


def test_a_failed_export_keeps_the_earlier_one(split_ds, tmp_path):
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(split_ds, ds)
    out = tmp_path / "out"
    export_dataset(ds, "labelme", out)
    before = sorted(p.name for p in out.iterdir())
    mask = next(r["mask_path"] for r in Dataset(ds).read(FRAMES).to_pylist() if r["mask_path"])
    (ds / mask).unlink()
    with pytest.raises(Exception, match="not found"):
        export_dataset(ds, "labelme", out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_no_format_writes_zero_samples(tmp_path):
    root = make_dataset(tmp_path / "ds")
    ds = Dataset(root)
    ds.write(FRAMES, ds.read(FRAMES).slice(0, 0))
    for fmt in ("hf", "webdataset", "labelme"):
        with pytest.raises(ExportError, match="nothing to export"):
            export_dataset(root, fmt, tmp_path / fmt)
        assert not (tmp_path / fmt).exists()
    with pytest.raises(ExportError, match="no frames; nothing to export"):
        export_dataset(root, "mcap", tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()
