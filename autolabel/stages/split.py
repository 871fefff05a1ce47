"""The split stage: train/val/test without leakage, by recording, by row or by stretch of row.

Frames are grouped (a recording; a field row, over every recording that drove it; or a
`section_length` stretch along `along_row_m`) and whole groups are dealt to the splits, so that
frames of one group never land in two splits. A stretch is the same interval of every row: a
frame's masks also label the neighbouring rows, so the stretch beside it must share its split
(the rows' `along_row_m` are taken to start abeam, as for rows offset from one surveyed
centreline). Between stretches that went to different splits, frames within the labelled
extent of the boundary are dropped (split null): a frame labels ground up to `extent` ahead of
its base, in either direction of travel, so the kept frames of two splits are at least twice
that apart along the rows and never label the same ground (Paper V's separate stretches).

The draw is a numpy Generator seeded by `seed`; the same dataset and parameters give the same
split. Views inherit the split of their frame.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from autolabel.dataset import FRAMES, VIEWS, Dataset, float_column, replace_columns
from autolabel.dataset.freshness import labelled_extent
from autolabel.errors import SplitError

STAGE = "split"
SPLITS = ("train", "val", "test")
MODES = ("recording", "row", "section")
DEFAULT_FRACTIONS = (0.7, 0.15, 0.15)
DEFAULT_SECTION = 25.0
"""Stretch length (m) of `--by section` when none is given."""


@dataclass(frozen=True)
class SplitResult:
    """What a run of the split stage did."""

    by: str
    frames: dict[str, int]
    """Frames per split."""
    views: dict[str, int]
    """Views per split (empty without views.parquet)."""
    groups: dict[str, int]
    """Groups (recordings, rows or stretches) per split."""
    guard_frames: int
    """Frames dropped near a boundary between stretches of different splits."""
    unassigned_frames: int
    """Frames without a row pose (`row` and `section` need one); split null."""
    extra: dict[str, float] = field(default_factory=dict)
    """`section_length_m` and `guard_m` for `section`."""


def deal(
    sizes: Sequence[int], fractions: Sequence[float], rng: np.random.Generator
) -> NDArray[np.int64]:
    """Deal groups of the given sizes to splits so that frame counts follow `fractions`.

    The groups are shuffled by `rng`; each split with a positive fraction first gets one group
    (while there are groups), then each group goes to the split furthest below its share.

    Returns:
        (G,) the split index of each group.
    """
    order = rng.permutation(len(sizes))
    target = np.asarray(fractions, dtype=np.float64) * float(sum(sizes))
    have = np.zeros(len(fractions))
    out = np.zeros(len(sizes), dtype=np.int64)
    wanted = [k for k in np.argsort(-np.asarray(fractions), kind="stable") if fractions[k] > 0]
    for n, g in enumerate(order):
        k = int(wanted[n]) if n < len(wanted) else int(np.argmax(target - have))
        out[g] = k
        have[k] += sizes[g]
    return out


def check_fractions(fractions: Sequence[float]) -> tuple[float, float, float]:
    """Return train, val, test fractions that sum to 1, or raise SplitError."""
    if len(fractions) != 3 or any(not math.isfinite(f) or f < 0 for f in fractions):
        raise SplitError(
            f"--fractions {','.join(map(str, fractions))}: give three fractions >= 0 "
            "for train, val and test, e.g. 0.7,0.15,0.15"
        )
    total = sum(fractions)
    if not abs(total - 1.0) < 1e-6:
        raise SplitError(f"--fractions sum to {total:g}: make train, val and test sum to 1")
    return (float(fractions[0]), float(fractions[1]), float(fractions[2]))


def split_dataset(
    dataset: str | Path,
    by: str = "recording",
    *,
    section_length: float | None = None,
    fractions: Sequence[float] = DEFAULT_FRACTIONS,
    seed: int = 0,
    guard: float | None = None,
    overwrite: bool = False,
) -> SplitResult:
    """Add a `split` column (train/val/test, null if dropped) to frames.parquet and views.parquet.

    Args:
        dataset: The dataset folder.
        by: `recording`, `row` (a field row over every recording) or `section`.
        section_length: Stretch length along the row, m (`section`; default 25).
        fractions: Train, val and test shares of the frames (summing to 1).
        seed: Seed of the draw (recorded).
        guard: Frames within this distance (m) of a boundary between stretches of different
            splits are dropped (`section`); default the labelled extent the masks were made
            with (the longest `extent_m` of project and views, else the rig's, else 5 m).
        overwrite: Split again with other parameters than the last run.

    Returns:
        The counts, also recorded in dataset.json.
    """
    if by not in MODES:
        raise SplitError(f"--by {by!r}: give one of {', '.join(MODES)}")
    shares = check_fractions(fractions)
    ds = Dataset(dataset)
    ds.manifest()
    params: dict[str, Any] = {"by": by, "fractions": list(shares), "seed": int(seed)}
    if by == "section":
        length = DEFAULT_SECTION if section_length is None else float(section_length)
        extent = labelled_extent(ds)
        margin = float(extent if guard is None else guard)
        if not length > 0 or not margin >= 0:
            raise SplitError(
                f"--section-length {length:g} m, guard {margin:g} m: give a length > 0 m"
            )
        # The extent guarded is recorded: masks made later with a longer one make the split
        # refuse here (other parameters) and in export (require_split_guard).
        params |= {"section_length_m": length, "guard_m": margin, "extent_m": extent}
    elif section_length is not None:
        raise SplitError(f"--section-length is for --by section, not --by {by}")
    params, _ = ds.check_params(STAGE, params, overwrite, SplitError)
    frames = ds.read(FRAMES)
    split, guard_mask, dealt, usable = _assign(frames, params, shares)
    _refuse_empty(frames, params, shares, split)
    ds.set_stage(STAGE, {"params": params, "complete": False})
    names = pa.array([SPLITS[k] if k >= 0 else None for k in split.tolist()], pa.string())
    ds.write(FRAMES, replace_columns(frames, {"split": names}))
    view_counts: dict[str, int] = {}
    if ds.path(VIEWS).is_file():
        views = ds.read(VIEWS)
        by_frame = dict(zip(frames.column("frame_id").to_pylist(), names.to_pylist(), strict=True))
        inherited = [by_frame.get(f) for f in views.column("frame_id").to_pylist()]
        ds.write(VIEWS, replace_columns(views, {"split": pa.array(inherited, pa.string())}))
        view_counts = {s: inherited.count(s) for s in SPLITS}
    result = SplitResult(
        by=by,
        frames={s: int((split == k).sum()) for k, s in enumerate(SPLITS)},
        views=view_counts,
        groups={s: int((dealt == k).sum()) for k, s in enumerate(SPLITS)},
        guard_frames=int(guard_mask.sum()),
        unassigned_frames=int((~usable).sum()),
        extra={k: params[k] for k in ("section_length_m", "guard_m") if k in params},
    )
    ds.set_stage(STAGE, {"params": params, "complete": True, "counts": asdict(result)})
    return result


def _assign(
    frames: pa.Table, params: dict[str, Any], shares: Sequence[float]
) -> tuple[NDArray[np.int64], NDArray[np.bool_], NDArray[np.int64], NDArray[np.bool_]]:
    """Return one run's split of the frames.

    That is each frame's split index (-1: none), the guard frames, each group's split and which
    frames could be grouped.
    """
    by = params["by"]
    keys, usable = _groups(frames, by, params.get("section_length_m"))
    unique, inverse = np.unique(keys[usable], return_inverse=True)
    sizes = np.bincount(inverse, minlength=len(unique))
    dealt = deal(sizes.tolist(), shares, np.random.default_rng(params["seed"]))
    split = np.full(frames.num_rows, -1, dtype=np.int64)
    split[usable] = dealt[inverse]
    guard_mask = np.zeros(frames.num_rows, dtype=bool)
    if by == "section":
        guard_mask = _guard_frames(frames, split, params["section_length_m"], params["guard_m"])
        split[guard_mask] = -1
    return split, guard_mask, dealt, usable


def _refuse_empty(
    frames: pa.Table, params: dict[str, Any], shares: Sequence[float], split: NDArray[np.int64]
) -> None:
    """Raise one line when a split with a share would get no frame, naming what would work."""
    empty = [SPLITS[k] for k in range(3) if shares[k] > 0 and not (split == k).any()]
    if not empty:
        return
    what = f"{' and '.join(empty)} would be empty"
    if (split < 0).all() and params["by"] == "section":
        what = "every frame would be a guard frame"
    if params["by"] != "section":
        groups = len(set(_groups(frames, params["by"], None)[0].tolist()))
        raise SplitError(
            f"split by {params['by']}: {what} ({groups} {params['by']}s for "
            f"{sum(f > 0 for f in shares)} splits); give --fractions with a 0 share for "
            f"{', '.join(empty)}, or --by section"
        )
    along = float_column(frames, "along_row_m")
    span = float(np.nanmax(along) - np.nanmin(along)) if np.isfinite(along).any() else 0.0
    length, margin = params["section_length_m"], params["guard_m"]
    advice = []
    for n in range(3, 41):  # the longest stretch that works with this guard
        trial = {**params, "section_length_m": round(span / n, 1)}
        if trial["section_length_m"] > 0 and _fills(frames, trial, shares):
            advice.append(f"--section-length {trial['section_length_m']:g} works with this guard")
            break
    for g in np.linspace(margin, 0, 11)[1:]:  # the largest guard that works with this length
        if _fills(frames, {**params, "guard_m": float(g)}, shares):
            advice.append(f"--guard {g:.2g} with this length")
            break
    raise SplitError(
        f"split by section: {what} (rows {span:.0f} m long, stretches of {length:g} m, "
        f"guard {margin:g} m); "
        + (
            " or ".join(advice)
            if advice
            else "the drive is too short for three splits: "
            "give --fractions with a 0 share, or --by recording"
        )
    )


def _fills(frames: pa.Table, params: dict[str, Any], shares: Sequence[float]) -> bool:
    """Whether every split with a share gets a frame with these parameters."""
    split = _assign(frames, params, shares)[0]
    return all((split == k).any() for k in range(3) if shares[k] > 0)


def _groups(
    frames: pa.Table, by: str, length: float | None
) -> tuple[NDArray[np.str_] | NDArray[np.int64], NDArray[np.bool_]]:
    """Return each frame's group key and whether it can be grouped at all.

    Rows and stretches are keyed by integers: as formatted floats, -0 and 0 were two groups
    (one stretch in two splits, and no guard between them).
    """
    n = frames.num_rows
    if by == "recording":
        keys = np.asarray(frames.column("recording").to_pylist(), dtype=str)
        return keys, np.ones(n, dtype=bool)
    if "row" not in frames.column_names or "along_row_m" not in frames.column_names:
        raise SplitError(
            f"frames.parquet has no row pose (row, along_row_m): --by {by} needs one; "
            "run 'autolabel fieldmap --dataset' or 'autolabel project' first, or use "
            "--by recording"
        )
    row = float_column(frames, "row")
    along = float_column(frames, "along_row_m")
    usable = np.isfinite(row) & (np.isfinite(along) | (by == "row"))
    if by == "row":
        return np.rint(np.nan_to_num(row)).astype(np.int64), usable
    assert length is not None
    return _sections(along, length), usable


def _sections(along: NDArray[np.float64], length: float) -> NDArray[np.int64]:
    """Return the index of each frame's stretch along the rows (0 where `along` is NaN)."""
    return np.floor(np.nan_to_num(along) / length).astype(np.int64)


def _guard_frames(
    frames: pa.Table, split: NDArray[np.int64], length: float, guard: float
) -> NDArray[np.bool_]:
    """Return the frames within `guard` of a change of split along the rows.

    The stretches that hold frames are taken in order; where two consecutive ones went to
    different splits the change sits between them (midway across empty stretches), and every
    frame within `guard` of it is dropped. Any two kept frames of different splits then have
    a change between them and are at least 2 * `guard` apart, so ground labelled up to `guard`
    ahead or behind is never labelled in both.
    """
    along = float_column(frames, "along_row_m")
    section = _sections(along, length)
    here = split >= 0
    out = np.zeros(len(split), dtype=bool)
    present = np.unique(section[here])
    split_of = {s: int(split[here & (section == s)][0]) for s in present}
    for a, b in itertools.pairwise(present):
        if split_of[a] != split_of[b]:
            change = ((a + 1) * length + b * length) / 2
            out |= here & (np.abs(along - change) < guard)
    return out
