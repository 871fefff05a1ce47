"""Calibration files: read any supported format by its content, write two of them.

One module per format; `load_camera` recognises each by its content.

Formats:

- OcamCalib `calib_results.txt` (Scaramuzza's toolbox): `#` comments, then lines of numbers:
  `N a0..a(N-1)` (pol), `M p0..p(M-1)` (invpol; the line may be missing), `xc yc` (row,
  column, 0-based), `c d e`, `height width`.
- The XML of the original autolabel research code: OpenCV FileStorage, root `cam_model`,
  `className` `RectilinearCameraModel` or `OcamCalibCameraModel`.
- ROS `camera_info` YAML, as `camera_calibration_parsers` writes it (`image_width`,
  `camera_matrix`, `distortion_model`, `distortion_coefficients`, ...), or a dumped
  `sensor_msgs/CameraInfo` message (`width`, `height`, `distortion_model`, `D`, `K`).

Every format gives its centre in pixel-centre coordinates (integers at pixel centres,
0-based), the convention autolabel uses, so no half-pixel shift is applied; see
docs/cameras.md.
"""

from __future__ import annotations

from pathlib import Path

import yaml  # type: ignore[import-untyped, unused-ignore]

from autolabel.camera.formats.camera_info import (
    camera_from_camera_info,
    parse_camera_info,
    write_camera_info_yaml,
)
from autolabel.camera.formats.ocam_txt import numeric_lines, parse_ocam_calib, write_ocam_calib
from autolabel.camera.formats.storage_xml import parse_autolabel_storage
from autolabel.camera.ocam import OcamCamera
from autolabel.camera.pinhole import PinholeCamera
from autolabel.errors import CameraError

Camera = OcamCamera | PinholeCamera

__all__ = [
    "Camera",
    "camera_from_camera_info",
    "load_camera",
    "write_camera_info_yaml",
    "write_ocam_calib",
]


def load_camera(path: str | Path) -> Camera:
    """Read a calibration file of any supported format, recognised by its content.

    Raises:
        CameraError: naming the file, when it is missing, of no known format, or malformed.
    """
    p = Path(path)
    if not p.is_file():
        raise CameraError(f"{p}: calibration file not found")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise CameraError(f"{p}: cannot read the calibration as text: {err}") from err
    head = text.lstrip()
    try:
        if head.startswith(("<?xml", "<opencv_storage", "%YAML")):
            return parse_autolabel_storage(text)
        if numeric_lines(text):
            return parse_ocam_calib(text)
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise CameraError(f"not valid YAML: {err}".replace("\n", " ")) from err
        if isinstance(data, dict) and ("camera_matrix" in data or "distortion_model" in data):
            return parse_camera_info(data)
    except CameraError as err:
        raise CameraError(f"{p}: {err}") from err
    raise CameraError(
        f"{p}: unknown calibration format (expected an OcamCalib calib_results.txt, an "
        "autolabel cam_model XML or a ROS camera_info YAML)"
    )
