"""What a refinement records: the given and the refined pose, the scores and the status."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from autolabel.refine.cues import Cue
from autolabel.refine.search import PoseFit


def refine_record(
    given: tuple[float, float], refined: tuple[float, float], fit: PoseFit, cue: Cue
) -> dict[str, Any]:
    """Return the JSON record of one image's refinement (`MASK.json`).

    Args:
        given: (lateral offset m, yaw rad) the image was given.
        refined: The refined (lateral offset m, yaw rad) its mask was made from.
        fit: The search's result.
        cue: The evidence it used.
    """

    def pose(p: tuple[float, float]) -> dict[str, float]:
        return {"lateral_offset_m": round(p[0], 5), "yaw_deg": round(math.degrees(p[1]), 4)}

    return {
        "given": pose(given),
        "refined": pose(refined),
        "score_before": round(fit.score_before, 5),
        "score_after": round(fit.score_after, 5),
        "separation": round(fit.separation, 4),
        "status": fit.status,
        "cue": str(cue),
    }


def refine_summary(path: str | Path) -> str:
    """Return a one-line summary of a `MASK.json` refinement record."""
    r = json.loads(Path(path).read_text(encoding="utf-8"))
    g, f = r["given"], r["refined"]
    return (
        f"{r['status']}: lateral {g['lateral_offset_m']:+.3f} -> {f['lateral_offset_m']:+.3f} m, "
        f"yaw {g['yaw_deg']:+.2f} -> {f['yaw_deg']:+.2f} deg, agreement "
        f"{r['score_before']:.3f} -> {r['score_after']:.3f} ({r['cue']}, separation "
        f"{r['separation']:.2f}) -> {path}"
    )
