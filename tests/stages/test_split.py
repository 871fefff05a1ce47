import itertools
import json

import numpy as np
import pyarrow as pa
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import FRAMES, VIEWS, Dataset
from autolabel.errors import SplitError
from autolabel.stages.split import check_fractions, deal, split_dataset


def make(root, recordings=4, per=50, rows=3, spacing=1.0, with_views=True):
    """Frames of `recordings` drives over `rows` rows, one frame per `spacing` m along the row."""
    ds = Dataset(root)
    ds.update_manifest(stages={"project": {"params": {"extent_m": 5.0}, "complete": True}})
    cols = {"frame_id": [], "recording": [], "row": [], "along_row_m": []}
    for r in range(recordings):
        for i in range(per):
            cols["frame_id"].append(f"drive{r}-{i:06d}")
            cols["recording"].append(f"drive{r}")
            cols["row"].append(None if i == 0 else (r + i) % rows)
            cols["along_row_m"].append(None if i == 0 else i * spacing)
    table = pa.table(
        {
            "frame_id": pa.array(cols["frame_id"]),
            "recording": pa.array(cols["recording"]),
            "row": pa.array(cols["row"], pa.int64()),
            "along_row_m": pa.array(cols["along_row_m"], pa.float64()),
        }
    )
    ds.write(FRAMES, table)
    if with_views:
        ids = [f for f in cols["frame_id"] for _ in range(2)]
        ds.write(
            VIEWS,
            pa.table({"view_id": [f"{f}/{k % 2}" for k, f in enumerate(ids)], "frame_id": ids}),
        )
    return root


def frames(root):
    return Dataset(root).read(FRAMES).to_pylist()


def test_by_recording_keeps_recordings_whole_and_views_inherit(tmp_path):
    root = make(tmp_path / "ds")
    r = split_dataset(root, "recording", seed=3)
    by_rec = {}
    for f in frames(root):
        by_rec.setdefault(f["recording"], set()).add(f["split"])
    assert all(len(s) == 1 for s in by_rec.values())
    assert {s for (s,) in by_rec.values()} == {"train", "val", "test"}
    assert sum(r.frames.values()) == 200
    assert r.guard_frames == 0
    assert r.unassigned_frames == 0
    split_of = {f["frame_id"]: f["split"] for f in frames(root)}
    views = Dataset(root).read(VIEWS).to_pylist()
    assert all(v["split"] == split_of[v["frame_id"]] for v in views)
    assert r.views == {s: 2 * n for s, n in r.frames.items()}
    entry = Dataset(root).stage("split")
    assert entry["complete"]
    assert entry["params"]["seed"] == 3
    assert entry["counts"]["frames"] == r.frames


def test_by_row_keeps_rows_apart_over_recordings(tmp_path):
    root = make(tmp_path / "ds")
    r = split_dataset(root, "row", seed=1)
    by_row = {}
    for f in frames(root):
        if f["row"] is None:
            assert f["split"] is None
            continue
        by_row.setdefault(f["row"], set()).add(f["split"])
    assert all(len(s) == 1 for s in by_row.values())
    assert len(by_row) == 3
    assert r.unassigned_frames == 4
    assert r.groups == {"train": 1, "val": 1, "test": 1}


