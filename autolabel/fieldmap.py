"""The field map: crop-row and lane polygons from surveyed centrelines, row-relative poses.

Surveys are read by `autolabel.survey`; `read_centrelines` and `Centreline` are re-exported here.
"""

from __future__ import annotations

from autolabel.survey import Centreline, read_centrelines

__all__ = ["Centreline", "read_centrelines"]
