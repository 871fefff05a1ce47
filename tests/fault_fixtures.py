"""A small synthetic recording, the stage commands over it, and a dataset comparison.

Shared by the fault suite (tests/test_faults.py) and the stage-graph property test. Commands
run as real processes (`python -m autolabel ...`) in a case folder with the dataset at `ds`,
so every stored command line and relative path is the same in every copy of a dataset.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from autolabel.dataset import read_png
from autolabel.synth.record import SynthConfig, SynthRecording, write_synthetic
from autolabel.synth.scene import FieldScene

SIZE = (320, 200)
FRAMES = 6
CHAIN = ("extract", "fieldmap", "project", "views")
RUN_COUNTS = frozenset({"projected", "reused", "reused_frames"})
"""The counts of a stage's manifest entry that describe the run that completed it (what it
wrote and what it found done), documented in docs/dataset.md as differing after a resume; the
manifest holds no timestamps or durations."""


def write_recording(root: Path) -> SynthRecording:
    config = SynthConfig(
        frames=FRAMES, width=SIZE[0], height=SIZE[1], scene=FieldScene(rows=4), seed=16
    )
    rec = write_synthetic(root, config)
    (root / "options.toml").write_text('[pipeline.views]\nsize = "80x60"\n')
    return rec


def stage_args(rec: SynthRecording, stage: str) -> list[str]:
    """The arguments of one stage's command on the dataset `ds` (cwd: the case folder)."""
    r = rec.root.resolve()
    return {
        "extract": ["extract", str(r / "recording"), "-o", "ds", "--rig", str(r / "rig.toml")],
        "fieldmap": [
            "fieldmap",
            str(r / "centreline.csv"),
            "--dataset",
            "ds",
            "-o",
            "ds/field.geojson",
        ],
        "project": ["project", "ds", "--geometry", "map", "--attitude", "--overlay", "-j", "1"],
        "views": ["views", "ds", "--preset", "ranges-60", "--size", "80x60", "-j", "1"],
        "run": [
            "run",
            str(r / "rig.toml"),
            str(r / "recording"),
            "-o",
            "ds",
            "--options",
            str(r / "options.toml"),
            "-j",
            "1",
        ],
    }[stage]


def autolabel(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "autolabel", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        check=False,
    )


def killed(args: list[str], cwd: Path, after: str, delay: float) -> bool:
    """Run the command, SIGKILL it `delay` s after stderr shows the line `after`.

    Returns True when the kill hit a running process (False: it had finished, or never
    printed `after`).
    """
    proc = subprocess.Popen(
        [sys.executable, "-m", "autolabel", *args],
        cwd=cwd,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    assert proc.stderr is not None
    while after not in (line := proc.stderr.readline()):
        if not line:
            proc.wait()
            return False
    time.sleep(delay)
    hit = proc.poll() is None
    if hit:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    return hit


def killed_once_incomplete(args: list[str], cwd: Path, stage: str) -> bool:
    """Run the command; SIGKILL it as soon as dataset.json marks `stage` incomplete.

    Returns True when the kill landed there (the stage had begun its work, not finished it).
    """
    manifest = cwd / "ds" / "dataset.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "autolabel", *args],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    hit = False
    while proc.poll() is None and not hit:
        with contextlib.suppress(OSError, ValueError):  # written atomically: whole or old
            entry = json.loads(manifest.read_text()).get("stages", {}).get(stage)
            hit = entry is not None and entry["complete"] is False
        if hit:
            os.killpg(proc.pid, signal.SIGKILL)
        time.sleep(0.002)
    proc.wait()
    return hit


def started(cmd: list[str], until: str) -> subprocess.Popen[str]:
    """Start `cmd` in a process group of its own, SIGINT at its default action as a terminal
    gives it (whatever this process ignores); return once a stderr line has shown `until`."""
    proc = subprocess.Popen(
        cmd,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stderr is not None
    seen = ""
    while until not in seen:
        line = proc.stderr.readline()
        assert line, f"the command ended before printing {until!r}: {seen}"
        seen += line
    return proc


def children(pid: int) -> list[int]:
    """The pids of a process's children (`ps`)."""
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def snapshot(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, copy_function=shutil.copy2, symlinks=True)
    return dst


def temporaries(root: Path) -> list[Path]:
    """Files and folders of autolabel's temporary naming (`.<name>.<random>.tmp`, `.partial`)."""
    return [
        p
        for p in root.rglob(".*")
        if (p.name.endswith(".tmp") and p.name.startswith(".")) or p.name == ".partial"
    ]


def manifest(path: Path) -> dict[str, object]:
    """The manifest, its run counts (RUN_COUNTS) left out and NaN comparable."""
    data = json.loads(path.read_text())
    for entry in (data.get("stages") or {}).values():
        for key in RUN_COUNTS & set(entry.get("counts") or {}):
            del entry["counts"][key]
    out = _plain(data)
    assert isinstance(out, dict)
    return out


def _plain(value: object) -> object:
    """Rows and manifests with NaN made comparable (NaN == NaN here)."""
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def dataset_differences(got: Path, want: Path) -> list[str]:
    """What differs between two dataset folders: tables row by row, PNGs by pixels, else bytes."""
    names = {p.relative_to(got).as_posix() for p in got.rglob("*") if p.is_file()}
    wanted = {p.relative_to(want).as_posix() for p in want.rglob("*") if p.is_file()}
    out = [f"missing {n}" for n in sorted(wanted - names)]
    out += [f"extra {n}" for n in sorted(names - wanted)]
    for name in sorted(names & wanted):
        diff = file_difference(got / name, want / name)
        if diff:
            out.append(f"{name}: {diff}")
    return out


def table_rows(path: Path, columns: list[str] | None = None) -> list[object]:
    rows = _plain(pq.read_table(path, columns=columns).to_pylist())
    assert isinstance(rows, list)
    return rows


def file_difference(a: Path, b: Path) -> str | None:
    """How two files of a dataset differ (None: they do not), read as their kind is read."""
    if a.suffix == ".parquet":
        sa, sb = pq.read_schema(a), pq.read_schema(b)
        if sa != sb:
            return f"schema {sa} != {sb}"
        ra, rb = table_rows(a), table_rows(b)
        if len(ra) != len(rb):
            return f"{len(ra)} rows != {len(rb)}"
        bad = [i for i, (x, y) in enumerate(zip(ra, rb, strict=True)) if x != y]
        return f"row {bad[0]} {ra[bad[0]]} != {rb[bad[0]]}" if bad else None
    if a.suffix == ".png":
        ia, ib = read_png(a), read_png(b)
        return None if ia.shape == ib.shape and np.array_equal(ia, ib) else "pixels differ"
    if a.name == "dataset.json":
        ja, jb = manifest(a), manifest(b)
        return None if ja == jb else _json_diff(ja, jb)
    return None if a.read_bytes() == b.read_bytes() else "bytes differ"


def _json_diff(a: object, b: object, at: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _json_diff(a.get(k), b.get(k), f"{at}.{k}")
    return f"{at or '.'}: {a!r} != {b!r}"[:400]
