"""autolabel: robot-supervised crop-row labels from field-robot recordings.

The library API a notebook or a script calls; the `autolabel` command is a thin layer over
it. Names are imported on first use, so `import autolabel` stays cheap and a lower layer
(the camera models, say) never pulls in the dataset or recording layers.

>>> import autolabel
>>> rig = autolabel.load_rig("examples/rig.toml")  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from autolabel._version import __version__

if TYPE_CHECKING:
    from autolabel.camera import CameraModel, OcamCamera, PinholeCamera, load_camera
    from autolabel.dataset import Dataset
    from autolabel.errors import AutolabelError
    from autolabel.export import export_dataset
    from autolabel.field.fieldmap import FieldMap
    from autolabel.field.ground import BACKGROUND, CROP, LANE, StraightRows
    from autolabel.geo import LocalFrame
    from autolabel.label.project import Projector, RayGrid, label_image
    from autolabel.label.views import StereoTable, View, ViewCutter, row_angle
    from autolabel.recording.reader import RecordingReader
    from autolabel.rig import Rig, load_rig
    from autolabel.stages.extract import ExtractOptions, extract
    from autolabel.stages.fieldmap import make_fieldmap
    from autolabel.stages.pipeline import run
    from autolabel.stages.project import project_dataset, project_image
    from autolabel.stages.sampling import Sampling, preset
    from autolabel.stages.scene import Scene, SceneOptions
    from autolabel.stages.split import split_dataset
    from autolabel.stages.views import views_dataset
    from autolabel.sync.trajectory import Trajectory
    from autolabel.transform import Rigid, camera_mount

_WHERE = {
    "AutolabelError": "autolabel.errors",
    "BACKGROUND": "autolabel.field.ground",
    "CROP": "autolabel.field.ground",
    "CameraModel": "autolabel.camera",
    "Dataset": "autolabel.dataset",
    "ExtractOptions": "autolabel.stages.extract",
    "FieldMap": "autolabel.field.fieldmap",
    "LANE": "autolabel.field.ground",
    "LocalFrame": "autolabel.geo",
    "OcamCamera": "autolabel.camera",
    "PinholeCamera": "autolabel.camera",
    "Projector": "autolabel.label.project",
    "RayGrid": "autolabel.label.project",
    "RecordingReader": "autolabel.recording.reader",
    "Rig": "autolabel.rig",
    "Rigid": "autolabel.transform",
    "Sampling": "autolabel.stages.sampling",
    "StereoTable": "autolabel.label.views",
    "StraightRows": "autolabel.field.ground",
    "Trajectory": "autolabel.sync.trajectory",
    "View": "autolabel.label.views",
    "ViewCutter": "autolabel.label.views",
    "camera_mount": "autolabel.transform",
    "extract": "autolabel.stages.extract",
    "label_image": "autolabel.label.project",
    "load_camera": "autolabel.camera",
    "load_rig": "autolabel.rig",
    "make_fieldmap": "autolabel.stages.fieldmap",
    "preset": "autolabel.stages.sampling",
    "project_dataset": "autolabel.stages.project",
    "project_image": "autolabel.stages.project",
    "Scene": "autolabel.stages.scene",
    "SceneOptions": "autolabel.stages.scene",
    "row_angle": "autolabel.label.views",
    "run": "autolabel.stages.pipeline",
    "views_dataset": "autolabel.stages.views",
    "split_dataset": "autolabel.stages.split",
    "export_dataset": "autolabel.export",
}
"""Where each public name lives."""

__all__ = [
    "BACKGROUND",
    "CROP",
    "LANE",
    "AutolabelError",
    "CameraModel",
    "Dataset",
    "ExtractOptions",
    "FieldMap",
    "LocalFrame",
    "OcamCamera",
    "PinholeCamera",
    "Projector",
    "RayGrid",
    "RecordingReader",
    "Rig",
    "Rigid",
    "Sampling",
    "Scene",
    "SceneOptions",
    "StereoTable",
    "StraightRows",
    "Trajectory",
    "View",
    "ViewCutter",
    "__version__",
    "camera_mount",
    "export_dataset",
    "extract",
    "label_image",
    "load_camera",
    "load_rig",
    "make_fieldmap",
    "preset",
    "project_dataset",
    "project_image",
    "row_angle",
    "run",
    "split_dataset",
    "views_dataset",
]


def __getattr__(name: str) -> Any:
    """Import a public name from its module on first use (PEP 562)."""
    if name not in _WHERE:
        raise AttributeError(f"module 'autolabel' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
