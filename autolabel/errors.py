"""Errors for user mistakes: each names the file, key or topic and what to do.

The CLI turns any `AutolabelError` into one line on stderr and exit code 1 (3 when an OS
error of the machine, such as a full disk, is its cause; docs/cli.md). Any other
exception is a bug and keeps its traceback.
"""


class AutolabelError(Exception):
    """Base of every error caused by input the user can fix."""


class RigError(AutolabelError):
    """The rig file is missing, malformed or inconsistent."""


class CameraError(AutolabelError):
    """A camera calibration is missing, malformed or cannot be used."""


class BagError(AutolabelError):
    """A recording cannot be read, or lacks a topic that is needed."""


class SyncError(AutolabelError):
    """Poses cannot be synchronised to frames (no overlap, no heading, bad clocks)."""


class PoseCheckError(SyncError):
    """A pose source fails a plausibility check (heading vs track, tilt, clocks)."""


class FieldMapError(AutolabelError):
    """A surveyed field is malformed, or does not fit the recording."""


class ProjectError(AutolabelError):
    """Masks cannot be projected (bad geometry, size mismatch, missing inputs)."""


class ViewError(AutolabelError):
    """Virtual views cannot be cut (bad field of view, size or sampling)."""


class DatasetError(AutolabelError):
    """A dataset folder is missing, incomplete, or would be overwritten."""


class GeoError(AutolabelError):
    """A coordinate reference system is unknown or unusable."""


class ExtractError(AutolabelError):
    """An extract option is out of range."""


class EvalError(AutolabelError):
    """A dataset cannot be scored against a truth folder."""


class PreviewError(AutolabelError):
    """A preview cannot be made (nothing to show, or an output format OpenCV cannot write)."""


class CorruptFrame(BagError):
    """One image message cannot be decoded (skipped and counted by the extract stage)."""


class UnsupportedEncoding(BagError):
    """An image encoding autolabel cannot turn into a camera image."""


class PipelineError(AutolabelError):
    """The pipeline options are malformed (unknown stage or option, wrong type)."""


class SynthError(AutolabelError):
    """A synthetic recording cannot be written (bad option, or the output exists)."""


class EvaluateError(AutolabelError):
    """Labels or predictions cannot be scored (unknown format, wrong size, unknown class)."""


class ExecutorError(AutolabelError):
    """The executor cannot run: an unknown name, Dask missing, or a scheduler out of reach."""


class RefineError(AutolabelError):
    """Image evidence cannot refine a pose or calibrate a mount (bad cue, weak evidence)."""


class SplitError(AutolabelError):
    """A dataset cannot be split (bad fractions or mode, no row pose, other parameters)."""


class ExportError(AutolabelError):
    """A dataset cannot be exported (unknown format, output exists, a missing extra)."""
