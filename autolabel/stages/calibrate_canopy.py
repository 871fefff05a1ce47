"""calibrate's canopy part: the canopy height and crop width in calibration.json, and applying them.

The record holds the mound fit (the plants' physical height and width: `canopy_height_m`,
`crop_width_m`, each with its `_uncertainty_m`, and per row in `canopy_rows`) and the box fit
(`labeller`: the `canopy_height_m` and crop width for which the labeller's box canopy,
`label.canopy`, best matches the image; per row in its `rows`). Each uncertainty combines the
fit's own (`_uncertainty_fit_m`: the frames' spread and a systematic part) with the held camera
height's: its stated standard deviation (`camera_height_sd_m`) times the estimate's change per
metre of it (`_per_camera_height`), in quadrature. `--apply` records the box fit
in dataset.json's `rig.field` (what the project stage reads; the fit itself under
`canopy_calibration`) when it is significant: the canopy height when it exceeds
`SIGNIFICANT_SIGMA` of its uncertainty, the crop width when it differs from the map's by that
much, and a row's own height (`canopy_heights`) when it differs from the drive's by that
many of their combined uncertainties and the rows' systematic spread; the stages that label
with them are then marked stale.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from autolabel.dataset import Dataset
from autolabel.errors import RefineError
from autolabel.refine.canopy_error import CAMERA_HEIGHT_SD, CanopyEstimate
from autolabel.refine.canopy_fit import CanopyFit
from autolabel.refine.canopy_joint import JointFit

SIGNIFICANT_SIGMA = 2.0
"""As the mount's: an estimate counts as a change beyond this many of its sigmas."""
CANOPY_STALE = ("project", "views", "preview")
"""Stages whose labels depend on the canopy height."""
WIDTH_STALE = ("fieldmap", *CANOPY_STALE)
"""And on the crop width: the dataset's field map holds it."""
ROW_SYSTEMATIC_M = 0.03
"""Error (m) of a row's box height against the drive's that no spread over frames shows,
combined in quadrature with both uncertainties: where every row stands as tall, the realistic
and hilly demo scenes (40 and 80 frames, true mount) put one row 4.4 and 4.7 cm off the
drive's height, 2.5 and 2.0 of their combined sigmas (1.3 and 1.2 with this). From two scenes: a
real crop's may be larger."""


def _estimate(e: CanopyEstimate, camera_sd: float) -> dict[str, Any]:
    """Return an estimate's fields: the uncertainties with the camera height's (`camera_sd`)."""
    return {
        "canopy_height_m": round(e.height, 4),
        "canopy_height_uncertainty_m": round(e.height_sigma(camera_sd), 4),
        "crop_width_m": round(e.width, 4),
        "crop_width_uncertainty_m": round(e.width_sigma(camera_sd), 4),
        "canopy_height_uncertainty_fit_m": round(e.height_se, 4),
        "crop_width_uncertainty_fit_m": round(e.width_se, 4),
        "canopy_height_per_camera_height": round(e.height_dz, 3),
        "crop_width_per_camera_height": round(e.width_dz, 3),
        "canopy_height_uncertainty_camera_m": round(abs(e.height_dz) * camera_sd, 4),
        "crop_width_uncertainty_camera_m": round(abs(e.width_dz) * camera_sd, 4),
    }


def significant(est: dict[str, Any], map_width: float) -> list[str]:
    """Return which of canopy height (against 0) and crop width (against the map's) changed."""
    out = []
    if est["canopy_height_m"] > SIGNIFICANT_SIGMA * est["canopy_height_uncertainty_m"]:
        out.append("canopy_height_m")
    if abs(est["crop_width_m"] - map_width) > SIGNIFICANT_SIGMA * est["crop_width_uncertainty_m"]:
        out.append("crop_width_m")
    return out


MOUNTS = ("calibrated", "measured")
"""What the canopy fit holds the mount at."""


