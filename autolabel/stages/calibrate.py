"""The calibrate stage: the camera mount that best fits a dataset's crop, and applying it.

`calibrate_dataset` samples posed frames spread over the drive (one drawn at random, seeded,
from each of N equal stretches), reads their images and grounds the way the project stage
labels them (its geometry and attitude when it ran), and runs `autolabel.refine.calibrate`.
It writes `calibration.json` and `calibration.toml` (a `[camera]` rig snippet) atomically.
`--apply` records the corrected mount in dataset.json's `camera` (the measured one stays in
`camera.measured`), so later project and views runs use it; stages that ran with the old
mount are marked incomplete and refuse to resume until re-run with `--overwrite`.

Long because the frames' reading, the record and applying it are one pass over the dataset
(the canopy's part of the record is `stages.calibrate_canopy`'s).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.dataset import (
    FRAMES,
    Dataset,
    FramePoses,
    read_png,
    remove_temporaries,
    write_bytes,
    write_json,
)
from autolabel.errors import RefineError
from autolabel.field.ground import tilted
from autolabel.label.draw import to_bgr8
from autolabel.refine.agreement import SampleGrid
from autolabel.refine.calibrate import PARAMS, CalibrationFrame, calibrate_mount, corrected_mount
from autolabel.refine.canopy_error import CAMERA_HEIGHT_SD
from autolabel.refine.canopy_joint import joint_calibration
from autolabel.refine.canopy_rows import drive_canopy
from autolabel.refine.cues import Cue
from autolabel.stages.calibrate_canopy import (
    apply_canopy,
    canopy_record,
    check_camera_height_sd,
    check_canopy_mount,
    joint_record,
)
from autolabel.stages.runtime import check_sizes
from autolabel.stages.scene import Scene, SceneOptions, followed
from autolabel.transform import Rigid

STAGE = "calibrate"
STALE = ("project", "views", "preview")
"""Stages whose outputs depend on the camera mount."""
OUTPUT = "calibration.json"
CALIBRATION_SAMPLES = 20000
"""Coarse pixels per frame: fewer than one frame's search needs, as many frames add up."""


def sample_frames(posed: np.ndarray, n: int | None, seed: int) -> list[int]:
    """Return row indices of up to `n` posed frames, one at random from each of n stretches."""
    rows = np.flatnonzero(posed)
    if n is None or n >= len(rows):
        return [int(i) for i in rows]
    rng = np.random.default_rng(seed)
    edges = np.linspace(0, len(rows), n + 1).astype(int)
    return [int(rows[rng.integers(a, b)]) for a, b in itertools.pairwise(edges)]


def _scene(ds: Dataset, options: SceneOptions | None) -> Scene:
    """Return the scene the project stage labels with (its map, geometry, attitude, ground).

    Before the project stage has run: what it would use by default, else what is given.
    """
    return Scene.resolve(ds, options, follows=followed(ds), error=RefineError)


