"""The hf and webdataset exports, read back with their consumers and compared with the dataset."""

import io
import json
import shutil
import sys
import tarfile

import cv2
import numpy as np
import pyarrow as pa
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import FRAMES, VIEWS, Dataset
from autolabel.errors import ExportError
from autolabel.export import export_dataset


@pytest.fixture(scope="module")
def datasets():
    """Hugging Face `datasets` (the hf export's consumer), imported only by the tests using it."""
    return pytest.importorskip("datasets")


@pytest.fixture(scope="module")
def wds():
    """webdataset, which imports torch where torch is installed (~4 s of CPU): slow tests only."""
    return pytest.importorskip("webdataset")


def expected(root, table):
    rows = Dataset(root).read(FRAMES if table == "frames" else VIEWS).to_pylist()
    return [r for r in rows if r["split"] is not None]


def key(r, table):
    return str(r["view_id"] if table == "views" else r["frame_id"]).replace(".", "_")


@pytest.mark.parametrize("table", ["frames", "views"])
def test_hf_loads_with_datasets_from_anywhere(datasets, split_ds, tmp_path, monkeypatch, table):
    out = tmp_path / "hf"
    r = export_dataset(split_ds, "hf", out, table=table, shard_mb=0.001)
    want = expected(split_ds, table)
    assert sum(r.samples.values()) == len(want)
    assert r.skipped == (1 if table == "frames" else 2)  # the frame without a pose
    monkeypatch.chdir(tmp_path / "..")
    loaded = datasets.load_dataset("parquet", data_dir=str(out), cache_dir=str(tmp_path / "c"))
    hub = {"train": "train", "val": "validation", "test": "test"}
    assert set(loaded) == {hub[r["split"]] for r in want}
    for split, part in loaded.items():
        mine = [w for w in want if hub[w["split"]] == split]
        assert part.num_rows == len(mine)
        raw = part.cast_column("image", datasets.Image(decode=False))
        for got, w, enc in zip(part, mine, raw, strict=True):
            assert enc["image"]["bytes"] == (split_ds / w["image_path"]).read_bytes()
            mask = np.asarray(got["mask"])
            assert np.array_equal(mask, cv2.imread(str(split_ds / w["mask_path"]), -1))
            assert got["stamp_ns"] == w["stamp_ns"]
            assert got["lateral_offset_m"] == pytest.approx(w["lateral_offset_m"])
            if table == "views":
                names = part.features["class"].names
                assert names[got["class"]] == w["class"]
                assert got["row_angle_deg"] == pytest.approx(w["row_angle_deg"])
            else:
                assert got["yaw_deg"] == pytest.approx(w["yaw_deg"])
    assert len(r.files["train"]) >= 1
    assert "path: data/train-*.parquet" in (out / "README.md").read_text()


@pytest.mark.slow
def test_webdataset_shards_read_back(wds, split_ds, tmp_path):
    out = tmp_path / "wds"
    r = export_dataset(split_ds, "webdataset", out, table="views", shard_mb=0.0001)
    want = {key(w, "views"): w for w in expected(split_ds, "views")}
    assert all(len(f) == r.samples[s] for s, f in r.files.items())  # tiny shards: one each
    seen = {}
    for split, names in r.files.items():
        urls = [str(out / n) for n in names]
        for sample in wds.WebDataset(urls, shardshuffle=False, empty_check=False):
            w = want[sample["__key__"]]
            meta = json.loads(sample["json"])
            assert meta["split"] == split == w["split"]
            assert meta["yaw_deg"] == pytest.approx(w["yaw_deg"])
            assert sample["image.png"] == (split_ds / w["image_path"]).read_bytes()
            assert sample["mask.png"] == (split_ds / w["mask_path"]).read_bytes()
            seen[sample["__key__"]] = split
    assert seen.keys() == want.keys()
    with tarfile.open(out / r.files["train"][0]) as tar:
        names = tar.getnames()
    assert sorted(n.rsplit(".", 2)[-2:][-1] for n in names) == ["json", "png", "png"]
    assert json.loads((out / "export.json").read_text())["split"]["by"] == "section"


def test_refuses_to_overwrite_without_the_flag(split_ds, tmp_path):
    out = tmp_path / "wds"
    export_dataset(split_ds, "webdataset", out)
    with pytest.raises(ExportError, match="not empty; give --overwrite"):
        export_dataset(split_ds, "webdataset", out)
    export_dataset(split_ds, "webdataset", out, overwrite=True)
    other = tmp_path / "other"
    other.mkdir()
    (other / "precious.txt").write_text("x")
    with pytest.raises(ExportError, match="not an export"):
        export_dataset(split_ds, "webdataset", other, overwrite=True)
    assert (other / "precious.txt").exists()


