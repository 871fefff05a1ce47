"""autolabel: robot-supervised crop-row labels from field-robot recordings."""

from autolabel.errors import AutolabelError
from autolabel.rig import Rig, load_rig
from autolabel.transform import Rigid

__version__ = "0.1.0"

__all__ = ["AutolabelError", "Rig", "Rigid", "__version__", "load_rig"]
