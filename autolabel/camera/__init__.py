"""Camera models behind one protocol, and a loader that recognises calibration files."""

from autolabel.camera.base import CameraModel, Pixels, Rays, pixel_grid
from autolabel.camera.describe import describe
from autolabel.camera.formats import (
    camera_from_camera_info,
    load_camera,
    write_camera_info_yaml,
    write_ocam_calib,
)
from autolabel.camera.ocam import OcamCamera
from autolabel.camera.pinhole import PinholeCamera

__all__ = [
    "CameraModel",
    "OcamCamera",
    "PinholeCamera",
    "Pixels",
    "Rays",
    "camera_from_camera_info",
    "describe",
    "load_camera",
    "pixel_grid",
    "write_camera_info_yaml",
    "write_ocam_calib",
]
