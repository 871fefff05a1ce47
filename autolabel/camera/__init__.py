"""Camera models behind one protocol, and a loader that recognises calibration files."""

from autolabel.camera.base import CameraModel, Pixels, Rays, pixel_grid
from autolabel.camera.ocam import OcamCamera

__all__ = ["CameraModel", "OcamCamera", "Pixels", "Rays", "pixel_grid"]