def check_canopy_mount(mount: str) -> str:
    """Return a valid `canopy_mount` or raise a one-line error."""
    if mount not in MOUNTS:
        raise RefineError(f"unknown canopy mount {mount!r}: give 'calibrated' or 'measured'")
    return mount


def check_camera_height_sd(sd: float) -> float:
    """Return a valid standard deviation of the camera height (m) or raise a one-line error."""
    if not (math.isfinite(sd) and 0.0 <= sd <= 1.0):
        raise RefineError(f"camera height std {sd!r} m: give 0-1 m (a tape measure: about 0.01)")
    return sd


def canopy_record(
    fits: dict[str, CanopyFit],
    map_width: float,
    mount: str = "calibrated",
    camera_sd: float = CAMERA_HEIGHT_SD,
) -> dict[str, Any]:
    """Return calibration.json's canopy fields of the mound and box fits.

    `camera_sd`: the standard deviation of the held camera height above the rows' ground, m.
    """
    mound, box = fits["mound"], fits["box"]
    labeller = {
        "shape": "box",
        **_estimate(box.drive, camera_sd),
        "score_after": round(box.score_after, 5),
    }
    labeller["significant"] = significant(labeller, map_width)
    labeller["rows"] = _rows(box, camera_sd)
    record: dict[str, Any] = {
        "canopy_shape": mound.shape,
        **_estimate(mound.drive, camera_sd),
        "camera_height_sd_m": camera_sd,
        "crop_width_map_m": round(map_width, 4),
        "canopy_rows": _columns(mound, camera_sd),
        "canopy_score_flat": round(mound.score_flat, 5),
        "canopy_score_after": round(mound.score_after, 5),
        "canopy_frames": mound.drive.frames,
        "canopy_mount": mount,
        "labeller": labeller,
    }
    record["canopy_significant"] = significant(record, map_width)
    return record


def _columns(fit: CanopyFit, camera_sd: float) -> dict[str, Any]:
    """Return a fit's per-row estimates as columns: row, each `_estimate` field, frames."""
    rows = sorted(fit.rows)
    per_row = [_estimate(fit.rows[r], camera_sd) for r in rows]
    return {
        "row": rows,
        **{k: [e[k] for e in per_row] for k in _estimate(fit.drive, camera_sd)},
        "frames": [fit.rows[r].frames for r in rows],
    }


def _rows(fit: CanopyFit, camera_sd: float) -> dict[str, Any]:
    """Return a fit's per-row estimates as columns, and the rows whose height is their own.

    A row's height is its own when it differs from the drive's by more than
    `SIGNIFICANT_SIGMA` of the two fits' uncertainties, the camera height's error on their
    difference (both move with it) and `ROW_SYSTEMATIC_M` combined (`own_height`).
    """
    d = fit.drive

    def sigma(e: CanopyEstimate) -> float:
        camera = (e.height_dz - d.height_dz) * camera_sd
        return math.hypot(e.height_se, d.height_se, camera, ROW_SYSTEMATIC_M)

    own = [
        r
        for r in sorted(fit.rows)
        if abs(fit.rows[r].height - d.height) > SIGNIFICANT_SIGMA * sigma(fit.rows[r])
    ]
    return {**_columns(fit, camera_sd), "own_height": own}


def _own_heights(fit: dict[str, Any] | None) -> list[tuple[int, float, float]]:
    """Return (row, box height, its uncertainty) of a record's rows of their own height."""
    rows = (fit or {}).get("rows") or {}
    columns = zip(
        rows.get("row", []),
        rows.get("canopy_height_m", []),
        rows.get("canopy_height_uncertainty_m", []),
        strict=True,
    )
    return [c for c in columns if c[0] in rows.get("own_height", [])]


