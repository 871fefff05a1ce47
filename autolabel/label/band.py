"""The ignore band: pixels near a crop/lane boundary marked 255, as segmentation trainers expect.

A band given in metres is measured on the ground: a crop or lane pixel is in it when the
ground point `metres` away along either ground axis (four shifts, a diamond's corners) has
the other of the two labels; one projection per shift, so four more label lookups a frame.
A band given in pixels is measured in the image: crop/lane edges dilated by a disc.
Background next to crop or lane is not a crop/lane boundary and stays 0.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.errors import ProjectError
from autolabel.field.ground import CROP, IGNORE, LANE, GroundLabeller, Shifted
from autolabel.field.terrain import Terrain
from autolabel.label.canopy import Layer
from autolabel.label.project import Mask, Projector
from autolabel.transform import Rigid

"""Label id of the ignore band (trainers' usual `ignore_index`)."""


@dataclass(frozen=True, slots=True)
class Band:
    """An ignore band's half-width: metres on the ground, or pixels in the image."""

    width: float
    unit: str = "m"

    @classmethod
    def parse(cls, text: str) -> Band:
        """Parse `0.05` (metres) or `3px` (pixels)."""
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*(px|PX|m)?\s*", text)
        if not m or not float(m.group(1)) > 0:
            raise ProjectError(
                f"--ignore-band {text!r}: give a width > 0 in metres (0.05) or pixels (3px)"
            )
        unit = "px" if (m.group(2) or "m").lower() == "px" else "m"
        return cls(float(m.group(1)), unit)

    def to_dict(self) -> dict[str, float | str]:
        """Return the band as the manifest records it."""
        return {"width": self.width, "unit": self.unit}


def _boundary(mask: Mask, other: Mask) -> NDArray[np.bool_]:
    """Return pixels labelled crop in one mask and lane in the other, or the reverse."""
    near = ((mask == CROP) & (other == LANE)) | ((mask == LANE) & (other == CROP))
    return np.asarray(near, dtype=np.bool_)


def apply_band(
    mask: Mask,
    band: Band,
    projector: Projector,
    T_ground_camera: Rigid,
    labeller: GroundLabeller,
    terrain: Terrain | None = None,
    canopy: float | Layer = 0.0,
) -> Mask:
    """Return `mask` with its ignore band set to `IGNORE` (a new array; on `terrain`)."""
    out = mask.copy()
    if band.unit == "px":
        r = max(1, round(band.width))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        crop = cv2.dilate((mask == CROP).astype(np.uint8), kernel) > 0
        lane = cv2.dilate((mask == LANE).astype(np.uint8), kernel) > 0
        near = ((mask == CROP) & lane) | ((mask == LANE) & crop)
    else:
        near = np.zeros(mask.shape, dtype=np.bool_)
        w = band.width
        for dx, dy in ((w, 0.0), (-w, 0.0), (0.0, w), (0.0, -w)):
            shifted = Shifted(labeller, dx, dy)
            near |= _boundary(
                mask, projector.label(T_ground_camera, shifted, None, terrain, canopy)
            )
    out[near] = IGNORE
    return out