def test_sections_leave_a_guard_gap_of_twice_the_extent(tmp_path):
    root = make(tmp_path / "ds", recordings=2, per=400, rows=3, spacing=0.5)
    r = split_dataset(root, "section", section_length=20.0, seed=0)
    assert r.extra == {"section_length_m": 20.0, "guard_m": 5.0}
    kept = [f for f in frames(root) if f["split"] is not None]
    assert {f["split"] for f in kept} == {"train", "val", "test"}
    assert r.guard_frames > 0
    assert r.guard_frames + r.unassigned_frames + sum(r.frames.values()) == 800
    # A stretch is the same interval of every row (a frame's masks cover the neighbours too).
    of_stretch = {}
    for f in kept:
        of_stretch.setdefault(f["along_row_m"] // 20.0, set()).add(f["split"])
    assert all(len(v) == 1 for v in of_stretch.values())
    # No two kept frames of different splits label the same ground (5 m either way).
    for s in ("train", "val", "test"):
        mine = np.array([f["along_row_m"] for f in kept if f["split"] == s])
        other = np.array([f["along_row_m"] for f in kept if f["split"] != s])
        assert np.abs(mine[:, None] - other[None, :]).min() >= 10.0
    # Frames keep their stretch's split; only frames near a change are dropped.
    dropped = [f for f in frames(root) if f["split"] is None and f["row"] is not None]
    assert all(min(f["along_row_m"] % 20.0, 20.0 - f["along_row_m"] % 20.0) < 5.0 for f in dropped)


def test_deterministic_by_seed_and_refuses_other_parameters(tmp_path):
    a, b = make(tmp_path / "a"), make(tmp_path / "b")
    split_dataset(a, "section", section_length=10.0, seed=5)
    split_dataset(b, "section", section_length=10.0, seed=5)
    assert [f["split"] for f in frames(a)] == [f["split"] for f in frames(b)]
    split_dataset(a, "section", section_length=10.0, seed=5)  # same parameters: fine
    with pytest.raises(SplitError, match=r"other parameters.*seed: 5 -> 6.*--overwrite"):
        split_dataset(a, "section", section_length=10.0, seed=6)
    split_dataset(a, "section", section_length=10.0, seed=6, overwrite=True)
    assert Dataset(a).stage("split")["params"]["seed"] == 6


def test_deal_follows_the_fractions():
    rng = np.random.default_rng(0)
    out = deal([10] * 20, (0.7, 0.15, 0.15), rng)
    assert np.bincount(out, minlength=3).tolist() == [14, 3, 3]
    assert deal([5, 5], (0.7, 0.15, 0.15), np.random.default_rng(0)).tolist().count(0) == 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fractions": (0.5, 0.5)}, "three fractions"),
        ({"fractions": (0.5, 0.4, 0.4)}, "sum to 1.3"),
        ({"by": "field"}, "--by 'field'"),
        ({"by": "row", "section_length": 3.0}, "--section-length is for --by section"),
        ({"by": "section", "section_length": 0.0}, "length > 0"),
    ],
)
def test_bad_options(tmp_path, kwargs, match):
    root = make(tmp_path / "ds", recordings=1, per=3)
    with pytest.raises(SplitError, match=match):
        split_dataset(root, **{"by": "recording", **kwargs})


def test_row_modes_need_a_row_pose(tmp_path):
    root = tmp_path / "ds"
    Dataset(root).update_manifest(stages={})
    Dataset(root).write(FRAMES, pa.table({"frame_id": ["a"], "recording": ["r"]}))
    with pytest.raises(SplitError, match="no row pose"):
        split_dataset(root, "row")


def test_cli_prints_counts(tmp_path):
    root = make(tmp_path / "ds")
    res = CliRunner().invoke(main, ["split", str(root), "--by", "row", "--seed", "2"])
    assert res.exit_code == 0, res.output
    assert "split by row: train" in res.output
    assert "guard frames dropped" in res.output
    res = CliRunner().invoke(main, ["split", str(root), "--by", "row", "--fractions", "1,x"])
    assert res.exit_code == 2
    assert "train,val,test" in res.output
    manifest = json.loads((root / "dataset.json").read_text())
    assert manifest["stages"]["split"]["params"]["by"] == "row"


def test_minus_zero_and_zero_are_one_stretch_and_one_row(tmp_path):
    """As formatted floats "-0" and "0" were two groups: one stretch dealt to two splits."""
    root = tmp_path / "ds"
    ds = Dataset(root)
    ds.update_manifest(stages={"project": {"params": {"extent_m": 1.0}, "complete": True}})
    along = [-0.0, 0.0, 0.5, 1.0, 1.5, 6.0, 6.5, 7.0]
    ds.write(
        FRAMES,
        pa.table(
            {
                "frame_id": [f"d-{i}" for i in range(len(along))],
                "recording": ["d"] * len(along),
                "row": pa.array([-0.0, 0.0, -0.0, 0.0, 0.0, 1.0, 1.0, 1.0], pa.float64()),
                "along_row_m": pa.array(along, pa.float64()),
            }
        ),
    )
    halves = (0.5, 0.5, 0.0)
    r = split_dataset(root, "section", section_length=4.0, guard=0.0, seed=0, fractions=halves)
    assert sum(r.groups.values()) == 2  # [0, 4) and [4, 8)
    first = {f["split"] for f in frames(root) if f["along_row_m"] < 4.0}
    assert len(first) == 1
    r = split_dataset(root, "row", seed=0, overwrite=True, fractions=halves)
    assert sum(r.groups.values()) == 2  # rows 0 and 1
    assert len({f["split"] for f in frames(root) if f["row"] == 0.0}) == 1


