"""The executors against each other: serial, process and Dask, with 1 and 2 workers.

Writes (with `write_synthetic`, quarter-size rendering upsampled as in bench_e2e) DRIVES
recordings of FRAMES frames each, minutes apart on one field, then in this process:

1. `run` (extract, fieldmap, project, views) into a fresh dataset for serial, process -j 1/2
   and dask -j 1/2 (a LocalCluster of single-threaded worker processes started by `run`):
   frames/s over the whole chain and each stage's wall time. Rounds alternate the order.
2. The overhead per task: `run_tasks` over N no-op tasks on process and dask with 2 workers,
   for two N; the slope is the cost per task, the intercept the start-up (pool or cluster).
3. The driver's merge, on synthetic rows: extract's (FrameSink of per-drive tables into
   frames.parquet, and the row-at-a-time serial path), project's (results into columns,
   frames.parquet rewritten), at the run's frame count and at 100k frames.
4. One long drive (LONG frames): extract alone, serial against process/dask -j 2 split into
   time windows (`--window-s WINDOW`), and the driver's serial part (track and frame plan);
   the Dask session's start (cluster and client) and close.

The stage's per-task work is its serial wall time less the merge measured at its frame count.

    python benchmarks/bench_scale.py [--drives 4] [--frames 15] [--rounds 2] [--workdir DIR]
        [--long 300] [--window 10] [--only long]

`--only long` runs part 4 alone (the long drive is written once into the workdir and reused).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

W, H = 640, 480
STAGES = ("extract", "fieldmap", "project", "views")


def drives(workdir: Path, n: int, frames: int) -> tuple[list[Path], Path]:
    """Return the drives (ROS 1 bags in one folder) and the rig, writing what is missing."""
    from bench_e2e import QuickRenderer

    import autolabel.synth.record as record

    folder = workdir / f"drives-{n}x{frames}"
    folder.mkdir(parents=True, exist_ok=True)
    rig = None
    for i in range(n):
        bag = folder / f"drive{i}.bag"
        root = workdir / f"synth-{frames}-{i}"
        config = record.SynthConfig(
            frames=frames, width=W, height=H, container="ros1", seed=i,
            start_ns=1_700_000_000_000_000_000 + i * 600_000_000_000,
        )  # fmt: skip
        rig = root / "rig.toml"
        if bag.exists():
            continue
        shutil.rmtree(root, ignore_errors=True)
        saved = record.Renderer
        record.Renderer = QuickRenderer  # type: ignore[misc,assignment]
        try:
            rec = record.write_synthetic(root, config)
        finally:
            record.Renderer = saved
        rec.recording.rename(bag)
    assert rig is not None
    return sorted(folder.glob("*.bag")), rig


def chain(bags: list[Path], rig_path: Path, out: Path, kind: str, jobs: int) -> dict[str, Any]:
    """Run the chain once on `kind` with `jobs` workers; return wall time and stage times."""
    from autolabel.rig import load_rig
    from autolabel.stages.executors import use_executor
    from autolabel.stages.pipeline import rig_options, run

    shutil.rmtree(out, ignore_errors=True)
    rig = load_rig(rig_path)
    options = dataclasses.replace(rig_options(rig), jobs=jobs, stages=STAGES)
    stamps = [("start", time.perf_counter())]
    cpu0 = os.times()
    with use_executor(kind):
        result = run(
            rig, bags, out, options, on_stage=lambda n, s: stamps.append((n, time.perf_counter()))
        )
    cpu1 = os.times()  # workers are reaped when their pool or cluster closes: counted here
    cpu = sum(cpu1[i] - cpu0[i] for i in range(4))
    stages = {b[0]: b[1] - a[1] for a, b in itertools.pairwise(stamps)}
    assert result.extract is not None
    wall = stamps[-1][1] - stamps[0][1]
    return {"wall": wall, "cpu": cpu, "stages": stages, "frames": result.extract.frames}


def noop(task: int) -> int:
    return task


def nothing() -> None:
    pass


def per_task(kind: str, n: int) -> float:
    """Return the wall time of `run_tasks` over n no-op tasks on 2 workers of `kind`."""
    from autolabel.stages.executors import use_executor
    from autolabel.stages.runtime import run_tasks

    t = time.perf_counter()
    with use_executor(kind):
        assert sum(1 for _ in run_tasks(list(range(n)), noop, nothing, (), 2)) == n
    return time.perf_counter() - t


def frame_rows(n: int, drive: int = 0) -> list[dict[str, Any]]:
    from autolabel.stages.extract.outputs import FRAME_SCHEMA

    row: dict[str, Any] = {}
    for f in FRAME_SCHEMA:
        kind = str(f.type)
        row[f.name] = 1.5 if kind == "double" else (1 if "int" in kind else "x")
    rows = []
    for i in range(n):
        r = dict(row)
        r["frame_id"], r["recording"], r["index"] = f"drive{drive}-{i:06d}", f"drive{drive}", i
        rows.append(r)
    return rows


def merges(frames: int, workdir: Path, drives: int) -> dict[str, float]:
    """Return the driver's merge times (s) at `frames` frames, on synthetic rows."""
    import pyarrow as pa

    from autolabel.dataset import FRAMES, Dataset, replace_columns
    from autolabel.stages.extract.outputs import FrameSink, frame_table

    per = max(1, frames // drives)
    tables = [frame_table(frame_rows(per, d)) for d in range(drives)]  # what workers return
    out: dict[str, float] = {}
    t = time.perf_counter()
    with FrameSink(workdir / "merge-tables.parquet") as sink:
        for table in tables:
            sink.add_table(table)
    out["extract_tables"] = time.perf_counter() - t
    rows = [r for d in range(drives) for r in frame_rows(per, d)]
    t = time.perf_counter()
    with FrameSink(workdir / "merge-rows.parquet") as sink:
        for r in rows:
            sink.add(r)
    out["extract_rows"] = time.perf_counter() - t
    ds = Dataset(workdir / "merge-ds")
    (workdir / "merge-ds").mkdir(exist_ok=True)
    table = pa.concat_tables(tables)
    ds.write(FRAMES, table)
    results = ((i, (0.5, 0.3, 0.2)) for i in range(table.num_rows))  # what project's tasks yield
    t = time.perf_counter()
    fractions = np.zeros((table.num_rows, 3))
    for index, fr in results:
        fractions[index] = fr
    columns = {k: pa.array(fractions[:, j]) for j, k in enumerate(("b", "c", "l"))}
    columns["mask_path"] = pa.array([f"masks/{i}.png" for i in range(table.num_rows)])
    ds.write(FRAMES, replace_columns(ds.read(FRAMES), columns))
    out["project"] = time.perf_counter() - t
    return out


def long_extract(
    bag: Path, rig_path: Path, out: Path, kind: str, jobs: int, window: float
) -> float:
    """Return the wall time of extract alone on one drive, split into windows when it can."""
    from autolabel.rig import load_rig
    from autolabel.stages.executors import use_executor
    from autolabel.stages.extract.stage import extract

    shutil.rmtree(out, ignore_errors=True)
    rig = load_rig(rig_path)
    t = time.perf_counter()
    with use_executor(kind):
        extract([bag], out, rig, jobs=jobs, window_s=window)
    return time.perf_counter() - t


def plan_time(bag: Path, rig_path: Path, workdir: Path, window: float) -> float:
    """Return the driver's serial part of a windowed extract: the track and the frame plan."""
    from autolabel.dataset import Dataset
    from autolabel.recording.reader import group_recordings
    from autolabel.rig import load_rig
    from autolabel.stages.extract import windows
    from autolabel.stages.extract.stage import ExtractOptions, _local_frame_maker

    rig = load_rig(rig_path)
    (rec,) = group_recordings([bag])
    frame, make = _local_frame_maker(ExtractOptions())
    (workdir / "plan").mkdir(exist_ok=True)
    t = time.perf_counter()
    plan, _ = windows.plan(
        rec, Dataset(workdir / "plan"), rig, rig.gnss, ExtractOptions(), frame, make, None, window
    )
    assert plan is not None
    return time.perf_counter() - t


def track_time(bag: Path, rig_path: Path, workdir: Path) -> float:
    """Return the track part of the driver's serial part: the drive's GNSS read alone."""
    from autolabel.dataset import Dataset
    from autolabel.recording.reader import group_recordings
    from autolabel.rig import load_rig
    from autolabel.stages.extract import drive
    from autolabel.stages.extract.stage import ExtractOptions, _local_frame_maker

    rig = load_rig(rig_path)
    recs = group_recordings([bag])
    _, make = _local_frame_maker(ExtractOptions())
    t = time.perf_counter()
    frame = drive.local_frame(
        recs, Dataset(workdir / "plan"), rig, rig.gnss, ExtractOptions(), make, None
    )
    assert frame is not None
    return time.perf_counter() - t


def session_times() -> tuple[float, float]:
    """Return (start, close) of a Dask session of 2 local workers, seconds."""
    from autolabel.stages.executors import _SESSION, use_executor

    with use_executor("dask"):
        session = _SESSION.get()
        assert session is not None
        t = time.perf_counter()
        session.start(2, None)
        session.connected()
        start = time.perf_counter() - t
        t = time.perf_counter()
    return start, time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", type=int, default=4)
    parser.add_argument("--frames", type=int, default=15, help="frames per drive")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--long", type=int, default=300, help="frames of the long drive")
    parser.add_argument("--window", type=float, default=10.0, help="window of the long drive, s")
    parser.add_argument("--only", choices=["long"], default=None, help="run part 4 alone")
    args = parser.parse_args()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="bench_scale-"))
    workdir.mkdir(parents=True, exist_ok=True)
    print(f"machine: {os.cpu_count()} cores; load {os.getloadavg()[0]:.2f} at start", flush=True)
    if args.only != "long":
        executors(args, workdir)
    long_drive(args, workdir)
    print(f"\nload {os.getloadavg()[0]:.2f} at the end; work in {workdir}")


