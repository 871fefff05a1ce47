"""Score a dataset made from a synthetic recording against the recording's truth.

Frames are matched to the truth by their header stamp. Masks are scored by the intersection
over union of each class, summed over all frames; poses by the errors of the row-relative
pose columns; views by their angle labels against the angle computed from the true pose, and
(when asked) their masks against masks rendered for the same virtual camera.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.dataset import FRAMES, VIEWS, Dataset, read_png, read_table
from autolabel.errors import EvalError
from autolabel.field.ground import CROP, LANE
from autolabel.synth.record import EDGES
from autolabel.synth.render import Renderer
from autolabel.synth.scene import FieldScene
from autolabel.synth.world import World
from autolabel.transform import BODY_TO_OPTICAL, Rigid, rpy_to_matrix, wrap_angle


@dataclass
class Score:
    """How well a dataset matches the truth; NaN where there was nothing to compare."""

    frames: int = 0
    """Frames with a mask matched to the truth."""
    iou_crop: float = math.nan
    iou_lane: float = math.nan
    fwiou: float = math.nan
    """Crop and lane IoU weighted by their true pixels (as `autolabel evaluate` reports)."""
    lateral_rms_m: float = math.nan
    heading_rms_deg: float = math.nan
    views: int = 0
    row_angle_rms_deg: float = math.nan
    row_angle_max_deg: float = math.nan
    view_iou: float = math.nan
    """Mean over crop and lane of the views' mask IoU (when views were scored)."""
    error_pixels: int = 0
    """Pixels where the masks and the truth disagree about crop or lane."""
    error_near_edge: int = 0
    """Of those, the pixels within `NEAR_EDGE_M` on the ground of a true row edge."""

    @property
    def near_edge_share(self) -> float:
        """Share of the label errors within `NEAR_EDGE_M` of a true row edge (NaN: none)."""
        return self.error_near_edge / self.error_pixels if self.error_pixels else math.nan

    @property
    def mean_iou(self) -> float:
        """Mean of the crop and lane IoU of the frames' masks."""
        return 0.5 * (self.iou_crop + self.iou_lane)


VIEW_MASK_SAMPLE = 30
"""Views whose masks are scored (evenly spread) when the scene is not the ideal one."""
NEAR_EDGE_M = 0.10
"""Label errors this close to a true row edge on the ground count as the outline's."""


class _IoU:
    def __init__(self) -> None:
        self.inter = np.zeros(3, dtype=np.int64)
        self.union = np.zeros(3, dtype=np.int64)
        self.truth = np.zeros(3, dtype=np.int64)

    def add(self, got: NDArray[np.uint8], want: NDArray[np.uint8]) -> None:
        if got.shape != want.shape:
            raise EvalError(f"mask of size {got.shape} does not match the truth {want.shape}")
        for k in (CROP, LANE):
            a, b = got == k, want == k
            self.inter[k] += int(np.count_nonzero(a & b))
            self.union[k] += int(np.count_nonzero(a | b))
            self.truth[k] += int(np.count_nonzero(b))

    def iou(self, k: int) -> float:
        return float(self.inter[k] / self.union[k]) if self.union[k] else math.nan

    def fwiou(self) -> float:
        w = self.truth[[CROP, LANE]]
        ious = np.nan_to_num([self.iou(CROP), self.iou(LANE)])
        return float(np.dot(w, ious) / w.sum()) if w.sum() else math.nan


