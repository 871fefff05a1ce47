"""SIGKILL at random points of every stage and of `run`, then resume: as if never interrupted.

Each stage runs as a real process on a small synthetic recording (6 frames of 320x200). The
kill points are seeded delays after the stage announces itself ("<stage>: started" on stderr):
SEED draws them, the same on every run. Two kills (three in `run`) land on the same dataset
one after the other (the resume is killed again), then an uninterrupted resume finishes it;
the dataset must then equal the one the same commands made uninterrupted (tables row by row,
PNGs by pixels, the manifest as parsed JSON but for its run counts, every other file by
bytes), with no temporary left anywhere. A full disk (a small tmpfs) and a read-only folder
give one line and exit 2 in every stage, and the resume after freeing space completes.
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
import sys
from unittest import mock

import numpy as np
import pytest
from click.testing import CliRunner
from fault_fixtures import (
    CHAIN,
    autolabel,
    dataset_differences,
    killed,
    killed_once_incomplete,
    snapshot,
    stage_args,
    temporaries,
    write_recording,
)

from autolabel.cli import main
from autolabel.dataset import Dataset

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="process groups as on Linux")

SEED = 16
KILLS = 2
"""Kills per stage (each costs a process start, ~2.5 s of CPU: the suite's budget)."""
RUN_KILLS = ("extract", "project", "views")
"""The stages of `autolabel run` its kills wait for, one kill each."""
_rng = np.random.default_rng(SEED)


def _delays(kills: int) -> list[float]:
    highs = [0.1] + [1.2] * (kills - 1)
    return np.round(_rng.uniform(0.0, highs), 3).tolist()


DELAYS = {stage: _delays(len(RUN_KILLS) if stage == "run" else KILLS) for stage in (*CHAIN, "run")}
"""Seconds from a stage's "started" line to its SIGKILL, per kill (seeded by SEED); the first
within 0.1 s, so that at least one lands while the stage works however fast the machine is."""


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The recording and the uninterrupted datasets: after each stage of the chain, and of run."""
    root = tmp_path_factory.mktemp("faults")
    rec = write_recording(root / "rec")
    after = {}
    case = root / "chain"
    case.mkdir()
    for stage in CHAIN:
        done = _as_command(stage_args(rec, stage), case)
        assert done.exit_code == 0, done.output
        after[stage] = snapshot(case / "ds", root / f"after-{stage}" / "ds")
    case = root / "run"
    case.mkdir()
    done = _as_command(stage_args(rec, "run"), case)
    assert done.exit_code == 0, done.output
    after["run"] = case / "ds"
    return rec, after


@pytest.mark.slow
@pytest.mark.parametrize("stage", [*CHAIN, "run"])
def test_sigkill_then_resume_equals_an_uninterrupted_run(reference, tmp_path, stage):
    rec, after = reference
    args = stage_args(rec, stage)
    if stage in CHAIN and stage != "extract":
        snapshot(after[CHAIN[CHAIN.index(stage) - 1]], tmp_path / "ds")
    waits = RUN_KILLS if stage == "run" else (stage,) * KILLS
    hits = [
        killed(args, tmp_path, f"{wait}: started", delay)
        for wait, delay in zip(waits, DELAYS[stage], strict=True)
    ]
    assert any(hits), f"no kill hit a running {stage} (delays {DELAYS[stage]}, seed {SEED})"
    done = autolabel(args, tmp_path)
    assert done.returncode == 0, done.stderr
    assert temporaries(tmp_path / "ds") == []
    assert dataset_differences(tmp_path / "ds", after[stage]) == [], (
        f"kills after {DELAYS[stage]} s (seed {SEED}), hit: {hits}"
    )


@pytest.fixture
def disk(tmp_path):
    """A small real filesystem (tmpfs) that can be resized and made read-only; root only."""
    mount = tmp_path / "disk"
    mount.mkdir()
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount)], capture_output=True
    )
    if made.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    yield mount
    subprocess.run(["umount", str(mount)], check=False)


def _remount(mount, options):
    subprocess.run(["mount", "-o", f"remount,{options}", str(mount)], check=True)


def _as_command(args, cwd):
    """Run the command in this process as `python -m autolabel ARGS` would run in `cwd`.

    The same datasets as a real process gives (the stored command line is read from
    sys.argv), without a process start and its imports per reference stage.
    """
    with contextlib.chdir(cwd), mock.patch.object(sys, "argv", ["autolabel", *args]):
        return CliRunner().invoke(main, args)


def _in_process(args, cwd):
    with contextlib.chdir(cwd):
        return CliRunner().invoke(main, [*args, "-q"])


def _one_line(result):
    lines = result.output.strip().splitlines()
    assert result.exit_code == 3, result.output  # the environment: disk full, read-only
    assert len(lines) == 1, result.output
    return lines[0]


def _start(reference, stage, folder):
    """Copy the dataset a stage starts from into `folder`/ds (none for extract and run)."""
    rec, after = reference
    if stage in CHAIN and stage != "extract":
        snapshot(after[CHAIN[CHAIN.index(stage) - 1]], folder / "ds")
    return stage_args(rec, stage)


@pytest.mark.parametrize("stage", [*CHAIN, "run"])
def test_a_full_disk_is_one_line_and_the_resume_completes(reference, disk, stage):
    args = _start(reference, stage, disk)
    used = shutil.disk_usage(disk).used
    _remount(disk, f"size={used + 12 * 4096}")  # room for a few small files, not for the stage
    line = _one_line(_in_process(args, disk))
    assert line.startswith("autolabel: error: ")
    assert ".tmp" not in line  # the file written is named, not its temporary
    assert line.endswith(": no space left on device: free space and re-run to resume"), line
    _remount(disk, "size=16m")
    again = _in_process(args, disk)
    assert again.exit_code == 0, again.output
    assert temporaries(disk / "ds") == []
    assert Dataset(disk / "ds").stage("views" if stage == "run" else stage)["complete"]


@pytest.mark.parametrize("stage", [*CHAIN, "run"])
def test_a_read_only_folder_is_one_line_and_changes_nothing(reference, disk, stage):
    args = _start(reference, stage, disk)
    before = sorted(p.relative_to(disk).as_posix() for p in disk.rglob("*"))
    _remount(disk, "ro")
    line = _one_line(_in_process(args, disk))
    assert line.endswith(
        ": read-only file system: the filesystem is read-only; give an output folder you can write"
    ), line
    assert ".tmp" not in line
    _remount(disk, "rw")
    assert sorted(p.relative_to(disk).as_posix() for p in disk.rglob("*")) == before


@pytest.mark.parametrize("stage", CHAIN[1:])
def test_a_stage_sweeps_the_temporaries_a_killed_write_left(reference, tmp_path, stage):
    """A kill inside a table's or the manifest's write leaves its temporary at the top level
    (the kill suite's resume of fieldmap once found one): every stage's next run removes them."""
    args = _start(reference, stage, tmp_path)
    ds = tmp_path / "ds"
    planted = [ds / f".{name}.k1ll3d.tmp" for name in ("frames.parquet", "manifest.json")]
    for path in planted:
        path.write_bytes(b"cut short")
    done = _in_process(args, tmp_path)
    assert done.exit_code == 0, done.output
    assert temporaries(ds) == []
    assert Dataset(ds).stage(stage)["complete"]


@pytest.mark.slow
def test_a_killed_project_is_refused_by_export_until_it_resumes(reference, tmp_path):
    """Masks of a run cut short are not shipped: export names the command that finishes them."""
    rec, after = reference
    args = stage_args(rec, "project")
    snapshot(after["fieldmap"], tmp_path / "ds")
    assert killed_once_incomplete(args, tmp_path, "project")
    assert Dataset(tmp_path / "ds").stage("project")["complete"] is False
    export = ["export", "ds", "--format", "webdataset", "-o", "out"]
    refused = _in_process(export, tmp_path)
    assert refused.exit_code == 1  # data the user can fix (docs/cli.md)
    (line,) = refused.output.strip().splitlines()
    assert "the project stage is incomplete" in line
    assert line.endswith("run 'autolabel project ds' (it resumes) first"), line
    assert not (tmp_path / "out").exists()
    assert autolabel(args, tmp_path).returncode == 0
    assert _in_process(export, tmp_path).exit_code == 0
    assert (tmp_path / "out" / "export.json").is_file()


def test_extract_skips_and_counts_a_chunk_that_fails_its_crc(tmp_path):
    """An MCAP chunk whose bytes still decompress but fail its CRC: skipped, counted, reported.

    Before, extract exited 0 with frames whose JPEG bytes were not the recording's and lost the
    frames of the chunk without counting them.
    """
    from drive_fixtures import rig, write_drive
    from recording.test_salvage import _chunks

    from autolabel.stages.extract import ExtractOptions, extract

    (tmp_path / "whole").mkdir()
    (tmp_path / "bad").mkdir()
    whole = write_drive(tmp_path / "whole/d.mcap", "ros1-mcap", duration=2.0, chunk_size=1500)
    chunks = _chunks(whole)
    with_images = [c for c in chunks[:-1] if any("/cam" in t for t, _ in c[2])]
    start, end, lost = with_images[1]  # not the first: that one defines the camera's channel
    data = bytearray(whole.read_bytes())
    at = start + 60 + (end - start - 60) * 3 // 10
    data[at : at + 64] = bytes(b ^ 0x5A for b in data[at : at + 64])
    (tmp_path / "bad/d.mcap").write_bytes(bytes(data))
    for name in ("whole", "bad"):
        extract(
            [tmp_path / name / "d.mcap"], tmp_path / f"{name}-ds", rig(tmp_path), ExtractOptions()
        )
    a, b = (Dataset(tmp_path / f"{n}-ds") for n in ("whole", "bad"))
    fa, fb = a.read().to_pylist(), b.read().to_pylist()
    images = sum("/cam" in t for t, _ in lost)
    assert images > 0
    assert len(fb) == len(fa) - images  # the frames of the damaged chunk, and no more
    stored = {r["stamp_ns"]: (tmp_path / "whole-ds" / r["image_path"]).read_bytes() for r in fa}
    for r in fb:  # every frame kept is the recording's, byte for byte
        assert (tmp_path / "bad-ds" / r["image_path"]).read_bytes() == stored[r["stamp_ns"]]
    (entry,) = b.manifest()["inputs"]
    assert entry["damage"]["damaged_chunks"] == 1
    assert entry["damage"]["messages_in_damaged_chunks"] == len(lost)