def calibrate_dataset(
    dataset: str | Path,
    *,
    cue: Cue | None = None,
    frames: int | None = 200,
    seed: int = 0,
    lateral: bool = False,
    scene: SceneOptions | None = None,
    apply: bool = False,
    output: str | Path | None = None,
    samples: int = CALIBRATION_SAMPLES,
    advance: Callable[[int], None] | None = None,
    canopy: bool = False,
    canopy_mount: str = "calibrated",
    camera_height_sd: float = CAMERA_HEIGHT_SD,
) -> dict[str, Any]:
    """Estimate the camera-mount correction of a dataset from its frames' crop evidence.

    Args:
        dataset: The dataset folder (extracted, with a field map).
        cue: The crop evidence (default: learned colours).
        frames: Frames to use, spread over the drive (None: all posed frames).
        seed: Seed of the frame sampling (recorded).
        lateral: Also fit the lateral mount offset.
        scene: The field map, geometry, attitude and ground (`stages.scene`); what it leaves
            None: as the project stage labelled, else its defaults. On a `track` or `survey`
            ground every candidate mount's rays meet the frame's terrain.
        apply: Record the corrected mount in dataset.json and mark mount-dependent stages stale.
        output: Where to write calibration.json (default: in the dataset).
        samples: Coarse pixels per frame the sample grid aims for; its block size is recorded
            (`block_px`).
        advance: Progress callback: one unit per frame read, then ten for the search (and
            ten for the canopy fit).
        canopy: Also fit the canopy height and crop width (`refine.canopy_rows`;
            `stages.calibrate_canopy`).
        canopy_mount: The mount the canopy is fitted at: `calibrated` (its angles fitted
            with the canopy in rounds, `refine.canopy_joint`, its height held at the
            dataset's: over a standing crop the outlines cannot tell the two heights apart)
            or `measured` (the dataset's; the mount search is then the flat strips' alone).
        camera_height_sd: Standard deviation (m) of the dataset's camera height above the
            ground the rows stand on: the canopy fit holds the height, so its error goes
            into the canopy's uncertainties (`refine.canopy_error`).

    Returns:
        The calibration record (what calibration.json holds).

    Raises:
        RefineError: too few frames with separable crop and lane, or a flat optimum.
    """
    cue = cue or Cue()
    check_canopy_mount(canopy_mount)
    check_camera_height_sd(camera_height_sd)
    step = advance or (lambda n: None)
    ds = Dataset(dataset)
    remove_temporaries(ds.root, recursive=False)  # of a killed run's record or manifest write
    world = _scene(ds, scene)
    camera, entry, fmap = world.camera, world.camera_entry, world.fmap
    xyz = [float(a) for a in entry["xyz"]]
    rpy = [math.radians(float(a)) for a in entry["rpy_deg"]]
    table = ds.read(FRAMES)
    check_sizes(table, camera, RefineError)
    poses = FramePoses.of(table)
    rows = sample_frames(poses.posed, frames, seed)
    grid = SampleGrid.of(camera, samples)
    images = table.column("image_path").to_pylist()
    keys = [
        f"{r}/{f}"
        for r, f in zip(
            table.column("recording").to_pylist(), table.column("frame_id").to_pylist(), strict=True
        )
    ]
    terrains = world.grounds(table, poses).terrains  # None: the plane (or a fallback to it)
    items = []
    for i in rows:
        x, y, yaw = poses.x[i], poses.y[i], poses.yaw[i]
        ground = fmap.ground(
            x, y, yaw, geometry=world.geometry, extent=world.extent, window=world.window
        )
        attitude = (poses.roll[i], poses.pitch[i]) if world.attitude else None
        terrain, tilt = tilted(ground.T_ground_base, terrains[i], yaw, attitude)
        plant = None
        if cue.masks is not None:
            full = cue.mask_image(keys[i].split("/")[-1], (camera.width, camera.height))
            plant = grid.coarse_float(full)
        image = grid.coarse(to_bgr8(read_png(ds.path(images[i]))))
        items.append(
            CalibrationFrame(
                image, tilt or Rigid(), ground.T_ground_base, ground.labeller, plant, terrain
            )
        )
        step(1)
    bases = [(poses.x[i], poses.y[i], poses.yaw[i]) for i in rows]
    fit, ahead, window = None, world.extent, world.window
    if canopy and canopy_mount == "calibrated":  # the angles and the canopy in rounds
        fit = joint_calibration(
            grid,
            fmap,
            items,
            bases,
            xyz,
            rpy,
            cue,
            extent=ahead,
            window=window,
            advance=step,
            lateral=lateral,
        )
        result = fit.calibration
    else:
        result = calibrate_mount(
            grid, items, xyz, rpy, cue, lateral=lateral, spacing=fmap.lane_spacing, advance=step
        )
    d = result.delta
    new_xyz = [xyz[0], xyz[1] + d[4], xyz[2] + d[3]]
    new_rpy = [math.degrees(a + b) for a, b in zip(rpy, d[:3], strict=True)]
    record = {
        "camera": {"xyz": _r(new_xyz, 5), "rpy_deg": _r(new_rpy, 4)},
        "measured": {"xyz": _r(xyz, 5), "rpy_deg": _r([math.degrees(a) for a in rpy], 4)},
        "delta": _named(d),
        "uncertainty": _named(result.uncertainty),
        "uncertainty_jackknife": _named(result.jackknife),
        "score_before": round(result.score_before, 5),
        "score_after": round(result.score_after, 5),
        "frames": [keys[rows[k]] for k in result.used],
        "frames_sampled": len(rows),
        "seed": seed,
        "cue": str(cue),
        "block_px": grid.stride,
        "method": result.method,
        "lateral_fitted": lateral,
        "geometry": world.geometry,
        "attitude": world.attitude,
        "ground": world.ground,
        # frames on the `--ground` surface; the rest fell back to the plane (`stages.grounds`)
        "ground_frames": sum(terrains[rows[k]] is not None for k in result.used),
    }
    record["significant"] = significant(record)
    # The canopy height and crop width (stages/calibrate_canopy.py): fitted with the mount,
    # or at the measured mount (whose calibration above is then the flat strips').
    if fit is not None:
        record.update(canopy_record(fit.fits, fmap.crop_width, canopy_mount, camera_height_sd))
        record.update(joint_record(fit, _named))
    elif canopy:
        fits = drive_canopy(
            grid,
            fmap,
            [items[k] for k in result.used],
            [bases[k] for k in result.used],
            corrected_mount(xyz, rpy, np.zeros(5)),
            cue,
            extent=ahead,
            window=window,
            advance=step,
        )
        record.update(canopy_record(fits, fmap.crop_width, canopy_mount, camera_height_sd))
    out = Path(output) if output else ds.path(OUTPUT)
    write_json(out, record)
    if record["significant"]:
        write_bytes(out.with_suffix(".toml"), rig_snippet(record).encode())
    else:
        out.with_suffix(".toml").unlink(missing_ok=True)  # an earlier run's snippet
    if apply:
        apply_calibration(ds, record, out)
        record["canopy_applied"] = apply_canopy(ds, record) if canopy else []
    return record


