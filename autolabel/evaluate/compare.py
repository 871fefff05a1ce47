"""What is compared with what, frame by frame: the frames, their matched files, one frame's work.

Which masks are scored against which (Paper III's tables):

- hand labels only: the dataset's own masks (project stage) against them (Table I);
- predictions: the predictions against the hand labels when given, else against the dataset's
  masks (Table II); with hand labels the dataset's masks are scored against them too (Table I);
  and the row pose read from every prediction is compared with the frame's GNSS pose (Table III).

Frames are matched by their image's file stem or their frame_id; unmatched files and frames
without labels are counted and listed, never guessed. `Comparison.frame(i)` is a pure
function of the files (it reads, scores and fits one frame), so frames run in threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.dataset import FRAMES, Dataset, float_column
from autolabel.errors import EvaluateError
from autolabel.evaluate.decode import read_image
from autolabel.evaluate.formats.png import PngLabels, read_index_mask
from autolabel.evaluate.geometry import DatasetGeometry
from autolabel.evaluate.labels import LabelSet, Mask, check_shape
from autolabel.evaluate.pose import PoseFitter
from autolabel.evaluate.report import FrameRow
from autolabel.evaluate.tally import FrameScore
from autolabel.stages.runtime import Pose

AUTO, HAND, PREDICTIONS = "auto labels", "hand labels", "predictions"


@dataclass
class Frames:
    """The frames table, as plain columns, and the keys frames are matched by."""

    ids: list[str]
    recordings: list[str]
    images: list[str]
    masks: list[str | None]
    shapes: list[tuple[int, int]]
    key_to_row: dict[str, int] = field(default_factory=dict)

    @classmethod
    def of(cls, ds: Dataset) -> Frames:
        """Read the columns of frames.parquet that evaluation needs."""
        table = ds.read(FRAMES)
        col = table.column_names
        ids = table.column("frame_id").to_pylist()
        images = table.column("image_path").to_pylist()
        w, h = float_column(table, "width"), float_column(table, "height")
        out = cls(
            ids,
            table.column("recording").to_pylist(),
            images,
            table.column("mask_path").to_pylist() if "mask_path" in col else [None] * len(ids),
            [(int(a), int(b)) for a, b in zip(h, w, strict=True)],
        )
        for i, (fid, image) in enumerate(zip(ids, images, strict=True)):
            out.key_to_row.setdefault(Path(image).stem, i)
            out.key_to_row.setdefault(str(fid).replace("/", "_"), i)
        return out

    def match(self, keys: list[str]) -> tuple[dict[int, str], list[str]]:
        """Return frame row -> key of the keys that name a frame, and those that do not."""
        rows: dict[int, str] = {}
        unmatched = []
        for k in keys:
            if k in self.key_to_row:
                rows[self.key_to_row[k]] = k
            else:
                unmatched.append(k)
        return rows, unmatched

    def entry(
        self, path: Path, kind: str, n: int, rows: dict[int, str], unmatched: list[str]
    ) -> dict[str, Any]:
        """Return the report's entry of a label or prediction source."""
        missing = [self.ids[i] for i in range(len(self.ids)) if i not in rows]
        return {
            "path": str(path),
            "format": kind,
            "files": n,
            "matched": len(rows),
            "unmatched": sorted(unmatched),
            "frames_without": len(missing),
            "frames_without_ids": missing,
        }


@dataclass(frozen=True, slots=True)
class FrameResult:
    """One frame's outcome: its table row and Table I's score (small: it crosses processes)."""

    row: FrameRow
    table_one: FrameScore | None
    no_auto: bool
    """The frame needed a project-stage mask and has none."""