def executors(args: argparse.Namespace, workdir: Path) -> None:
    """Print parts 1-3: the chain on every executor, the overhead per task, the merge."""
    t = time.perf_counter()
    bags, rig = drives(workdir, args.drives, args.frames)
    print(f"{len(bags)} drives x {args.frames} frames {W}x{H} ({time.perf_counter() - t:.0f} s)")

    configs = [("serial", 1), ("process", 1), ("process", 2), ("dask", 1), ("dask", 2)]
    runs: dict[tuple[str, int], list[dict[str, Any]]] = {c: [] for c in configs}
    for r in range(args.rounds):
        for kind, jobs in configs if r % 2 == 0 else configs[::-1]:
            runs[(kind, jobs)].append(chain(bags, rig, workdir / "ds", kind, jobs))
    print(f"\n1. run ({', '.join(STAGES)}), best of {args.rounds}; wall seconds")
    head = f"{'executor':<12}{'frames/s':>9}{'wall':>8}{'cpu':>8}"
    print(head + "".join(f"{s:>10}" for s in STAGES))
    for (kind, jobs), results in runs.items():
        best = min(results, key=lambda x: x["wall"])
        stages = "".join(f"{best['stages'].get(s, 0):>10.2f}" for s in STAGES)
        label = f"{kind} -j{jobs}"
        rate = best["frames"] / best["wall"]
        print(f"{label:<12}{rate:>9.2f}{best['wall']:>8.2f}{best['cpu']:>8.2f}{stages}")
    frames = runs[("serial", 1)][0]["frames"]

    print("\n2. overhead per task, 2 workers (no-op tasks); seconds")
    small, large = 200, 2000
    for kind in ("process", "dask"):
        a = min(per_task(kind, small) for _ in range(2))
        b = min(per_task(kind, large) for _ in range(2))
        slope = (b - a) / (large - small)
        print(f"{kind:<8} {small} tasks {a:6.2f}  {large} tasks {b:6.2f}  "
              f"per task {slope * 1e3:.3f} ms  start-up {a - slope * small:.2f}")  # fmt: skip

    print("\n3. driver merge on synthetic rows; seconds")
    serial = min(runs[("serial", 1)], key=lambda x: x["wall"])["stages"]
    for n in (frames, 100_000):
        m = merges(n, workdir, args.drives if n == frames else 100)
        tables, rows, project = m["extract_tables"], m["extract_rows"], m["project"]
        print(f"{n:>7} frames: extract (worker tables) {tables:.3f}, extract "
              f"(rows, serial path) {rows:.3f}, project {project:.3f}")  # fmt: skip
        if n == frames:
            for stage, key in (("extract", "extract_tables"), ("project", "project")):
                work = serial.get(stage, 0.0) - m[key]
                print(f"         {stage}: per-task work {work:.2f} s "
                      f"({work / frames * 1e3:.1f} ms a frame), merge {m[key]:.3f} s")  # fmt: skip


