"""The extract stage: recordings in, frames with synchronised base poses out."""

from autolabel.stages.extract.stage import NO_HEADING, STAGE, ExtractOptions, ExtractResult, extract

__all__ = ["NO_HEADING", "STAGE", "ExtractOptions", "ExtractResult", "extract"]
