"""The mount and the canopy fitted together: the mount search labels with the canopy fitted.

The mount search (`refine.calibrate`) zeroes the rows' balances of crop evidence about their
centrelines on the ground. A standing canopy unbalances them by itself, and worse, a standing
side row fills its flat strip from its near foot to beyond its far edge, so a strip's balance
goes blind to it: over flat strips the search reads the canopy as a camera some centimetres
lower, and the canopy fit held there finds a lower canopy. So the two alternate: the mount
search over flat strips (round 0), then rounds of the canopy fit (a mound, `refine.canopy_fit`:
the drive's H and W, then each field row's W, climbed from the previous round's) at the current
mount and the mount search again from there, its balances grouped over the rows' whole periods
and now the image's less those the fitted canopy itself shows at each candidate mount
(`canopy_model`, at the image's own evidence levels). The loop stops when a round moves the
mount less than `TOLERANCE` (or after `MAX_ROUNDS`); the final fits (mound with its rows, and
the box) are made at the last mount.

The camera's height is held by default: with each row's width free, the outlines give one
relation between the camera's height and the canopy's, and the rounds with the height free
drift down with every round on the realistic demo (docs/refine.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import CROP
from autolabel.field.terrain import ground_t
from autolabel.refine.agreement import SampleGrid
from autolabel.refine.balance import MAX_ROW
from autolabel.refine.calibrate import (
    Calibration,
    CalibrationFrame,
    CanopyModel,
    calibrate_mount,
    corrected_mount,
)
from autolabel.refine.canopy_fit import CanopyFit, fit_canopy
from autolabel.refine.canopy_model import RowRays
from autolabel.refine.canopy_rows import (
    RowFrame,
    canopy_frames,
    drive_canopy,
    drive_rows,
    row_terrain,
)
from autolabel.refine.cues import Cue
from autolabel.transform import Rigid

MAX_ROUNDS = 3
"""Most rounds of canopy fit and canopy-aware mount search after the flat-strip search."""
TOLERANCE = (math.radians(0.05), math.radians(0.05), math.radians(0.05), 0.002, 0.005)
"""A round that moves every mount parameter (`refine.calibrate.PARAMS`) less ends the loop."""


@dataclass(frozen=True, slots=True)
class JointRound:
    """One round: the mount the canopy was fitted at, and the canopy fitted there."""

    delta: tuple[float, ...]
    height: float
    width: float
    row_widths: dict[int, float]
    """Each field row's width, its height held at the drive's (the mount's balances need the
    side rows' own: a side row's near foot is where its strip starts)."""


@dataclass(frozen=True, slots=True)
class JointFit:
    """The mount labelled with the canopy, the canopy fits at it, and the rounds."""

    calibration: Calibration
    flat: Calibration
    """The mount search over flat strips, where the loop started."""
    fits: dict[str, CanopyFit]
    rounds: tuple[JointRound, ...]
    converged: bool
    height: bool = False
    """Whether the camera's height was fitted (else held at the measured one)."""


def canopy_model(
    fmap: FieldMap,
    frames: Sequence[CalibrationFrame],
    rows: Sequence[RowFrame],
    height: float,
    width: float,
    extent: float,
    row_widths: dict[int, float] | None = None,
    shape: str = "mound",
) -> CanopyModel:
    """Return a frame's balance codes and crop rays under candidate mounts, for a canopy (H, W).

    `row_widths`: widths of field rows (by id) that differ from `width`. A ray's code is the
    row period its ground point lies in (|y - y_k| <= spacing / 2 in the bent row frame,
    rows -n .. n, in the look-ahead) and the half of it, coded as `refine.balance.half_rows`
    codes a flat strip's halves: the whole period, because a standing row's near side and top
    show beyond its strip, where a strip's balance is blind. A frame with a terrain has its
    rows stand on it, and its ground points are its terrain's.
    """
    s, n = fmap.lane_spacing, fmap.rows_each_side
    widths = row_widths or {}
    hs = np.array([height])

    def seen(
        k: int, mounts: Sequence[Rigid], rays: NDArray[np.float32]
    ) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
        T_row_base, ids, bend = rows[k]
        ws = np.array([[width, *(widths.get(i, width) for i in ids), width]])
        f = frames[k]
        pre = T_row_base @ f.tilt
        terrain = row_terrain(f.terrain, f.T_ground_level, T_row_base)
        codes = np.zeros((len(mounts), len(rays)), dtype=np.uint8)
        crop = np.zeros((len(mounts), len(rays)), dtype=np.bool_)
        for j, m in enumerate(mounts):
            T = pre @ m
            dirs = rays @ T.rotation.T.astype(np.float32)
            o = T.translation
            row_rays = RowRays(o.copy(), dirs, s, n, extent, bend, terrain)
            crop[j] = row_rays.labels(hs, ws, shape)[0][0] == CROP
            t = ground_t(terrain, o, dirs[:, 0], dirs[:, 1], dirs[:, 2])  # NaN: none
            with np.errstate(invalid="ignore"):
                x, y = o[0] + t * dirs[:, 0], o[1] + t * dirs[:, 1]
                yb = y - 0.5 * bend * x * x
                row = np.rint(yb / s)
                ok = (x >= 0) & (x <= extent) & (np.abs(row) <= n) & np.isfinite(row)
            row = np.where(ok, row, 0).astype(np.int64)
            half = (yb - row * s > 0).astype(np.int64)
            codes[j] = np.where(ok, 1 + 2 * (row + MAX_ROW) + half, 0)
        return codes, crop

    return seen


