"""The extract's frame pass places its candidate frames a block at a time, with no change.

`frames.place` puts a block of stamps through one `pose_at` and one `to_wgs84`; every row must
be the one a call with that stamp alone gives, and where the blocks end must not change the
dataset (the choices that depend on the frame kept before cross block borders).
"""

import json

import numpy as np
import pytest
from drive_fixtures import damaged_copy, rig, write_drive
from test_executors_drives import _contents

from autolabel.geo import LocalFrame
from autolabel.stages.extract import frames
from autolabel.stages.extract.stage import ExtractOptions, extract
from autolabel.sync.trajectory import Trajectory

S = 1_000_000_000


@pytest.mark.parametrize(
    "frame", [LocalFrame.enu(52.1, 5.2, 11.0), LocalFrame.projected("EPSG:32631"), None]
)
def test_a_placed_block_is_each_stamp_placed_alone_bit_for_bit(frame):
    rng = np.random.default_rng(3)
    fix_t = 10**18 + np.cumsum(rng.integers(S // 20, S // 5, 80))
    fix_t[40:] += 2 * S  # a fix gap: rows without a pose (NaN) go through to_wgs84 too
    offset = [500_000.0, 5_770_000.0, 0.0] if frame is not None and frame.crs else [0.0] * 3
    traj = Trajectory(
        fix_t, np.cumsum(rng.normal(0, 0.5, (80, 3)), axis=0) + offset, fix_t[::2],
        rng.uniform(-3, 3, 40), rng.uniform(-0.2, 0.2, 40), rng.uniform(-0.2, 0.2, 40),
        lever_arm=(0.3, 0.2, 1.4), max_gap=0.5,
    )  # fmt: skip
    stamps = rng.integers(fix_t[0] - S, fix_t[-1] + S, 300).tolist()
    for trajectory in (traj, None):
        poses, wgs = frames.place(trajectory, frame, stamps)
        assert wgs.shape == (300, 3)
        if trajectory is not None:
            assert 0 < poses.valid.sum() < 300
        for i, t in enumerate(stamps):
            one, one_wgs = frames.place(trajectory, frame, [t])
            assert wgs[i].tobytes() == one_wgs[0].tobytes()
            for name, column in zip(poses._fields, poses, strict=True):
                assert column[i].tobytes() == getattr(one, name)[0].tobytes(), (name, i)
    assert frames.place(traj, frame, [])[1].shape == (0, 3)


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    """A drive with a corrupt image message and a cut-off JPEG (drive_fixtures.damaged_copy)."""
    base = tmp_path_factory.mktemp("blocks")
    bag = write_drive(base / "drive.bag", duration=3.0)
    with damaged_copy(bag, base / "damaged.bag"):
        pass
    return base / "damaged.bag", rig(base)


@pytest.mark.parametrize(
    ("options", "reasons"),
    [
        (ExtractOptions(), {"corrupt_image", "corrupt_message"}),
        (ExtractOptions(every_distance=0.3), {"every_distance", "corrupt_message"}),
        (ExtractOptions(every_time=0.3, start=0.3), {"every_time", "outside_time_window"}),
        (ExtractOptions(every_time=0.25, stride=3), {"corrupt_image", "stride"}),
    ],
)
def test_where_the_blocks_end_does_not_change_the_dataset(
    damaged, options, reasons, tmp_path, monkeypatch
):
    bag, rig_ = damaged
    progress = {}

    def run(name):
        steps = progress[name] = []
        return extract([bag], tmp_path / name, rig_, options, window_s=None, advance=steps.append)

    assert reasons <= set(run("one").dropped)
    monkeypatch.setattr(frames, "BLOCK_FRAMES", 2)
    run("twos")
    monkeypatch.setattr(frames, "BLOCK_FRAMES", 100)
    monkeypatch.setattr(frames, "BLOCK_BYTES", 1500)  # a JPEG or two
    run("bytes")
    assert sum(progress["one"]) == sum(progress["twos"]) == sum(progress["bytes"]) > 15

    def dataset(root):
        manifest = json.loads((root / "dataset.json").read_text())
        manifest["stages"]["extract"].pop("command_line")
        return _contents(root), manifest["recordings"], manifest["stages"]["extract"]["counts"]

    want = dataset(tmp_path / "one")
    assert dataset(tmp_path / "twos") == want
    assert dataset(tmp_path / "bytes") == want
