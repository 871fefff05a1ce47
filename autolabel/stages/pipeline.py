"""The whole chain in one call: extract -> fieldmap -> project -> views -> preview.

`run(rig, recordings, out, options)` calls each stage's library function in turn on one
dataset folder. Every stage resumes by itself (work already done with the same parameters is
kept), so running the chain again after an interruption finishes only what is missing. The
options (a `[pipeline]` table of the rig or of a separate TOML file) are described and
checked in `autolabel.stages.options`.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autolabel.dataset import FRAMES, VIEWS, Dataset
from autolabel.errors import PipelineError
from autolabel.field.fieldmap import DEFAULT_WINDOW
from autolabel.field.geometry import Geometry
from autolabel.refine.boundary import Boundary
from autolabel.rig import Rig
from autolabel.stages.executors import use_executor
from autolabel.stages.extract import ExtractOptions, ExtractResult, extract
from autolabel.stages.extract.windows import DEFAULT_WINDOW_S
from autolabel.stages.fieldmap import FieldMapResult, make_fieldmap
from autolabel.stages.label_pass import label_dataset
from autolabel.stages.options import (
    PROJECT_CLI_ONLY,
    STAGES,
    PipelineOptions,
    load_options,
    option_names,
    parse_options,
    project_boundary,
    project_refine,
    rig_options,
)
from autolabel.stages.preview import write_contact_sheet
from autolabel.stages.project import ProjectResult, project_dataset
from autolabel.stages.runtime import default_geometry
from autolabel.stages.sampling import Sampling, preset
from autolabel.stages.scene import SCENE_OPTIONS, SceneOptions
from autolabel.stages.video import write_video
from autolabel.stages.views import ViewsResult, views_dataset

__all__ = [
    "STAGES",
    "PipelineError",
    "PipelineOptions",
    "PipelineResult",
    "Progress",
    "load_options",
    "option_names",
    "parse_options",
    "rig_options",
    "run",
]
FIELD_MAP = "field.geojson"
FIELD_PLOT = "field.png"
CONTACT_SHEET = "contact_sheet.png"

Advance = Callable[[int], None]
Progress = Callable[[str, int | None], contextlib.AbstractContextManager[Advance]]
"""A progress factory: (stage name, total units or None) -> a context yielding `advance`."""


@dataclass(frozen=True)
class PreviewResult:
    """What the preview step wrote: the contact sheet, and the video with its frame count."""

    contact_sheet: Path
    video: Path | None = None
    frames: int = 0


StageResult = ExtractResult | FieldMapResult | ProjectResult | ViewsResult | PreviewResult
"""What one stage of `run` returns (and `on_stage` receives)."""


@dataclass
class PipelineResult:
    """What `run` did: each stage's result (None where it did not run), and the outputs."""

    dataset: Path
    extract: ExtractResult | None = None
    fieldmap: FieldMapResult | None = None
    project: ProjectResult | None = None
    views: ViewsResult | None = None
    preview: PreviewResult | None = None
    outputs: dict[str, Path] = field(default_factory=dict)


@contextlib.contextmanager
def _no_progress(name: str, total: int | None) -> Iterator[Advance]:
    def advance(n: int = 1) -> None:
        pass

    yield advance


def _newer(preview: Path, ds: Dataset) -> bool:
    """Return whether a preview file is newer than the tables it shows (frames, views).

    Every stage that changes a mask or a view rewrites its table when it ends, so an older
    table means the preview still shows the dataset as it is.
    """
    if not preview.is_file():
        return False
    made = preview.stat().st_mtime_ns
    shown = [ds.path(name) for name in (FRAMES, VIEWS)]
    return all(not p.exists() or p.stat().st_mtime_ns <= made for p in shown)


def run(
    rig: Rig,
    recordings: Sequence[str | Path],
    out: str | Path,
    options: PipelineOptions | None = None,
    *,
    overwrite: bool = False,
    command_line: str | None = None,
    progress: Progress | None = None,
    on_stage: Callable[[str, StageResult], None] | None = None,
) -> PipelineResult:
    """Run the chain of stages on recordings into the dataset folder `out`.

    Args:
        rig: The robot (`load_rig`).
        recordings: Recording paths, as for `autolabel extract`.
        out: The dataset folder.
        options: Stages, survey and per-stage options; default `rig_options(rig)`.
        overwrite: Let the stages replace work done with other parameters.
        command_line: Recorded in the manifest by the extract stage.
        progress: Progress bar factory (see `Progress`); none by default.
        on_stage: Called with (stage name, summary) when a stage finishes.

    Raises:
        AutolabelError: from any stage, naming the file, topic or option to fix.
    """
    options = options or rig_options(rig)
    bar = progress or _no_progress
    done = on_stage or (lambda name, summary: None)
    root = Path(out)
    jobs = options.jobs or 1
    kind = options.executor or ("dask" if options.scheduler else "process")
    with use_executor(kind, options.scheduler):
        return _run(rig, recordings, root, options, jobs, overwrite, command_line, bar, done)


