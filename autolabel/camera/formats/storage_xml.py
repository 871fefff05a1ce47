"""The camera XML of the original autolabel research code (OpenCV FileStorage).

Root `cam_model`, `className` `RectilinearCameraModel` (centreX, centreY, width, height,
verticalFOV in radians, imageCircleFOV) or `OcamCalibCameraModel` (ss0.., xc, yc, c, d, e).
"""

from __future__ import annotations

import math

import cv2

from autolabel.camera.ocam import OcamCamera
from autolabel.camera.pinhole import PinholeCamera
from autolabel.errors import CameraError


def parse_autolabel_storage(text: str) -> OcamCamera | PinholeCamera:
    """Return the camera of an autolabel `cam_model` XML text."""
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as err:
        msg = str(err.__cause__ or err).strip().splitlines()[-1]
        raise CameraError(f"not a readable OpenCV storage file: {msg}") from err
    node = fs.getNode("cam_model")
    if node.empty():
        raise CameraError("no <cam_model> node (expected the autolabel camera XML)")
    if not node.isMap():
        raise CameraError("<cam_model> holds no parameters (expected className, width, ...)")

    def num(key: str, default: float | None = None) -> float:
        n = node.getNode(key)
        if n.empty():
            if default is not None:
                return default
            raise CameraError(f"cam_model: missing <{key}>")
        if not (n.isReal() or n.isInt()):
            raise CameraError(f"cam_model: <{key}> must be a number")
        return float(n.real())

    def size(key: str) -> int:
        v = num(key)
        if v != int(v) or v <= 0:
            raise CameraError(f"cam_model: <{key}> must be a positive whole number, got {v}")
        return int(v)

    cls = node.getNode("className").string() if not node.getNode("className").empty() else ""
    width, height = size("width"), size("height")
    # imageCircleFOV is the full angle of the image circle; <= 0 means unlimited (as there).
    circle = num("imageCircleFOV", 0.0)
    max_inc = circle / 2 if circle > 0 else math.inf
    if cls == "RectilinearCameraModel":
        vfov = num("verticalFOV")
        if not 0 < vfov < math.pi:
            raise CameraError(f"cam_model: <verticalFOV> must be in (0, pi) rad, got {vfov}")
        f = (height / 2) / math.tan(vfov / 2)
        cx, cy = num("centreX"), num("centreY")
        return PinholeCamera(f, f, cx, cy, width, height, max_incidence=max_inc)
    if cls == "OcamCalibCameraModel":
        pol = [num(f"ss{i}") for i in range(5)]
        while not node.getNode(f"ss{len(pol)}").empty():
            pol.append(num(f"ss{len(pol)}"))
        return OcamCamera(
            tuple(pol), num("xc"), num("yc"), num("c"), num("d"), num("e"), width, height,
            max_incidence=max_inc,
        )  # fmt: skip
    raise CameraError(
        f"cam_model: unknown <className> {cls!r} "
        "(expected RectilinearCameraModel or OcamCalibCameraModel)"
    )