@pytest.mark.parametrize("extent", [2.5, 7.5])
def test_the_guard_follows_a_non_default_extent_exactly(tmp_path, extent):
    """Dropped: exactly the frames within `extent` of a change of split (computed here from the
    stretches' splits); kept frames of two splits at least 2 * `extent` apart."""
    root = make(tmp_path / "ds", recordings=2, per=300, rows=3, spacing=0.5)
    ds = Dataset(root)
    ds.set_stage("project", {"params": {"extent_m": extent}, "complete": True})
    r = split_dataset(root, "section", section_length=15.0, seed=2)
    assert r.extra == {"section_length_m": 15.0, "guard_m": extent}
    assert ds.stage_params("split")["extent_m"] == extent
    rows = [f for f in frames(root) if f["row"] is not None]
    stretch = {}
    for f in rows:
        if f["split"] is not None:
            stretch.setdefault(int(f["along_row_m"] // 15.0), set()).add(f["split"])
    assert all(len(v) == 1 for v in stretch.values())
    order = sorted(stretch)
    changes = [
        ((a + 1) * 15.0 + b * 15.0) / 2
        for a, b in itertools.pairwise(order)
        if stretch[a] != stretch[b]
    ]
    assert changes
    near = [f for f in rows if any(abs(f["along_row_m"] - c) < extent for c in changes)]
    assert r.guard_frames == len(near)
    assert all(f["split"] is None for f in near)
    kept = [f for f in rows if f["split"] is not None]
    assert len(kept) + len(near) == len(rows)
    for s in ("train", "val", "test"):
        mine = np.array([f["along_row_m"] for f in kept if f["split"] == s])
        other = np.array([f["along_row_m"] for f in kept if f["split"] != s])
        if mine.size and other.size:
            gap = np.abs(mine[:, None] - other[None, :]).min()
            assert 2 * extent <= gap < 2 * extent + 1.0  # the frames are 0.5 m apart


def test_a_frame_on_a_row_without_a_position_along_it_is_left_out_of_sections(tmp_path):
    root = make(tmp_path / "ds", recordings=1, per=40, rows=2, spacing=1.0)
    ds = Dataset(root)
    table = ds.read(FRAMES)
    along = table.column("along_row_m").to_pylist()
    along[5] = along[17] = None  # on a row (row set), but no along-row position
    ds.write(FRAMES, table.set_column(3, "along_row_m", pa.array(along, pa.float64())))
    r = split_dataset(root, "section", section_length=10.0, guard=0.0)
    rows = frames(root)
    assert rows[5]["split"] is None
    assert rows[17]["split"] is None
    assert r.unassigned_frames == 3  # and frame 0, which has no row pose at all
    r = split_dataset(root, "row", overwrite=True, fractions=(0.5, 0.5, 0.0))  # no along needed
    assert frames(root)[5]["split"] is not None
    assert r.unassigned_frames == 1


def test_fractions_must_sum_to_one_closely():
    with pytest.raises(SplitError, match=r"sum to 1\.005"):
        check_fractions((0.7, 0.15, 0.155))
    assert check_fractions((0.7, 0.15, 0.15)) == (0.7, 0.15, 0.15)
    with pytest.raises(SplitError, match="three fractions >= 0"):
        check_fractions((1.1, -0.1, 0.0))


def test_the_seed_draws_which_groups_go_where():
    sizes = [10] * 20
    deals = {tuple(deal(sizes, (0.7, 0.15, 0.15), np.random.default_rng(s))) for s in range(5)}
    assert len(deals) == 5  # five seeds, five different deals of 20 groups
    for d in deals:
        assert np.bincount(d, minlength=3).tolist() == [14, 3, 3]


def test_a_split_that_would_be_empty_is_refused_with_what_works(tmp_path):
    # one 49 m drive: three recordings' worth of splits cannot come from one recording
    root = make(tmp_path / "one", recordings=1, per=50)
    before = (root / FRAMES).read_bytes()
    with pytest.raises(SplitError, match=r"split by recording: val and test would be empty \(1 "):
        split_dataset(root, "recording")
    # stretches of 25 m with a 5 m guard: two stretches, so one split stays empty
    with pytest.raises(SplitError, match=r"would be empty .*--section-length \S+ works") as err:
        split_dataset(root, "section", section_length=25.0)
    advised = float(str(err.value).split("--section-length ")[1].split()[0])
    assert (root / FRAMES).read_bytes() == before  # nothing written, no stage recorded
    assert Dataset(root).stage("split") is None
    r = split_dataset(root, "section", section_length=advised)
    assert all(n > 0 for n in r.frames.values())
    # a guard as long as the stretches: every frame is a guard frame
    with pytest.raises(SplitError, match=r"every frame would be a guard frame.*--guard \S+"):
        split_dataset(root, "section", section_length=10.0, guard=100.0, overwrite=True)
    res = CliRunner().invoke(main, ["split", str(root), "--by", "recording", "--overwrite"])
    assert res.exit_code == 1
    assert len(res.output.strip().splitlines()) == 1
