import os
import stat

import numpy as np
import pyarrow as pa
import pytest

from autolabel.dataset import (
    Dataset,
    FramePoses,
    atomic_path,
    describe_changes,
    float_column,
    read_png,
    remove_temporaries,
    replace_columns,
    write_bytes,
    write_png,
)
from autolabel.errors import DatasetError


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "a.txt"

    def crash():
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")

    with pytest.raises(RuntimeError, match="crash"):
        crash()
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_has_ordinary_mode(tmp_path):
    umask = os.umask(0o022)
    try:
        write_bytes(tmp_path / "x.bin", b"abc")
    finally:
        os.umask(umask)
    assert stat.S_IMODE((tmp_path / "x.bin").stat().st_mode) == 0o644


def test_write_bytes_makes_its_folder_replaces_and_cleans_up(tmp_path):
    target = tmp_path / "a" / "b" / "x.bin"
    write_bytes(target, b"first")  # the folders are made
    write_bytes(target, memoryview(b"second, longer"))
    assert target.read_bytes() == b"second, longer"
    with pytest.raises(TypeError):
        write_bytes(target, [1, 2, 3])  # type: ignore[arg-type]  # fails after the create
    assert target.read_bytes() == b"second, longer"
    assert sorted(p.name for p in target.parent.iterdir()) == ["x.bin"]


def test_write_bytes_names_the_target_when_it_cannot_create(tmp_path):
    (tmp_path / "file").write_bytes(b"")
    with pytest.raises(NotADirectoryError) as err:
        write_bytes(tmp_path / "file" / "x.bin", b"abc")  # a file where a folder should be
    assert err.value.filename == str(tmp_path / "file" / "x.bin")
    assert not list(tmp_path.glob("**/*.tmp"))


def _write_with_atomic_path(target):
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"never")


@pytest.mark.parametrize(
    "write", [_write_with_atomic_path, lambda target: write_bytes(target, b"never")]
)
def test_a_ctrl_c_on_the_temporarys_close_leaves_nothing(tmp_path, monkeypatch, write):
    """The close right after the create is where a Ctrl-C landed in CI: the temporary goes."""
    close = os.close

    def close_then_interrupt(fd):
        close(fd)
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "close", close_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        write(tmp_path / "x.npy")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_png_round_trip_keeps_depth(tmp_path):
    grey16 = np.arange(12, dtype=np.uint16).reshape(3, 4) * 5000
    write_png(tmp_path / "g.png", grey16)
    back = read_png(tmp_path / "g.png")
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, grey16)


def test_manifest_and_stages(tmp_path):
    ds = Dataset(tmp_path / "d")
    with pytest.raises(DatasetError, match="not a dataset"):
        ds.manifest()
    ds.update_manifest(tool="autolabel")
    ds.set_stage("extract", {"complete": True})
    assert ds.stage("extract") == {"complete": True}
    assert ds.manifest()["tool"] == "autolabel"
    assert ds.stage("project") is None


def test_tables_and_replace_columns(tmp_path):
    ds = Dataset(tmp_path)
    t = pa.table({"frame_id": ["a", "b"], "x": [1.0, 2.0]})
    t = replace_columns(t, {"x": [3.0, 4.0], "y": [5, 6]})
    ds.write("frames.parquet", t)
    back = ds.read("frames.parquet")
    assert back.column_names == ["frame_id", "x", "y"]
    assert back["x"].to_pylist() == [3.0, 4.0]
    with pytest.raises(DatasetError, match="not found"):
        ds.read("views.parquet")
    (tmp_path / "bad.parquet").write_bytes(b"nope")
    with pytest.raises(DatasetError, match="not a readable Parquet"):
        ds.read("bad.parquet")


def test_check_params_and_changes(tmp_path):
    ds = Dataset(tmp_path)
    params, redo = ds.check_params("project", {"extent_m": 5.0, "xyz": (1, 2)}, False, DatasetError)
    assert redo
    assert params == {"extent_m": 5.0, "xyz": [1, 2]}  # JSON types, as the manifest holds them
    ds.set_stage("project", {"params": params})
    assert (
        ds.check_params("project", {"extent_m": 5.0, "xyz": (1, 2)}, False, DatasetError)[1]
        is False
    )
    with pytest.raises(
        DatasetError,
        match=r"project stage ran here with other parameters \(extent_m: 5\.0 -> 3\.0\)",
    ):
        ds.check_params("project", {"extent_m": 3.0, "xyz": (1, 2)}, False, DatasetError)
    assert ds.check_params("project", {"extent_m": 3.0, "xyz": (1, 2)}, True, DatasetError)[1]
    assert describe_changes(
        {"a": 1, "b": {"c": [1], "d": 2}}, {"a": 2, "b": {"c": [2], "d": 2}, "e": None}
    ) == [
        "a: 1 -> 2",
        "b.c",
    ]


def test_float_column_and_poses():
    t = pa.table(
        {
            "x_m": [1.0, None],
            "y_m": [2.0, 3.0],
            "yaw_deg": [90.0, 0.0],
            "width": pa.array([4, 5], pa.int32()),
        }
    )
    np.testing.assert_array_equal(float_column(t, "width"), [4.0, 5.0])
    assert np.isnan(float_column(t, "missing")).all()
    poses = FramePoses.of(t)
    assert poses.posed.tolist() == [True, False]
    np.testing.assert_allclose(poses.yaw, [np.pi / 2, 0.0])
    np.testing.assert_array_equal(poses.roll, [0.0, 0.0])


def test_remove_temporaries_sweeps_only_cut_short_writes(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / ".0001.png.x1y2.tmp").write_bytes(b"half")
    (tmp_path / "a" / "0001.png").write_bytes(b"whole")
    (tmp_path / "a" / "notes.tmp").write_bytes(b"not ours")
    assert remove_temporaries(tmp_path) == 1
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["0001.png", "notes.tmp"]
    assert remove_temporaries(tmp_path / "missing") == 0


def test_frame_count_reads_the_footer(tmp_path):
    ds = Dataset(tmp_path)
    assert ds.frame_count() is None
    ds.write("frames.parquet", pa.table({"frame_id": ["a", "b", "c"]}))
    assert ds.frame_count() == 3
    (tmp_path / "frames.parquet").write_bytes(b"broken")
    assert ds.frame_count() is None


def test_reading_a_table_imports_neither_pandas_nor_pyarrow_dataset(tmp_path):
    # pq.read_table imports pyarrow.dataset and pandas (over a second): a resume reads tables.
    import subprocess
    import sys

    from autolabel.dataset.files import read_table, write_table

    table = pa.table({"a": [1.0, float("nan")], "b": ["x", None]})
    write_table(tmp_path / "t.parquet", table)
    assert read_table(tmp_path / "t.parquet").to_pylist()[1]["b"] is None
    code = (
        "import sys; from autolabel.dataset.files import read_table; "
        f"t = read_table({str(tmp_path / 't.parquet')!r}); "
        "print(t.num_rows, 'pandas' in sys.modules, 'pyarrow.dataset' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["2", "False", "False"]