def _r(v: list[float], nd: int) -> list[float]:
    return [round(float(a), nd) for a in v]


def _named(v: tuple[float, ...]) -> dict[str, float]:
    """Return a correction per PARAMS with units in the names (degrees for angles)."""
    out = {f"{p}_deg": round(math.degrees(a), 4) for p, a in zip(PARAMS[:3], v[:3], strict=True)}
    out["z_m"], out["y_m"] = round(v[3], 5), round(v[4], 5)
    return out


SIGNIFICANT_SIGMA = 2.0
"""A correction counts as a change of the mount when it exceeds this many of its sigmas."""


def significant(record: dict[str, Any]) -> list[str]:
    """Return the fitted corrections larger than `SIGNIFICANT_SIGMA` times their uncertainty.

    Empty: every correction is within its uncertainty, and the measured mount should be kept.
    """
    names = ["roll_deg", "pitch_deg", "yaw_deg", "z_m"] + (
        ["y_m"] if record.get("lateral_fitted") else []
    )
    d, u = record["delta"], record["uncertainty"]
    return [n for n in names if abs(d[n]) > SIGNIFICANT_SIGMA * u[n]]


def rig_snippet(record: dict[str, Any]) -> str:
    """Return the `[camera]` rig lines of a calibration record."""
    cam = record["camera"]

    def vec(v: list[float]) -> str:
        return "[" + ", ".join(f"{a:.6g}" for a in v) + "]"

    u = record["uncertainty"]
    return (
        f"# autolabel calibrate ({record['cue']}, {len(record['frames'])} frames): agreement "
        f"{record['score_before']:.4f} -> {record['score_after']:.4f}\n"
        f"# +- roll {u['roll_deg']:.3f}, pitch {u['pitch_deg']:.3f}, yaw {u['yaw_deg']:.3f} deg, "
        f"z {u['z_m'] * 100:.2f} cm\n"
        f"[camera]\nxyz = {vec(cam['xyz'])}\nrpy_deg = {vec(cam['rpy_deg'])}\n"
    )


def apply_calibration(ds: Dataset, record: dict[str, Any], path: Path) -> None:
    """Record a calibrated mount in dataset.json and mark the stages that used the old one."""
    manifest = ds.manifest()
    camera = dict(manifest["camera"])
    measured = camera.get("measured") or {"xyz": camera["xyz"], "rpy_deg": camera["rpy_deg"]}
    camera.update(record["camera"])
    camera["measured"] = measured
    camera["calibration"] = {
        "file": ds.store_path(path),
        "delta": record["delta"],
        "score_before": record["score_before"],
        "score_after": record["score_after"],
    }
    stages = manifest.get("stages", {})
    for name in STALE:
        if name in stages:
            stages[name] = {**stages[name], "complete": False, "stale": "camera mount calibrated"}
    calibrate = {"params": {"file": ds.store_path(path)}, "complete": True}
    stages[STAGE] = calibrate
    ds.update_manifest(camera=camera, stages=stages)
