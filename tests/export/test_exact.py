"""Export values checked against independent computations, read with tarfile, pyarrow and mcap.

The consumers' round trips (test_shards, test_mcap) show the files load; these pin what they
hold: class ids in `ClassLabel` order, the pose quaternion and fix covariance of the MCAP, the
split of every member, the keys of ids with dots, the skipped rows.
"""

import json
import math
import shutil
import tarfile

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from autolabel.dataset import FRAMES, GNSS, VIEWS, Dataset
from autolabel.export import export_dataset

reader = pytest.importorskip("mcap.reader")
decoder = pytest.importorskip("mcap_protobuf.decoder")


def _quaternion(roll, pitch, yaw):
    """(x, y, z, w) of Rz(yaw) Ry(pitch) Rx(roll), as the product of the three axis rotations."""

    def mul(a, b):
        (ax, ay, az, aw), (bx, by, bz, bw) = a, b
        return (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        )

    qx = (math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2))
    qy = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    qz = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    return mul(mul(qz, qy), qx)


def test_views_class_ids_follow_left_straight_right(split_ds, tmp_path):
    pytest.importorskip("datasets")
    r = export_dataset(split_ds, "hf", tmp_path / "hf", table="views")
    rows = [v for v in Dataset(split_ds).read(VIEWS).to_pylist() if v["split"] is not None]
    ids = {"left": 0, "straight": 1, "right": 2}  # docs/export.md: ClassLabel order
    got = {}
    for split, names in r.files.items():
        for name in names:
            table = pq.read_table(tmp_path / "hf" / name)
            features = json.loads(table.schema.metadata[b"huggingface"])["info"]["features"]
            assert features["class"]["names"] == ["left", "straight", "right"]
            for row in table.select(["view_id", "class"]).to_pylist():
                got[row["view_id"]] = (split, row["class"])
    assert {v["view_id"] for v in rows} == set(got)
    for v in rows:
        assert got[v["view_id"]] == (v["split"], ids[v["class"]])
    assert r.skipped == sum(v["split"] is None for v in Dataset(split_ds).read(VIEWS).to_pylist())


@pytest.fixture
def posed_ds(split_ds, tmp_path):
    """The split dataset with fix positions and stds, a fix not used, and an id with a dot."""
    root = tmp_path / "ds"
    shutil.copytree(split_ds, root)
    ds = Dataset(root)
    table = ds.read(FRAMES)
    n = table.num_rows
    std = [0.02, 0.05, None, 0.03][:n]
    table = table.append_column("lat_deg", pa.array([59.66 + 1e-5 * i for i in range(n)]))
    table = table.append_column("lon_deg", pa.array([10.77 + 2e-5 * i for i in range(n)]))
    ds.write(FRAMES, table.append_column("horizontal_std_m", pa.array(std, pa.float64())))
    stamps = table.column("stamp_ns").to_pylist()
    ds.write(GNSS, pa.table({
        "kind": ["fix", "fix", "fix"], "used": [True, False, True],
        "stamp_ns": [stamps[0] - 3, stamps[0] - 2, stamps[-1] + 1],
        "lat_deg": [59.66, 59.7, 59.661], "lon_deg": [10.77, 10.8, 10.771],
        "alt_m": [95.0, 99.0, 95.1],
        "position_covariance": [[0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.04]] * 3,
        "covariance_type": pa.array([2, 2, 2], pa.int8()),
    }))  # fmt: skip
    return root


def _messages(path):
    with path.open("rb") as f:
        r = reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        out = {}
        for _, channel, message, proto in r.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, proto))
    return out


