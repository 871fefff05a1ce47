from pathlib import Path

import pyarrow as pa

from autolabel.dataset import FRAMES, Dataset, read_resolved


def test_paths_resolve_from_any_working_directory(tmp_path, monkeypatch):
    root = tmp_path / "ds"
    (root / "frames").mkdir(parents=True)
    (root / "frames" / "a.png").write_bytes(b"png")
    Dataset(root).write(
        FRAMES,
        pa.table({"frame_id": ["a", "b"], "image_path": ["frames/a.png", "frames/b.png"],
                  "mask_path": pa.array([None, "masks/b.png"], pa.string())}),
    )  # fmt: skip
    monkeypatch.chdir(tmp_path.parent)
    table = read_resolved(Path("/") / root.relative_to("/") / FRAMES)
    image, mask = table.column("image_path").to_pylist(), table.column("mask_path").to_pylist()
    assert Path(image[0]).read_bytes() == b"png"
    assert image[1] == (root / "frames" / "b.png").resolve().as_posix()
    assert mask == [None, (root / "masks" / "b.png").resolve().as_posix()]
    assert table.column("frame_id").to_pylist() == ["a", "b"]
