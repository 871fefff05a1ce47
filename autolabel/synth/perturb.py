"""A dataset whose camera mount is off by a known amount: the calibration experiment.

Issue 13's case (pitch +1.5, roll -1, yaw +1 deg, height +5 cm) on a copy of a synthetic
dataset, whose truth is the unperturbed mount; `autolabel calibrate` must bring it back. The
test suite and `benchmarks/bench_refine.py` both start from it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from autolabel.dataset import Dataset

MOUNT_ERROR = {"roll": -1.0, "pitch": 1.5, "yaw": 1.0, "z": 0.05}
"""Degrees for the angles, metres for the height."""


def perturbed_copy(src: str | Path, dst: str | Path, error: dict[str, float] | None = None) -> Path:
    """Copy the dataset `src` to `dst` with its camera mount moved by `error` (`MOUNT_ERROR`)."""
    e = MOUNT_ERROR if error is None else error
    shutil.copytree(src, dst)
    ds = Dataset(dst)
    cam = ds.manifest()["camera"]
    cam["xyz"][2] += e["z"]
    r, p, y = cam["rpy_deg"]
    cam["rpy_deg"] = [r + e["roll"], p + e["pitch"], y + e["yaw"]]
    ds.update_manifest(camera=cam)
    return Path(dst)