def test_cli_export(split_ds, tmp_path):
    out = tmp_path / "cli"
    res = CliRunner().invoke(
        main, ["export", str(split_ds), "--format", "webdataset", "-o", str(out), "-q"]
    )
    assert res.exit_code == 0, res.output
    assert res.output == ""
    with tarfile.open(out / "train-000000.tar") as tar:
        member = next(m for m in tar.getmembers() if m.name.endswith(".json"))
        meta = json.load(io.TextIOWrapper(tar.extractfile(member)))
    assert meta["split"] == "train"
    res = CliRunner().invoke(main, ["export", str(split_ds), "--format", "hf", "-o", str(out)])
    assert res.exit_code == 1
    assert "give --overwrite" in res.output


def test_a_table_rewritten_after_the_split_is_refused(split_ds, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(split_ds, root)
    views = Dataset(root).read(VIEWS)
    Dataset(root).write(VIEWS, views.drop_columns(["split"]))
    with pytest.raises(ExportError, match=r"no split column.*run 'autolabel split' again"):
        export_dataset(root, "webdataset", tmp_path / "out", table="views")


def test_hf_without_datasets_names_the_extra(split_ds, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "datasets", None)  # as if not installed
    with pytest.raises(ExportError, match=r"pip install 'autolabel\[hf\]'"):
        export_dataset(split_ds, "hf", tmp_path / "out")


@pytest.fixture
def jpeg_ds(split_ds, tmp_path):
    """The split dataset with its frames stored as recorded JPEGs, as most robots record them."""
    root = tmp_path / "jpeg"
    shutil.copytree(split_ds, root)
    ds = Dataset(root)
    table = ds.read(FRAMES)
    paths = []
    for rel in table.column("image_path").to_pylist():
        image = cv2.imread(str(root / rel))
        jpg = rel.replace(".png", ".jpg")
        (root / jpg).write_bytes(cv2.imencode(".jpg", image)[1].tobytes())
        paths.append(jpg)
    ds.write(FRAMES, table.set_column(table.schema.get_field_index("image_path"), "image_path",
                                      pa.array(paths)))  # fmt: skip
    return root


@pytest.mark.slow
def test_recorded_jpegs_pass_through_unchanged(datasets, wds, jpeg_ds, tmp_path, monkeypatch):
    want = {key(w, "frames"): w for w in expected(jpeg_ds, "frames")}
    r = export_dataset(jpeg_ds, "webdataset", tmp_path / "wds")
    urls = [str(tmp_path / "wds" / n) for names in r.files.values() for n in names]
    for sample in wds.WebDataset(urls, shardshuffle=False, empty_check=False):
        path = jpeg_ds / want[sample["__key__"]]["image_path"]
        assert sample["image.jpg"] == path.read_bytes()
    export_dataset(jpeg_ds, "hf", tmp_path / "hf")
    monkeypatch.chdir(tmp_path)
    # The Hub's way: the dataset card's configs name the splits' files.
    loaded = datasets.load_dataset(str(tmp_path / "hf"), cache_dir=str(tmp_path / "c"))
    train = loaded["train"].cast_column("image", datasets.Image(decode=False))
    first = want[key(train[0], "frames")]
    assert train[0]["image"]["bytes"] == (jpeg_ds / first["image_path"]).read_bytes()
    assert loaded["train"][0]["image"].format == "JPEG"


@pytest.mark.parametrize("table", ["frames", "views"])
def test_hf_card_names_classes_columns_units_split_licence(split_ds, tmp_path, table):
    import pyarrow.parquet as pq

    out = tmp_path / "hf"
    r = export_dataset(split_ds, "hf", out, table=table)
    card = (out / "README.md").read_text()
    front, body = card.split("\n---\n", 1)
    assert "license: unknown  # fill in" in front
    for line in ("| 0 | background |", "| 1 | crop |", "| 2 | lane |", "| 255 | ignore"):
        assert line in body
    shard = next(f for fs in r.files.values() for f in fs)
    schema = pq.read_schema(out / shard)
    rows = {line.split("`")[1]: line for line in body.splitlines() if line.startswith("| `")}
    assert set(rows) == set(schema.names)  # every column, and only those
    assert "| metres |" in rows["lateral_offset_m"]
    assert "| degrees |" in rows["heading_error_deg"]
    assert "| ns since the Unix epoch |" in rows["stamp_ns"]
    assert "| px |" in rows["width"]
    if table == "views":
        assert "`class` is a class label: 0 left, 1 straight, 2 right." in body
    params = Dataset(split_ds).stage("split")["params"]
    assert f"`autolabel split --by {params['by']}`" in body
    assert f"section_length_m {params['section_length_m']}" in body
    assert f"seed {params['seed']}" in body
    assert "## Citation" in body