def _rms(x: NDArray[np.float64]) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def load_scene(truth: Path) -> tuple[FieldScene, dict[str, Any]]:
    """Return the scene of a truth folder and its whole description (`truth.json`)."""
    try:
        info = json.loads((truth / "truth.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise EvalError(f"{truth}: no readable truth.json ({err})") from err
    s = dict(info["scene"])
    s["radius"] = math.inf if s["radius"] is None else s["radius"]
    s["origin"] = tuple(s["origin"])
    s["world"] = World(**s.get("world", {}))
    if "plant_bgr" in s:
        s["plant_bgr"] = tuple(s["plant_bgr"])
    return FieldScene(**s), info


def true_row_angle(scene: FieldScene, pose: dict[str, Any], view: dict[str, Any]) -> float:
    """Return the row angle (rad) a view sees from the true base pose (a truth table row)."""
    R_field_base = rpy_to_matrix(
        *np.radians([pose["roll_deg"], pose["pitch_deg"], pose["yaw_deg"]])
    )
    r_view = rpy_to_matrix(*np.radians([view["roll_deg"], view["pitch_deg"], view["yaw_deg"]]))
    axis = (R_field_base @ r_view @ BODY_TO_OPTICAL.T)[:, 2]
    row_dir = float(scene.direction(pose["along_row_m"]))
    return float(wrap_angle(row_dir - math.atan2(axis[1], axis[0])))


def score(dataset: str | Path, truth: str | Path, *, view_masks: bool = False) -> Score:
    """Score a dataset against the truth folder of the synthetic recording it was made from.

    Args:
        dataset: The dataset folder (after extract, and optionally fieldmap, project, views).
        truth: The `truth/` folder written by `write_synthetic`.
        view_masks: Also render each view's true mask and score the views' masks (slower;
            outside the ideal scene on `VIEW_MASK_SAMPLE` views spread over the drive).

    Raises:
        EvalError: when no frame of the dataset matches the truth.
    """
    ds, truth = Dataset(dataset), Path(truth)
    scene, info = load_scene(truth)
    # Plain records: a few hundred rows, and the library does not depend on pandas.
    poses = {r["stamp_ns"]: r for r in read_table(truth / "poses.parquet").to_pylist()}
    frames = [r for r in ds.read(FRAMES).to_pylist() if r["stamp_ns"] in poses]
    if not frames:
        raise EvalError(f"{ds.root}: no frame matches the truth in {truth} (by header stamp)")
    out = Score()
    ious = _IoU()
    for row in frames:
        if row.get("mask_path") is not None:
            true_path = poses[row["stamp_ns"]]["mask_path"]
            want = read_png(truth / true_path)
            got = read_png(ds.path(row["mask_path"]))
            ious.add(got, want)
            out.frames += 1
            edges = truth / EDGES / Path(true_path).relative_to("masks")
            if edges.is_file():
                rows = (got == CROP) | (got == LANE) | (want == CROP) | (want == LANE)
                wrong = (got != want) & rows
                out.error_pixels += int(np.count_nonzero(wrong))
                near = read_png(edges) <= round(100 * NEAR_EDGE_M)
                out.error_near_edge += int(np.count_nonzero(wrong & near))
    out.iou_crop, out.iou_lane = ious.iou(CROP), ious.iou(LANE)
    out.fwiou = ious.fwiou()
    if "lateral_offset_m" in frames[0]:
        got, want_pose = _pairs(frames, poses, "lateral_offset_m")
        out.lateral_rms_m = _rms(got - want_pose)
        got, want_pose = _pairs(frames, poses, "heading_error_deg")
        out.heading_rms_deg = math.degrees(_rms(wrap_angle(np.radians(got - want_pose))))
    if ds.path(VIEWS).is_file():
        _score_views(ds, scene, info, frames, poses, out, view_masks)
    return out


def _pairs(
    frames: list[dict[str, Any]], poses: dict[int, dict[str, Any]], key: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return a column of the frames and of their true poses (NaN for nulls)."""
    got = [r[key] for r in frames]
    want = [poses[r["stamp_ns"]][key] for r in frames]
    return (
        np.array([np.nan if v is None else v for v in got], dtype=np.float64),
        np.array([np.nan if v is None else v for v in want], dtype=np.float64),
    )


def _score_views(
    ds: Dataset,
    scene: FieldScene,
    info: dict[str, Any],
    frames: list[dict[str, Any]],
    poses: dict[int, dict[str, Any]],
    out: Score,
    view_masks: bool,
) -> None:
    from autolabel.label.views import view_camera  # the views stage is optional here

    stamp_of = {r["frame_id"]: r["stamp_ns"] for r in frames}
    views = [v for v in ds.read(VIEWS).to_pylist() if v["frame_id"] in stamp_of]
    errors = []
    ious = _IoU()
    mount = Rigid.from_xyz_rpy(info["camera_xyz"], [0.0, 0.0, 0.0])
    renderers: dict[tuple[int, int, float], Renderer] = {}
    # A realistic scene's view costs a full ray cast: its masks are scored on a sample.
    every = 1 if scene.world.ideal else max(1, math.ceil(len(views) / VIEW_MASK_SAMPLE))
    for j, v in enumerate(views):
        pose = dict(poses[stamp_of[v["frame_id"]]])
        if v.get("relative_to", "base") != "base":
            continue
        if v.get("row_angle_deg") is not None and math.isfinite(v["row_angle_deg"]):
            want = math.degrees(true_row_angle(scene, pose, v))
            errors.append(float(wrap_angle(math.radians(v["row_angle_deg"] - want))))
        if view_masks and v.get("mask_path") and j % every == 0:
            key = (int(v["width"]), int(v["height"]), math.radians(v["fov_deg"]))
            if key not in renderers:
                renderers[key] = Renderer(scene, view_camera(*key))
            T_field_base = Rigid.from_xyz_rpy(
                [pose["x_m"], pose["y_m"], pose["z_m"]],
                np.radians([pose["roll_deg"], pose["pitch_deg"], pose["yaw_deg"]]),
            )
            r_view = rpy_to_matrix(*np.radians([v["roll_deg"], v["pitch_deg"], v["yaw_deg"]]))
            T = T_field_base @ mount @ Rigid(r_view @ BODY_TO_OPTICAL.T, np.zeros(3))
            want_mask = renderers[key].truth(
                T, T_field_base, info["rows_each_side"], info["extent"]
            )
            ious.add(read_png(ds.path(v["mask_path"])), want_mask)
    out.views = len(errors)
    if errors:
        e = np.degrees(np.asarray(errors))
        out.row_angle_rms_deg = _rms(e)
        out.row_angle_max_deg = float(np.abs(e).max())
    if view_masks and ious.union.any():
        out.view_iou = 0.5 * (ious.iou(CROP) + ious.iou(LANE))
