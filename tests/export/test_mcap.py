"""The MCAP export, read back with the mcap reader and Foxglove's protobuf schemas."""

import json
import shutil

import cv2
import numpy as np
import pyarrow as pa
import pytest
from click.testing import CliRunner
from projection_fixtures import FRAME

from autolabel.cli import main
from autolabel.dataset import FRAMES, GNSS, VIEWS, Dataset, read_png
from autolabel.errors import ExportError
from autolabel.export import export_dataset
from autolabel.label.draw import PALETTE

reader = pytest.importorskip("mcap.reader")
decoder = pytest.importorskip("mcap_protobuf.decoder")


def messages(path):
    with path.open("rb") as f:
        r = reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        out = {}
        for schema, channel, message, proto in r.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, proto))
        return out


@pytest.fixture
def gnss_ds(split_ds, tmp_path):
    """The split dataset with the base's WGS84 position and two GNSS fixes, as extract writes."""
    root = tmp_path / "ds"
    shutil.copytree(split_ds, root)
    ds = Dataset(root)
    table = ds.read(FRAMES)
    x, y = (table.column(c).to_numpy(zero_copy_only=False) for c in ("x_m", "y_m"))
    lla = FRAME.to_wgs84(np.column_stack([x, y, np.zeros(len(x))]))
    lat, lon = (pa.array(v, mask=np.isnan(v)) for v in (lla[:, 0], lla[:, 1]))
    table = table.append_column("lat_deg", lat).append_column("lon_deg", lon)
    ds.write(FRAMES, table.append_column("horizontal_std_m", pa.array([0.02] * len(x))))
    stamps = table.column("stamp_ns").to_pylist()
    ds.write(GNSS, pa.table({
        "kind": ["fix", "fix", "heading"], "used": [True, True, True],
        "stamp_ns": [stamps[0] - 1, stamps[-1] + 1, stamps[0]],
        "lat_deg": [59.66, 59.661, None], "lon_deg": [10.77, 10.771, None],
        "alt_m": [95.0, 95.1, None],
        "position_covariance": [[0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.04]] * 2 + [None],
        "covariance_type": pa.array([2, 2, -1], pa.int8()),
    }))  # fmt: skip
    return root


def test_mcap_holds_frames_masks_poses_fixes_field_and_views(gnss_ds, tmp_path):
    split_ds = gnss_ds
    out = tmp_path / "drive.mcap"
    r = export_dataset(split_ds, "mcap", out)
    got = messages(out)
    ds = Dataset(split_ds)
    frames = sorted(ds.read(FRAMES).to_pylist(), key=lambda f: f["stamp_ns"])
    views = ds.read(VIEWS).to_pylist()
    images = got["/camera/image/compressed"]
    assert [s for s, _, _ in images] == ["foxglove.CompressedImage"] * len(frames)
    for (_, t, msg), f in zip(images, frames, strict=True):
        assert t == f["stamp_ns"]
        assert msg.timestamp.ToNanoseconds() == f["stamp_ns"]
        assert msg.data == (split_ds / f["image_path"]).read_bytes()
        assert msg.format == "png"
    labelled = [f for f in frames if f["mask_path"]]
    masks = got["/camera/mask/compressed"]
    assert len(masks) == len(labelled) == r.samples["masks"]
    for (_, _, msg), f in zip(masks, labelled, strict=True):
        colour = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
        ids = read_png(split_ds / f["mask_path"])
        for label, bgr in PALETTE.items():
            assert (colour[ids == label] == bgr).all()
        assert (colour[ids == 0] == 0).all()
    posed = [f for f in frames if f["x_m"] is not None]
    poses, fixes = got["/base/pose"], got["/base/fix"]
    assert [s for s, _, _ in poses][:1] == ["foxglove.PoseInFrame"]
    assert [s for s, _, _ in fixes][:1] == ["foxglove.LocationFix"]
    for (_, _, pose), (_, _, fix), f in zip(poses, fixes, posed, strict=True):
        assert pose.frame_id == "local"
        assert pose.pose.position.x == pytest.approx(f["x_m"])
        q = pose.pose.orientation
        yaw = np.degrees(np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)))
        assert yaw == pytest.approx(f["yaw_deg"], abs=1e-6)
        assert fix.latitude == pytest.approx(f["lat_deg"])
        assert fix.longitude == pytest.approx(f["lon_deg"])
    ((schema, _, field),) = got["/field"]
    assert schema == "foxglove.GeoJSON"
    kinds = {feat["properties"]["kind"] for feat in json.loads(field.geojson)["features"]}
    assert {"crop", "lane", "centreline"} <= kinds
    view_images = [
        m for t, ms in got.items() if t.startswith("/views/") and "image" in t for m in ms
    ]
    assert len(view_images) == len(views) == r.samples["views"]
    v0 = [v for v in views if v["view_id"].endswith("/0")]
    for (_, _, msg), v in zip(got["/views/0/image/compressed"], v0, strict=True):
        assert msg.format == "jpeg"  # the default: the stored PNG re-encoded
        stored = cv2.imread(str(split_ds / v["image_path"]), cv2.IMREAD_COLOR).astype(float)
        decoded = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
        assert np.abs(decoded - stored).mean() < 4.0
    png = tmp_path / "png.mcap"
    export_dataset(split_ds, "mcap", png, view_format="png")
    for (_, _, msg), v in zip(messages(png)["/views/0/image/compressed"], v0, strict=True):
        assert msg.data == (split_ds / v["image_path"]).read_bytes()
    gnss = got["/gnss/fix"]
    assert [m.latitude for _, _, m in gnss] == [59.66, 59.661]
    assert list(gnss[0][2].position_covariance) == [0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.04]
    times = [t for ms in got.values() for _, t, _ in ms]
    assert min(times) == got["/field"][0][1]


def test_mcap_refuses_an_existing_file(split_ds, tmp_path):
    out = tmp_path / "drive.mcap"
    out.write_bytes(b"x")
    with pytest.raises(ExportError, match="exists already; give --overwrite"):
        export_dataset(split_ds, "mcap", out)
    res = CliRunner().invoke(
        main, ["export", str(split_ds), "--format", "mcap", "-o", str(out), "--overwrite", "-q"]
    )
    assert res.exit_code == 0, res.output
    assert "/camera/image/compressed" in messages(out)
