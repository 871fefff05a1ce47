"""ROS `camera_info`: the YAML `camera_calibration_parsers` writes, or a dumped message.

YAML keys `image_width`, `camera_matrix`, `distortion_model`, `distortion_coefficients`, ...;
a dumped `sensor_msgs/CameraInfo` has `width`, `height`, `distortion_model`, `D`, `K`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml  # type: ignore[import-untyped, unused-ignore]

from autolabel.atomic import write_bytes
from autolabel.camera.pinhole import FULL_COEFFS, PinholeCamera
from autolabel.errors import CameraError

DISTORTION_ALIASES = {"": "none", "fisheye": "equidistant"}
"""Names some drivers publish, mapped onto the ROS names."""


def camera_from_camera_info(
    width: int,
    height: int,
    distortion_model: str,
    D: Sequence[float],
    K: Sequence[float],
    *,
    source: str = "CameraInfo",
) -> PinholeCamera:
    """Build the camera of a sensor_msgs/CameraInfo (or its YAML); `source` names it in errors.

    An empty `D` means no distortion; trailing zeros beyond the model's count are ignored.

    Raises:
        CameraError: for no image size, an uncalibrated (all-zero) K, skew, or wrong counts.
    """
    k = [float(x) for x in np.asarray(K, dtype=np.float64).ravel()]
    d = [float(x) for x in np.asarray(D, dtype=np.float64).ravel()]
    if len(k) != 9:
        raise CameraError(f"{source}: K must have 9 numbers (3x3), got {len(k)}")
    if int(width) <= 0 or int(height) <= 0:
        raise CameraError(f"{source}: image size is {width}x{height}; it must be positive")
    if not any(k):
        raise CameraError(f"{source}: K is all zeros: the camera is not calibrated")
    if k[0] == 0 or k[4] == 0:
        raise CameraError(f"{source}: zero focal length (K[0] = {k[0]}, K[4] = {k[4]})")
    if k[1] != 0:
        raise CameraError(f"{source}: skew K[1] = {k[1]} is not supported")
    if k[3] != 0 or k[6] != 0 or k[7] != 0 or k[8] != 1:
        raise CameraError(f"{source}: K must be [fx 0 cx; 0 fy cy; 0 0 1], got {k}")
    model = DISTORTION_ALIASES.get(distortion_model, distortion_model)
    if not d:
        model = "none"
    n = FULL_COEFFS.get(model)
    if n is not None and len(d) > n and not any(d[n:]):
        d = d[:n]
    try:
        return PinholeCamera(k[0], k[4], k[2], k[5], int(width), int(height), model, tuple(d))
    except CameraError as err:
        raise CameraError(f"{source}: {err}") from err


def _matrix(data: dict[str, Any], key: str, rows: int, cols: int | None) -> list[float]:
    """Return the numbers of a camera_calibration_parsers matrix {rows, cols, data}."""
    m = data.get(key)
    if m is None:
        raise CameraError(f"missing key {key!r}")
    if not isinstance(m, dict) or not isinstance(m.get("data"), list):
        raise CameraError(f"{key}: expected a table with rows, cols and data")
    values = m["data"]
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in values):
        raise CameraError(f"{key}: data must be numbers")
    r, c = m.get("rows"), m.get("cols")
    if any(x is not None and (isinstance(x, bool) or not isinstance(x, int)) for x in (r, c)):
        raise CameraError(f"{key}: rows and cols must be whole numbers, got {r!r} and {c!r}")
    if r is not None and c is not None and r * c != len(values):
        raise CameraError(f"{key}: size mismatch: rows {r} x cols {c} but {len(values)} numbers")
    if cols is not None and len(values) != rows * cols:
        raise CameraError(
            f"{key}: expected {rows}x{cols} = {rows * cols} numbers, got {len(values)}"
        )
    return [float(x) for x in values]


def parse_camera_info(data: dict[str, Any]) -> PinholeCamera:
    """Return the pinhole camera of a parsed camera_info YAML mapping."""
    k: Any
    d: Any
    if "camera_matrix" in data:  # camera_calibration_parsers layout
        width, height = data.get("image_width"), data.get("image_height")
        k = _matrix(data, "camera_matrix", 3, 3)
        d = _matrix(data, "distortion_coefficients", 1, None) if (
            "distortion_coefficients" in data
        ) else []  # fmt: skip
        wkey, hkey = "image_width", "image_height"
    else:  # a dumped sensor_msgs/CameraInfo (ROS 1 upper-case, ROS 2 lower-case fields)
        width, height = data.get("width"), data.get("height")
        k = data.get("K", data.get("k"))
        d = data.get("D", data.get("d")) or []
        wkey, hkey = "width", "height"
        if k is None:
            raise CameraError("missing key 'K'")
    for key, v in ((wkey, width), (hkey, height)):
        if isinstance(v, bool) or not isinstance(v, int):
            raise CameraError(f"{key}: expected the image size in pixels, got {v!r}")
    assert isinstance(width, int)
    assert isinstance(height, int)
    model = data.get("distortion_model", "plumb_bob")  # older files have none: plumb_bob
    model = "" if model is None else model
    if not isinstance(model, str):
        raise CameraError(f"distortion_model: expected a name, got {model!r}")
    try:
        return camera_from_camera_info(width, height, model, d, k, source="camera_info")
    except (TypeError, ValueError) as err:
        raise CameraError(f"camera_info: malformed numbers: {err}") from err


def write_camera_info_yaml(
    path: str | Path,
    width: int,
    height: int,
    distortion_model: str,
    D: Sequence[float],
    K: Sequence[float],
    R: Sequence[float] | None = None,
    P: Sequence[float] | None = None,
    name: str = "camera",
) -> None:
    """Write a camera_info YAML as `camera_calibration_parsers` does, atomically.

    The values are checked first (as `camera_from_camera_info` does), so `load_camera` reads
    the file back. R defaults to identity, P to [K | 0].
    """
    camera_from_camera_info(width, height, distortion_model, D, K)
    k = np.asarray(K, dtype=np.float64).ravel()
    r = np.eye(3).ravel() if R is None else np.asarray(R, dtype=np.float64).ravel()
    p = np.hstack([k.reshape(3, 3), np.zeros((3, 1))]).ravel() if P is None else (
        np.asarray(P, dtype=np.float64).ravel()
    )  # fmt: skip
    if r.size != 9 or p.size != 12:
        raise CameraError(f"camera_info: R needs 9 numbers and P 12, got {r.size} and {p.size}")
    d = np.asarray(D, dtype=np.float64).ravel()

    def mat(key: str, rows: int, cols: int, values: Any) -> str:
        data = ", ".join(repr(float(x)) for x in values)
        return f"{key}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"

    text = (
        f"image_width: {int(width)}\nimage_height: {int(height)}\n"
        f"camera_name: {_scalar(name)}\n"
        + mat("camera_matrix", 3, 3, k)
        + f"distortion_model: {_scalar(distortion_model)}\n"
        + mat("distortion_coefficients", 1, d.size, d)
        + mat("rectification_matrix", 3, 3, r)
        + mat("projection_matrix", 3, 4, p)
    )
    write_bytes(path, text.encode())


def _scalar(text: str) -> str:
    """Return `text` as one YAML scalar, quoted where YAML needs it."""
    return str(yaml.safe_dump(str(text), default_flow_style=True, width=10**6)).splitlines()[0]
