"""The demo: a synthetic field recording, the whole pipeline on it, and a score against truth.

`run_demo(out, config)` writes the recording into OUT (or reuses the one a previous run with
the same configuration left there), runs `autolabel.stages.pipeline.run` on it with the options of
its rig's `[pipeline]` table into `OUT/dataset`, and scores the dataset against the truth.
Every step resumes, so an interrupted demo finishes where it stopped.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autolabel.rig import load_rig
from autolabel.stages.pipeline import PipelineResult, Progress, rig_options, run
from autolabel.synth.record import SynthConfig, SynthRecording, existing_synthetic, write_synthetic
from autolabel.synth.score import Score, score

DATASET = "dataset"


@dataclass
class DemoResult:
    """What the demo made, and how good the labels are."""

    recording: SynthRecording
    reused_recording: bool
    pipeline: PipelineResult
    score: Score


def run_demo(
    out: str | Path,
    config: SynthConfig | None = None,
    *,
    jobs: int = 1,
    video: str | None = "drive.mp4",
    command_line: str | None = None,
    progress: Progress | None = None,
    on_stage: Callable[[str, Any], None] | None = None,
) -> DemoResult:
    """Synthesise a recording in `out`, turn it into `out/dataset`, and score the labels.

    Args:
        out: The demo folder.
        config: The synthetic recording; the defaults are the demo's.
        jobs: Worker processes rendering the recording and running the project and views
            stages.
        video: Video of the drive to write in the dataset (None: none).
        command_line: Recorded in the dataset's manifest.
        progress: Progress bar factory (`autolabel.stages.pipeline.Progress`); the synthesis is its
            stage "synthesise".
        on_stage: Called with (stage name, summary) as each step finishes.
    """
    config = config or SynthConfig()
    root = Path(out)
    done = on_stage or (lambda name, summary: None)
    rec = existing_synthetic(root, config)
    reused = rec is not None
    if rec is None:
        if progress is None:
            rec = write_synthetic(root, config, jobs=jobs)
        else:
            with progress("synthesise", config.frames) as advance:
                rec = write_synthetic(root, config, advance, jobs=jobs)
    done("synthesise", rec)
    rig = load_rig(rec.rig)
    options = rig_options(rig)
    if video:
        stage = {**options.stage, "preview": {**options.of("preview"), "video": video}}
        options = dataclasses.replace(options, stage=stage)
    options = dataclasses.replace(options, jobs=jobs)
    result = run(
        rig,
        [rec.recording],
        root / DATASET,
        options,
        command_line=command_line,
        progress=progress,
        on_stage=on_stage,
    )
    quality = score(root / DATASET, rec.truth, view_masks=True)
    done("score", quality)
    return DemoResult(rec, reused, result, quality)
