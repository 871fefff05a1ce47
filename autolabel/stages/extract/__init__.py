"""The extract stage: recordings in, frames with synchronised base poses out."""

from autolabel.stages.extract.options import NO_HEADING, ExtractOptions
from autolabel.stages.extract.stage import STAGE, ExtractResult, extract

__all__ = ["NO_HEADING", "STAGE", "ExtractOptions", "ExtractResult", "extract"]