def joint_record(joint: JointFit, named: Callable[[tuple[float, ...]], Any]) -> dict[str, Any]:
    """Return calibration.json's record of the mount fitted with the canopy.

    `delta_flat`: the flat-strip search's correction the loop started from; `canopy_rounds`:
    each round's mount and the canopy (mound, drive) fitted at it. `named`: a correction as
    calibration.json writes it.
    """
    return {
        "delta_flat": named(joint.flat.delta),
        "canopy_rounds": [
            {
                "delta": named(r.delta),
                "canopy_height_m": round(r.height, 4),
                "crop_width_m": round(r.width, 4),
                "row_crop_width_m": {str(k): round(w, 4) for k, w in sorted(r.row_widths.items())},
            }
            for r in joint.rounds
        ],
        "canopy_converged": joint.converged,
        "canopy_mount_height": "fitted" if joint.height else "measured",
    }


def apply_canopy(ds: Dataset, record: dict[str, Any]) -> list[str]:
    """Record the box fit's significant canopy height and crop width in `rig.field`.

    Returns what was recorded; the stages that label with it are marked stale.
    """
    fit = record.get("labeller")
    own = {str(r): h for r, h, _ in _own_heights(fit)}
    if not fit or not (fit["significant"] or own):
        return []
    manifest = ds.manifest()
    rig = dict(manifest.get("rig") or {})
    field = dict(rig.get("field") or {})
    stale: tuple[str, ...] = ()
    if "canopy_height_m" in fit["significant"]:
        field["canopy_height_m"] = fit["canopy_height_m"]
        stale = CANOPY_STALE
    if own:
        field["canopy_heights"] = own
        stale = CANOPY_STALE
    if "crop_width_m" in fit["significant"]:
        field["crop_width_m"] = fit["crop_width_m"]
        stale = WIDTH_STALE
    rig["field"] = field  # only keys the rig's [field] knows: the dataset's rig copy stays valid
    applied = {k: fit[k] for k in fit if k != "significant"}
    stages = dict(manifest.get("stages") or {})
    for name in stale:
        if name in stages:
            why = "canopy calibrated" if name != "fieldmap" else "crop width calibrated"
            stages[name] = {**stages[name], "complete": False, "stale": why}
    ds.update_manifest(rig=rig, stages=stages, canopy_calibration=applied)
    return list(fit["significant"]) + (["canopy_heights"] if own else [])


def canopy_summary(record: dict[str, Any]) -> list[str]:
    """Return the lines `calibrate` prints about the canopy fit."""
    box, r = record["labeller"], record
    lines = [
        f"calibrate: canopy ({r['canopy_shape']}, {r['canopy_frames']} frames) "
        f"{r['canopy_height_m'] * 100:.1f} (+-{r['canopy_height_uncertainty_m'] * 100:.1f})"
        f" cm high, crop {record['crop_width_m'] * 100:.1f} "
        f"(+-{record['crop_width_uncertainty_m'] * 100:.1f}) cm wide (map "
        f"{record['crop_width_map_m'] * 100:.1f} cm); agreement {record['canopy_score_flat']:.4f}"
        f" -> {record['canopy_score_after']:.4f}; as the labeller's box: "
        f"{box['canopy_height_m'] * 100:.1f} (+-{box['canopy_height_uncertainty_m'] * 100:.1f}) cm,"
        f" {box['crop_width_m'] * 100:.1f} (+-{box['crop_width_uncertainty_m'] * 100:.1f}) cm"
    ]
    if "camera_height_sd_m" in r:
        lines.append(
            f"calibrate: the camera height, held, known to +-{r['camera_height_sd_m'] * 100:.1f}"
            f" cm: the canopy height moves {r['canopy_height_per_camera_height']:+.2f} and the "
            f"width {r['crop_width_per_camera_height']:+.2f} cm per cm of it (in the +- above)"
        )
    own = [f"{r} = {h * 100:.1f} (+-{se * 100:.1f})" for r, h, se in _own_heights(box)]
    if own:
        lines.append(f"calibrate: rows of their own box height (cm): {', '.join(own)}")
    if not box["significant"] and not own:
        lines.append(
            "calibrate: no significant canopy or crop-width change: keep the flat strips "
            f"(both within {SIGNIFICANT_SIGMA:g} sigma of 0 and of the map's width)"
        )
    return lines