@dataclass
class Comparison:
    """The sources of one evaluation, matched to the frames."""

    ds: Dataset
    frames: Frames
    hand: LabelSet | None
    hand_rows: dict[int, str]
    pred: PngLabels | None
    pred_rows: dict[int, str]
    band_px: float | None
    geometry: DatasetGeometry | None = None
    fitter: PoseFitter | None = None
    poses: list[Pose] | None = None

    @property
    def kind(self) -> tuple[str | None, str | None]:
        """Return (scored, reference): what is scored against what (None, None: views only)."""
        if self.pred is not None:
            return PREDICTIONS, HAND if self.hand is not None else AUTO
        return (AUTO, HAND) if self.hand is not None else (None, None)

    @property
    def candidates(self) -> list[int]:
        """Return the frames with hand labels or predictions, in table order."""
        return sorted(set(self.hand_rows) | set(self.pred_rows))

    def fit_poses(self, geometry: DatasetGeometry) -> None:
        """Fit the row pose of every prediction with the project stage's geometry.

        The fitter (the sampled rays) is made where the first frame is fitted: in each
        worker process, rather than shipped to it.
        """
        self.geometry, self.fitter = geometry, None
        self.poses = geometry.poses(self.ds.read(FRAMES))

    def _auto(self, i: int) -> Mask | None:
        rel = self.frames.masks[i]
        if rel is None or not self.ds.path(rel).is_file():
            return None
        path = self.ds.path(rel)
        image = read_image(path)
        if image is None:
            raise EvaluateError(f"{path}: cannot decode the mask; re-run 'autolabel project'")
        mask = np.asarray(image, dtype=np.uint8)
        if mask.size and int(mask.max()) > 2:
            raise EvaluateError(
                f"{path}: label id {int(mask.max())} in a project mask (0, 1, 2 expected); "
                "re-run 'autolabel project --overwrite'"
            )
        check_shape(mask.shape, self.frames.shapes[i], str(path))
        return mask

    def _predicted(self, i: int) -> Mask | None:
        if self.pred is None or i not in self.pred_rows:
            return None
        path = self.pred.files[self.pred_rows[i]]
        mask = read_index_mask(path, allowed=(0, 1, 2))
        check_shape(mask.shape, self.frames.shapes[i], str(path))
        return mask

    def _masks(self, i: int, row: FrameRow) -> tuple[Mask | None, Mask | None, Mask | None, bool]:
        """Return frame `i`'s reference and scored masks, naming them in `row`.

        Also the project stage's mask when Table I needs it (hand labels and predictions both
        given; else None), and whether the frame needed a project-stage mask and has none.
        """
        f = self.frames
        hand = None
        if self.hand is not None and i in self.hand_rows:
            hand = self.hand.read(self.hand_rows[i], f.shapes[i])
            row.reference = self.hand.source(self.hand_rows[i])
        pred = self._predicted(i)
        if pred is not None and self.pred is not None:
            row.scored = str(self.pred.files[self.pred_rows[i]])
        both = self.pred is not None and self.hand is not None
        need_auto = (hand is not None and (self.pred is None or both)) or (
            self.hand is None and pred is not None
        )
        auto = self._auto(i) if need_auto else None
        if self.pred is None:
            ref, got, row.scored = hand, auto, f.masks[i]
        elif self.hand is None:
            ref, got, row.reference = auto, pred, f.masks[i]
        else:
            ref, got = hand, pred
        return ref, got, auto if both else None, need_auto and auto is None

    def masks(self, i: int) -> tuple[Mask, Mask] | None:
        """Return frame `i`'s (reference, scored) masks, or None where one is missing."""
        f = self.frames
        ref, got, _, _ = self._masks(i, FrameRow(f.ids[i], f.recordings[i], f.images[i]))
        return None if ref is None or got is None else (ref, got)

    def frame(self, i: int) -> FrameResult:
        """Read, score and fit frame `i` (a row of frames.parquet)."""
        f = self.frames
        row = FrameRow(f.ids[i], f.recordings[i], f.images[i])
        ref, got, auto, no_auto = self._masks(i, row)
        table_one = None
        if auto is not None and ref is not None:
            table_one = FrameScore.of(ref, auto)  # hand labels against the auto labels
        if ref is not None and got is not None:
            row.score = FrameScore.of(ref, got, self.band_px)
        pred = got if self.pred is not None else None
        if pred is not None and self.geometry is not None and self.poses is not None:
            p = self.poses[i]
            if all(math.isfinite(v) for v in p[:5]):
                if self.fitter is None:
                    self.fitter = self.geometry.fitter()
                row.pose = self.geometry.fit(self.fitter, pred, p)
        return FrameResult(row, table_one, no_auto)