def _settled(a: Sequence[float], b: Sequence[float]) -> bool:
    return all(abs(x - y) <= t for x, y, t in zip(a, b, TOLERANCE, strict=True))


def joint_calibration(
    grid: SampleGrid,
    fmap: FieldMap,
    frames: Sequence[CalibrationFrame],
    bases: Sequence[tuple[float, float, float]],
    xyz: Sequence[float],
    rpy: Sequence[float],
    cue: Cue,
    *,
    extent: float,
    window: float,
    lateral: bool = False,
    height: bool = False,
    flat: Calibration | None = None,
    advance: Callable[[int], None] | None = None,
) -> JointFit:
    """Return the mount and canopy fitted together over calibration frames at bases (x, y, yaw).

    Args:
        grid: The camera's sample grid.
        fmap: The field map (its rows, spacing and crop width).
        frames: The calibration frames at their recorded poses.
        bases: Their planar base poses (x, y, yaw) in the map.
        xyz: The measured mount's position in the base frame, m.
        rpy: Its REP 103 roll, pitch, yaw, rad.
        cue: Which evidence.
        extent: The look-ahead, m.
        window: The map's row-direction window, m.
        lateral: Also fit the lateral mount offset.
        height: Also fit the camera's height (the crop's outlines hardly tell it from the
            canopy's on rows of unequal widths; docs/refine.md).
        flat: The flat-strip mount search's result, when the caller has it (made with
            `height` and without the flat check: the flat strips' agreement misjudges a
            standing canopy).
        advance: Progress callback: one unit per step of ten (ten for `flat` when made
            here, then ten for the rounds and the final fits).

    Raises:
        RefineError: too few frames with separable crop and lane, or a flat optimum.
    """
    step = advance or (lambda n: None)

    def search(**kw: Any) -> Calibration:
        return calibrate_mount(
            grid,
            frames,
            xyz,
            rpy,
            cue,
            lateral=lateral,
            spacing=fmap.lane_spacing,
            height=height,
            check=False,
            **kw,
        )

    flat = flat or search(advance=step)
    rows = drive_rows(fmap, bases, extent, window)
    cal, rounds, converged = flat, [], False
    start: tuple[float, float] | None = None
    for _ in range(MAX_ROUNDS):
        used = list(cal.used)
        mount = corrected_mount(xyz, rpy, cal.delta)
        items = canopy_frames(
            grid, fmap, [frames[k] for k in used], [rows[k] for k in used], mount, extent
        )
        drive = fit_canopy(
            grid, items, cue, fmap.crop_width, start=start, row_height=False, sensitivity=False
        )
        fit = drive.drive
        start = (fit.height, fit.width)
        widths = {r: e.width for r, e in drive.rows.items()}
        rounds.append(JointRound(cal.delta, fit.height, fit.width, widths))
        model = canopy_model(fmap, frames, rows, fit.height, fit.width, extent, widths)
        new = search(canopy=model, start=cal.delta)
        step(2)
        converged = _settled(new.delta, cal.delta)
        cal = new
        if converged:
            break
    step(2 * (MAX_ROUNDS - len(rounds)))
    used = list(cal.used)
    fits = drive_canopy(
        grid,
        fmap,
        [frames[k] for k in used],
        [bases[k] for k in used],
        corrected_mount(xyz, rpy, cal.delta),
        cue,
        extent=extent,
        window=window,
        rows=[rows[k] for k in used],
    )
    step(4)
    return JointFit(cal, flat, fits, tuple(rounds), converged, height)