def _run(
    rig: Rig,
    recordings: Sequence[str | Path],
    root: Path,
    options: PipelineOptions,
    jobs: int,
    overwrite: bool,
    command_line: str | None,
    bar: Progress,
    done: Callable[[str, StageResult], None],
) -> PipelineResult:
    """Run the chosen stages in order (`run` without the executor's set-up)."""
    result = PipelineResult(root)
    survey = options.field
    if "extract" in options.stages:
        eo = options.of("extract")
        window_s = eo.pop("window_s", DEFAULT_WINDOW_S)
        opts = ExtractOptions(field=str(survey) if survey else None, **eo)
        with bar("extract", None) as advance:
            result.extract = extract(
                recordings,
                root,
                rig,
                opts,
                overwrite=overwrite,
                command_line=command_line,
                advance=advance,
                jobs=jobs,
                window_s=window_s,
            )
        done("extract", result.extract)
    if "fieldmap" in options.stages:
        fo = options.of("fieldmap")
        plot = root / FIELD_PLOT if fo.pop("plot", True) else None
        window = fo.pop("window", DEFAULT_WINDOW)
        with bar("fieldmap", 5) as advance:
            result.fieldmap = make_fieldmap(
                survey,
                root / FIELD_MAP,
                dataset=root,
                from_track=None if survey else root,
                geometry=Geometry(**fo),
                rig=rig.field,
                window=window,
                plot=plot,
                advance=advance,
                overwrite=overwrite,
            )
        result.outputs["field"] = root / FIELD_MAP
        if plot:
            result.outputs["field_plot"] = plot
        done("fieldmap", result.fieldmap)
    n_frames = Dataset(root).frame_count()
    both = "project" in options.stages and "views" in options.stages
    if both:  # one pass per frame (stages.label_pass), the same outputs
        with bar("project+views", n_frames) as advance:
            result.project, result.views = label_dataset(
                root,
                _project_options(options, root),
                _views_options(options),
                jobs=jobs,
                advance=advance,
                overwrite=overwrite,
            )
    elif "project" in options.stages:
        with bar("project", n_frames) as advance:
            result.project = project_dataset(
                root,
                jobs=jobs,
                advance=advance,
                overwrite=overwrite,
                **_project_options(options, root),
            )
    if result.project is not None:
        result.outputs["masks"] = root / "masks"
        done("project", result.project)
    if "views" in options.stages and not both:
        with bar("views", n_frames) as advance:
            result.views = views_dataset(
                root, jobs=jobs, advance=advance, overwrite=overwrite, **_views_options(options)
            )
    if result.views is not None:
        result.outputs["views"] = root / "views"
        done("views", result.views)
    if "preview" in options.stages:
        po = options.of("preview")
        video, fps = po.pop("video", None), po.pop("fps", 5.0)
        ds = Dataset(root)
        wanted = json.loads(json.dumps({"sheet": po, "video": video, "fps": fps}, default=str))
        made = ds.manifest().get("preview") or {}
        same = made.get("options") == wanted
        sheet = root / CONTACT_SHEET
        if not (same and _newer(sheet, ds)):
            write_contact_sheet(root, sheet, **po)
        result.outputs["contact_sheet"] = sheet
        result.preview = PreviewResult(sheet)
        frames = made.get("video_frames")
        if video:
            if not (same and frames is not None and _newer(root / video, ds)):
                with bar("video", n_frames) as advance:
                    frames = write_video(root, root / video, fps=fps, advance=advance)
            result.outputs["video"] = root / video
            result.preview = PreviewResult(sheet, root / video, frames)
        if not same or made.get("video_frames") != frames:
            ds.update_manifest(preview={"options": wanted, "video_frames": frames})
        done("preview", result.preview)
    return result


def _project_options(options: PipelineOptions, root: Path) -> dict[str, Any]:
    """Return `project_dataset`'s keyword arguments from the pipeline's options."""
    po = options.of("project")
    refine, band = project_refine(po)
    boundary = project_boundary(po) or Boundary()
    for k in PROJECT_CLI_ONLY:
        po.pop(k, None)
    # The table says it all: what it leaves out is the default, not the last run's
    po.setdefault("attitude", False)
    po.setdefault("geometry", default_geometry(Dataset(root), field_given=False))
    po.setdefault("far_field", "background")
    scene = SceneOptions(**{k: po.pop(k) for k in SCENE_OPTIONS if k in po})
    return {
        "scene": scene,
        "refine": refine or False,
        "ignore_band": band or False,
        "boundary": boundary,
        **po,
    }


def _views_options(options: PipelineOptions) -> dict[str, Any]:
    """Return `views_dataset`'s keyword arguments from the pipeline's options."""
    vo = options.of("views")
    name, exact = vo.pop("preset", None), vo.pop("exact", False)
    scene = SceneOptions(**{k: vo.pop(k) for k in SCENE_OPTIONS if k in vo})
    sampling = preset(name, **vo) if name else Sampling(**vo)
    return {"sampling": sampling, "scene": scene, "exact": exact}
