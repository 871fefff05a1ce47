"""Camera tables, built once per dataset and camera, and shared by every worker and stage.

A fisheye's prepared projector (the base-frame ray of every imaged pixel, banded, and their
ground footprint) and its stereographic table for views take about a second each to compute
and tens of MB to hold. They are computed once, by the stage's parent process, and written
under `DATASET/cache/<kind>-<key>/` as `.npy` files (each atomically, then a `done` marker),
keyed by a hash of the camera model and, for the projector, of the mount's rotation. Workers
and later runs map them read-only (`numpy.load(mmap_mode="r")`), so the page cache holds one
copy for all processes and a worker starts in milliseconds. A changed calibration or mount
gets another key; deleting `cache/` is always safe.
"""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.atomic import atomic_path
from autolabel.camera.base import CameraModel
from autolabel.label.project import F64, Projector, RayGrid
from autolabel.label.views import StereoTable

CACHE = "cache"
"""The dataset folder the tables are cached in."""
_DONE = "done"


def camera_key(camera: CameraModel, *extra: NDArray[Any]) -> str:
    """Return a short hash of a camera model (its type and parameters) and extra arrays."""
    h = hashlib.sha256(pickle.dumps(camera, protocol=4))
    for a in extra:
        h.update(np.ascontiguousarray(np.round(a, 12)).tobytes())
    return h.hexdigest()[:20]


def _load(folder: Path, names: tuple[str, ...]) -> dict[str, NDArray[Any]] | None:
    if not (folder / _DONE).is_file():
        return None
    try:
        return {n: np.load(folder / f"{n}.npy", mmap_mode="r") for n in names}
    except (OSError, ValueError):
        return None  # a damaged cache: build it again


def _save(folder: Path, arrays: dict[str, NDArray[Any]]) -> None:
    for name, a in arrays.items():
        c = np.ascontiguousarray(a)
        with atomic_path(folder / f"{name}.npy") as tmp, tmp.open("wb") as f:
            # np.save's bytes, written by the file object: ndarray.tofile (which np.save uses)
            # reports a full disk as "N requested and M written", an OSError without errno
            np.lib.format.write_array_header_1_0(f, np.lib.format.header_data_from_array_1_0(c))
            f.write(c.data.cast("B"))
    with atomic_path(folder / _DONE) as tmp:
        tmp.write_text("complete\n")


def cached_projector(
    root: str | Path | None, camera: CameraModel, R_ref_camera: F64 | None = None
) -> Projector:
    """Return the `Projector(camera, R_ref_camera)`, from the cache under `root` if there.

    With `root` None nothing is cached. An ideal pinhole's projector holds no tables.
    """
    r = np.eye(3) if R_ref_camera is None else np.asarray(R_ref_camera, np.float64)
    if root is None:
        return Projector(camera, r)
    folder = Path(root) / CACHE / f"projector-{camera_key(camera, r)}"
    state = _load(folder, Projector.STATE)
    if state is not None:
        return Projector.from_state(camera.width, camera.height, r, state)
    projector = Projector(_grid(camera), r)
    prepared = projector.state()
    if prepared is not None:
        _save(folder, prepared)
    return projector


def cached_stereo_table(root: str | Path | None, camera: CameraModel) -> StereoTable:
    """Return the `StereoTable(camera)`, from the cache under `root` if there."""
    if root is None:
        return StereoTable(camera)
    folder = Path(root) / CACHE / f"stereo-{camera_key(camera)}"
    state = _load(folder, ("table", "extent"))
    if state is not None:
        return StereoTable.from_table(camera, state["table"], float(state["extent"][0]))
    table = StereoTable(camera, _grid(camera))
    _save(folder, {"table": table.table, "extent": np.array([table.extent])})
    return table


_GRIDS: dict[str, RayGrid] = {}


def _grid(camera: CameraModel) -> RayGrid:
    """Return the camera's ray grid, kept for the other table of the same camera."""
    key = camera_key(camera)
    if key not in _GRIDS:
        _GRIDS.clear()
        _GRIDS[key] = RayGrid.of(camera)
    return _GRIDS[key]
