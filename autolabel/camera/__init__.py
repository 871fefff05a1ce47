"""Camera models behind one protocol, and a loader that recognises calibration files."""

from autolabel.camera.base import CameraModel, Pixels, Rays, pixel_grid
from autolabel.camera.ocam import OcamCamera
from autolabel.camera.pinhole import PinholeCamera

__all__ = ["CameraModel", "OcamCamera", "PinholeCamera", "Pixels", "Rays", "pixel_grid"]
