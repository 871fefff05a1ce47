"""Camera models behind one protocol, and a loader that recognises calibration files."""

from autolabel.camera.base import CameraModel, Pixels, Rays, pixel_grid

__all__ = ["CameraModel", "Pixels", "Rays", "pixel_grid"]
