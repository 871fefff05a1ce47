"""Each frame's ground surface (`--ground plane|track|survey`), from the dataset's own tables.

`track` reads the drives' base positions and attitude from frames.parquet (what extract
recorded: never a synthetic truth), `survey` the field map's surveyed heights; either gives
each posed frame a `Terrain` ahead of its base along its row (`autolabel.field.terrain_fit`)
or a fallback to the plane with its reason. The project and views stages record per frame
which ground it got (`ground`, `ground_note` columns).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from autolabel.dataset import FramePoses
from autolabel.dataset.tables import float_column
from autolabel.errors import ProjectError
from autolabel.field.fieldmap import FieldMap
from autolabel.field.terrain import Terrain
from autolabel.field.terrain_fit import (
    GROUNDS,
    DriveTrack,
    Fallback,
    SurveyHeights,
    survey_terrain,
    track_terrain,
)


@dataclass(frozen=True)
class FrameGrounds:
    """The ground of every frame of a table: a terrain or None (the plane), and what it is."""

    terrains: list[Terrain | None]
    kinds: list[str | None]
    """"plane", "track" or "survey" per frame (None: no pose)."""
    notes: list[str | None]
    """Why a frame fell back to the plane (None: it did not)."""

    def columns(self) -> dict[str, pa.Array]:
        """Return the frames.parquet columns that record them."""
        return {
            "ground": pa.array(self.kinds, pa.string()),
            "ground_note": pa.array(self.notes, pa.string()),
        }

    @property
    def fallbacks(self) -> int:
        """Frames that asked for a surface and got the plane."""
        return sum(n is not None for n in self.notes)


TRACK_STD_M = 0.05
"""Largest horizontal standard deviation (m) of a fix whose height the track ground takes. RTK
fixed solutions report 1-3 cm; float and SBAS ones wander in height by decimetres to metres
within seconds (a real SBAS drive's profiles reached 0.6 m at 5 m ahead, median), which the
profile's F test cannot tell from terrain."""


def check_ground(ground: str) -> str:
    """Return a valid ground name or raise a one-line error."""
    if ground not in GROUNDS:
        raise ProjectError(f"unknown ground {ground!r}: give 'plane', 'track' or 'survey'")
    return ground


def frame_grounds(
    table: pa.Table,
    fmap: FieldMap,
    poses: FramePoses,
    ground: str,
    extent: float,
    window: float,
    where: str,
) -> FrameGrounds:
    """Return each frame's ground for `ground` ("plane", "track" or "survey").

    Raises:
        ProjectError: for `survey` over a survey without heights.
    """
    n = table.num_rows
    posed = poses.posed
    kinds: list[str | None] = [ground if p else None for p in posed]
    terrains: list[Terrain | None] = [None] * n
    notes: list[str | None] = [None] * n
    if ground == "plane" or not posed.any():
        return FrameGrounds(terrains, kinds, notes)
    idx = np.flatnonzero(posed)
    rp = fmap.row_pose(poses.x[idx], poses.y[idx], poses.yaw[idx], window=window)
    heading = poses.yaw[idx] - rp.heading_error
    if ground == "survey":
        points = _survey_heights(fmap, where)
        half = (fmap.rows_each_side + 0.5) * fmap.lane_spacing
        fits = [
            survey_terrain(points, (poses.x[i], poses.y[i]), float(h), extent, half)
            for i, h in zip(idx, heading, strict=True)
        ]
    else:
        coarse = _coarse_heights(table)
        tracks, position = _drive_tracks(table, poses, coarse)
        fits = []
        for i, h in zip(idx, heading, strict=True):
            why, (rec, k) = coarse[i], position[int(i)]
            fits.append(Fallback(why) if why else track_terrain(tracks[rec], k, float(h), extent))
    for i, fit in zip(idx, fits, strict=True):
        if isinstance(fit, Fallback):
            kinds[i], notes[i] = "plane", fit.reason
        else:
            terrains[i] = fit
    return FrameGrounds(terrains, kinds, notes)


def _survey_heights(fmap: FieldMap, where: str) -> SurveyHeights:
    """Return the surveyed points with heights in the map's local frame."""
    rows = [c for c in fmap.centrelines if c.has_alt]
    if not rows:
        raise ProjectError(
            f"{where}: --ground survey needs surveyed heights, and the survey has none "
            "(give a survey with an altitude column, or --ground track)"
        )
    return SurveyHeights.of([fmap.frame.to_local(c.lat, c.lon, c.alt) for c in rows])


def _coarse_heights(table: pa.Table) -> list[str | None]:
    """Return, per frame, why its fix's height is too coarse for a track ground (None: fine).

    The horizontal standard deviation decides where the receiver gives one (at most
    `TRACK_STD_M`), else the fix status (2, GBAS: usually RTK); a table without them passes.
    """
    std = float_column(table, "horizontal_std_m")
    status = float_column(table, "fix_status")
    need = f"the track ground takes heights only from RTK-grade fixes (std <= {TRACK_STD_M} m)"
    out: list[str | None] = [None] * table.num_rows
    for i in np.flatnonzero(std > TRACK_STD_M):
        out[i] = f"its fix's horizontal std is {std[i]:.2f} m: {need}"
    for i in np.flatnonzero(np.isnan(std) & (status < 2)):
        out[i] = f"its fix has status {int(status[i])}, not 2 (RTK), and no std: {need}"
    return out


def _drive_tracks(
    table: pa.Table, poses: FramePoses, coarse: list[str | None]
) -> tuple[dict[str, DriveTrack], dict[int, tuple[str, int]]]:
    """Return each recording's track of posed frames (time order) and where each frame is.

    Frames whose height is `coarse` (a reason) are left out of the tracks.
    """
    recordings = table.column("recording").to_pylist()
    stamps = table.column("stamp_ns").to_numpy(zero_copy_only=False)
    z = np.where([c is None for c in coarse], float_column(table, "z_m"), np.nan)
    roll = np.radians(float_column(table, "roll_deg"))
    pitch = np.radians(float_column(table, "pitch_deg"))
    by: dict[str, list[int]] = {}
    for i in np.flatnonzero(poses.posed & np.isfinite(z)):
        by.setdefault(recordings[i], []).append(int(i))
    tracks: dict[str, DriveTrack] = {}
    position: dict[int, tuple[str, int]] = {}
    for rec, rows in by.items():
        order: NDArray[np.intp] = np.asarray(rows)[np.argsort(stamps[rows], kind="stable")]
        tracks[rec] = DriveTrack.of(
            poses.x[order], poses.y[order], z[order], roll[order], pitch[order]
        )
        for k, i in enumerate(order):
            position[int(i)] = (rec, k)
    for i in np.flatnonzero(poses.posed):
        position.setdefault(int(i), (recordings[i], -1))
        tracks.setdefault(recordings[i], DriveTrack.of(*(np.empty(0),) * 5))
    return tracks, position