def test_mcap_poses_and_fixes_hold_the_frames_values(posed_ds, tmp_path):
    export_dataset(posed_ds, "mcap", tmp_path / "d.mcap")
    got = _messages(tmp_path / "d.mcap")
    frames = sorted(Dataset(posed_ds).read(FRAMES).to_pylist(), key=lambda f: f["stamp_ns"])
    posed = [f for f in frames if f["x_m"] is not None]
    assert len(got["/base/pose"]) == len(posed) >= 3
    assert all(f["roll_deg"] and f["pitch_deg"] for f in posed[1:])  # every axis non-zero
    for (t, pose), f in zip(got["/base/pose"], posed, strict=True):
        assert t == f["stamp_ns"]
        p = pose.pose.position
        assert (p.x, p.y, p.z) == pytest.approx((f["x_m"], f["y_m"], f["z_m"]), abs=1e-12)
        q = pose.pose.orientation
        rpy = [math.radians(f[k]) for k in ("roll_deg", "pitch_deg", "yaw_deg")]
        want = np.asarray(_quaternion(*rpy))
        have = np.array([q.x, q.y, q.z, q.w])
        assert min(np.abs(have - want).max(), np.abs(have + want).max()) < 1e-12
    fixes = got["/base/fix"]
    assert len(fixes) == len(frames)
    for (_, fix), f in zip(fixes, frames, strict=True):
        assert fix.latitude == f["lat_deg"]
        std = f["horizontal_std_m"]
        if std is None:
            assert list(fix.position_covariance) == [0.0] * 9
            assert fix.position_covariance_type == 0  # unknown
        else:
            var = std**2 / 2  # a horizontal std over two axes
            want = [var, 0, 0, 0, var, 0, 0, 0, 0]
            assert list(fix.position_covariance) == pytest.approx(want, rel=1e-12)
            assert fix.position_covariance_type == 2  # diagonal known
    gnss = got["/gnss/fix"]
    assert [m.latitude for _, m in gnss] == [59.66, 59.661]  # the unused fix left out
    assert [t for t, _ in gnss] == sorted(t for t, _ in gnss)


def test_webdataset_members_carry_their_split_and_dotted_ids_are_keyed_safely(split_ds, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(split_ds, root)
    ds = Dataset(root)
    views = ds.read(VIEWS)
    ids = [f"{v}.v2" for v in views.column("view_id").to_pylist()]
    ds.write(VIEWS, views.set_column(views.schema.get_field_index("view_id"), "view_id",
                                     pa.array(ids)))  # fmt: skip
    r = export_dataset(root, "webdataset", tmp_path / "wds", table="views")
    want = {v["view_id"]: v for v in ds.read(VIEWS).to_pylist() if v["split"] is not None}
    seen = {}
    for split, names in r.files.items():
        for name in names:
            with tarfile.open(tmp_path / "wds" / name) as tar:
                for m in tar.getmembers():
                    key, _, ext = m.name.partition(".")
                    assert "." not in key
                    if ext == "json":
                        meta = json.load(tar.extractfile(m))
                        seen[meta["view_id"]] = (key, split, meta["split"])
    assert set(seen) == set(want)
    for vid, (key, split, meta_split) in seen.items():
        assert key == vid.replace(".", "_")
        assert split == meta_split == want[vid]["split"]
    assert r.samples == {s: sum(v["split"] == s for v in want.values()) for s in r.samples}


def test_shards_hold_as_many_samples_as_fit_their_size():
    from autolabel.export.samples import Sample, shards

    def sample(i, mask):
        return Sample(f"k{i}", "train", bytes(1000), "png", bytes(500) if mask else None, {})

    # 1000 image bytes + 1024 for the tar headers and metadata: two fit in 5000, not three.
    got = [[s.key for s in shard] for shard in shards((sample(i, False) for i in range(5)), 5000)]
    assert got == [["k0", "k1"], ["k2", "k3"], ["k4"]]
    # A mask counts too: 2524 bytes each, one a shard.
    got = [len(shard) for shard in shards((sample(i, True) for i in range(3)), 5000)]
    assert got == [1, 1, 1]
    assert [len(s) for s in shards((sample(0, True),), 10)] == [1]  # one sample at least


def test_hf_names_val_validation_as_the_hub_does(split_ds, tmp_path):
    pytest.importorskip("datasets")
    r = export_dataset(split_ds, "hf", tmp_path / "hf")
    assert set(r.files) == {"train", "val", "test"}
    assert all(n.startswith("data/validation-") for n in r.files["val"])
    assert all(n.startswith("data/train-") for n in r.files["train"])
    card = (tmp_path / "hf" / "README.md").read_text()
    assert "split: validation" in card
