"""Project and views as one pass per frame, for `run` when it asks for both.

`label_dataset` plans both stages as they plan themselves (`plan_project`, `plan_views`: the
same parameters, checks, resume and invalidation), then runs one task per frame on the
current executor: one worker start and one set of camera tables for both stages, the frame's
image decoded at most once (for its overlay and its views) and its ground computed once when
the two stages label it alike. Each stage's per-frame function does its own part
(`project_frame`, `view_frame`), and each stage writes its table and its manifest record as
it does alone, so the dataset is the one the two stages would have made one after the other,
and a later `autolabel project` or `views` finds its stage complete. A stage already complete
is left out of the pass; a pass cut short resumes like the stages: finished files are kept.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from autolabel.dataset import read_png
from autolabel.field.ground import Ground
from autolabel.stages import project, views
from autolabel.stages.project import ProjectPlan, ProjectResult, plan_project, project_frame
from autolabel.stages.runtime import ground_for, run_tasks
from autolabel.stages.views import ViewsPlan, ViewsResult, plan_views, view_frame

GROUND_PARAMS = ("field", "field_sha256", "geometry", "extent_m", "attitude", "window_m", "ground")
"""The parameters `ground_for` and the field map depend on: equal, the stages share a ground."""


class LabelTask(NamedTuple):
    """One frame's work in both stages (None: the stage has none for this frame)."""

    image: Path
    project: project.Task | None
    views: views.FrameTask | None


Done = tuple[project.Done | None, list[dict[str, Any]] | None]
"""A frame's project result (row, fractions, boundary record) and its views' rows."""

_WORKER: dict[str, Any] = {}


def _init(
    project_args: tuple[Any, ...] | None, views_args: tuple[Any, ...] | None, shared: bool
) -> None:
    if project_args is not None:
        project.init_worker(*project_args)
    if views_args is not None:
        views.init_worker(*views_args)
    # With a shared ground: the field map and the parameters it is computed from
    _WORKER["ground"] = (project_args[3], project_args[4]) if shared and project_args else None


def _run(task: LabelTask) -> Done:
    decoded: list[NDArray[Any]] = []

    def image() -> NDArray[Any]:
        if not decoded:
            decoded.append(read_png(task.image))
        return decoded[0]

    ground: Ground | None = None
    p, v = task.project, task.views
    shared = _WORKER["ground"]
    # The same pose to the last bit (views recompute refined poses from the table's columns)
    same = p is not None and v is not None and v.pose is not None and tuple(v.pose) == p.pose
    if shared is not None and same and p is not None and not p.reuse:
        ground = ground_for(shared[0], p.pose, shared[1])
    done_p = project_frame(p, ground, image) if p is not None else None
    done_v = view_frame(v, ground, image) if v is not None else None
    return done_p, done_v


def label_dataset(
    dataset: str | Path,
    project_options: dict[str, Any],
    views_options: dict[str, Any],
    *,
    jobs: int = 1,
    advance: Callable[[int], None] | None = None,
    overwrite: bool = False,
) -> tuple[ProjectResult, ViewsResult]:
    """Run the project and views stages over a dataset as one pass per frame.

    Args:
        dataset: The dataset folder.
        project_options: `project_dataset`'s keyword arguments (but jobs, advance, overwrite).
        views_options: `views_dataset`'s keyword arguments (but jobs, advance, overwrite).
        jobs: Worker processes.
        advance: Progress callback, one unit per frame.
        overwrite: Let either stage redo work done with other parameters.

    Returns:
        Each stage's counts, as each records them in dataset.json.
    """
    step = advance or (lambda n: None)
    pplan = plan_project(dataset, jobs=jobs, overwrite=overwrite, **project_options)
    frames = None if isinstance(pplan, ProjectResult) else pplan.planned_table()
    vplan = plan_views(dataset, overwrite=overwrite, frames=frames, **views_options)
    if isinstance(pplan, ProjectResult) and isinstance(vplan, ViewsResult):
        step(pplan.frames)
        return pplan, vplan
    todo_p = pplan if isinstance(pplan, ProjectPlan) else None
    todo_v = vplan if isinstance(vplan, ViewsPlan) else None
    ptasks = {t.row: t for t in todo_p.tasks} if todo_p else {}
    vtasks = {t.row: t for t in todo_v.tasks} if todo_v else {}
    tasks = [
        LabelTask((ptasks.get(i) or vtasks[i]).image, ptasks.get(i), vtasks.get(i))
        for i in sorted(ptasks.keys() | vtasks.keys())
    ]
    pargs = todo_p.initargs if todo_p else None
    vargs = todo_v.initargs if todo_v else None
    shared = False
    if todo_p and todo_v:
        shared = all(todo_p.params.get(k) == todo_v.params.get(k) for k in GROUND_PARAMS)
        if shared and vargs is not None and vargs[4] is not None:  # one map, pickled once
            vargs = (*vargs[:4], todo_p.initargs[3], *vargs[5:])

    def prepare() -> None:  # the camera tables, while the workers start
        for plan in (todo_p, todo_v):
            if plan is not None:
                plan.prepare(jobs)

    if todo_p is not None:
        root, n = todo_p.ds.root, todo_p.table.num_rows
    elif todo_v is not None:
        root, n = todo_v.ds.root, todo_v.table.num_rows
    step(n - len(tasks))
    fractions = np.full((n, 3), np.nan)
    records: list[dict[str, Any] | None] = [None] * n
    rows: list[dict[str, Any]] = []
    initargs = (pargs, vargs, shared)
    for done_p, done_v in run_tasks(tasks, _run, _init, initargs, jobs, root, prepare):
        if done_p is not None:
            fractions[done_p[0]] = done_p[1]
            records[done_p[0]] = done_p[2]
        if done_v is not None:
            rows += done_v
        step(1)
    presult = pplan.finish(fractions, records) if isinstance(pplan, ProjectPlan) else pplan
    vresult = vplan.finish(rows) if isinstance(vplan, ViewsPlan) else vplan
    return presult, vresult