def long_drive(args: argparse.Namespace, workdir: Path) -> None:
    """Print part 4: one long drive, extract alone, serial against windows on 2 workers."""
    print(f"\n4. one long drive of {args.long} frames, extract alone, windows of {args.window} s")
    (bag,), long_rig = drives(workdir, 1, args.long)
    times: dict[str, list[float]] = {"serial": [], "process": [], "dask": []}
    for r in range(args.rounds):
        for kind in ("serial", "process", "dask") if r % 2 == 0 else ("dask", "process", "serial"):
            jobs = 1 if kind == "serial" else 2
            times[kind].append(
                long_extract(bag, long_rig, workdir / "long-ds", kind, jobs, args.window)
            )
    serial_s = min(times["serial"])
    for kind, ts in times.items():
        best = min(ts)
        print(f"{kind:<8} -j{1 if kind == 'serial' else 2}  {best:6.2f} s  "
              f"{args.long / best:6.1f} frames/s  x{serial_s / best:.2f} of serial  "
              f"(mean {sum(ts) / len(ts):.2f} s)")  # fmt: skip
    plan = min(plan_time(bag, long_rig, workdir, args.window) for _ in range(args.rounds))
    track = min(track_time(bag, long_rig, workdir) for _ in range(args.rounds))
    print(
        f"driver's serial part (track + frame plan): {plan:.2f} s, of which the track {track:.2f} s"
    )
    starts = [session_times() for _ in range(args.rounds)]
    start, close = min(s for s, _ in starts), min(c for _, c in starts)
    print(f"dask session of 2 workers: start {start:.2f} s (cluster and client), "
          f"close {close:.2f} s")  # fmt: skip


if __name__ == "__main__":
    main()
