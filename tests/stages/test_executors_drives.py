"""Several drives on the executors: one task per drive, merged as a serial run would write them.

The Dask tests start real `LocalCluster`s (2 worker processes, no dashboard) and kill workers
for real (SIGKILL to the worker's process); each costs a few seconds.
"""

import hashlib
import math
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import Dataset, read_png
from autolabel.errors import ExecutorError
from autolabel.rig import load_rig
from autolabel.stages.executors import use_executor
from autolabel.stages.pipeline import rig_options, run
from autolabel.synth.record import SynthConfig, write_synthetic
from autolabel.synth.scene import FieldScene

DRIVES = 3
STAGES = ("extract", "fieldmap", "project")
OPTIONS = '[pipeline.views]\nsize = "48x36"\n'


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """Three drives of one field, minutes apart, as ROS 1 bags in one folder; and their rig."""
    base = tmp_path_factory.mktemp("drives")
    folder = base / "drives"
    folder.mkdir()
    rig = None
    for i in range(DRIVES):
        config = SynthConfig(
            frames=6,
            width=96,
            height=72,
            container="ros1",
            seed=i,
            start_ns=1_700_000_000_000_000_000 + i * 600_000_000_000,
            scene=FieldScene(rows=4),
        )
        rec = write_synthetic(base / f"synth{i}", config)
        rec.recording.rename(folder / f"drive{i}.bag")
        rig = rig or rec.rig
    (base / "options.toml").write_text("[pipeline]\n" + OPTIONS)
    return folder, rig, base / "options.toml"


def _options(rig, options_file, jobs):
    import dataclasses

    options = rig_options(load_rig(rig), options_file)
    return dataclasses.replace(options, stages=STAGES, jobs=jobs)


def _run(folder, rig, options_file, out, kind, jobs=2, scheduler=None):
    recordings = sorted(folder.glob("*.bag"))
    with use_executor(kind, scheduler):
        return run(load_rig(rig), recordings, out, _options(rig, options_file, jobs))


def _nan_equal(value):
    """Return a table row with NaN spelled out, so that equal tables compare equal."""
    if isinstance(value, dict):
        return {k: _nan_equal(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_equal(v) for v in value]
    return "NaN" if isinstance(value, float) and math.isnan(value) else value


def _contents(root: Path):
    """Every table (its rows) and every other file (its bytes) of a dataset but the manifest."""
    tables, files = {}, {}
    for p in sorted(root.rglob("*")):
        if not p.is_file() or p.name == "dataset.json":
            continue
        name = str(p.relative_to(root))
        if p.suffix == ".parquet":
            tables[name] = [_nan_equal(row) for row in pq.read_table(p).to_pylist()]
        elif p.suffix == ".png":  # the pixels: the deflate stream may vary (seen: one byte)
            image = read_png(p)
            files[name] = hashlib.sha256(image.tobytes() + str(image.shape).encode()).hexdigest()
        elif "cache" not in p.parts:
            files[name] = hashlib.sha256(p.read_bytes()).hexdigest()
    return tables, files


@pytest.fixture(scope="module")
def serial(drives, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "ds"
    _run(*drives, out, "serial", jobs=1)
    SERIAL.append(out)
    return _contents(out)


SERIAL: list[Path] = []
"""Where the serial run's dataset is (tests that change it work on a copy)."""


def _counts(root):
    return {s: Dataset(root).stage(s)["counts"] for s in ("extract", "project")}


def test_the_serial_run_has_every_drive(drives, serial, tmp_path):
    tables, files = serial
    rows = tables["frames.parquet"]
    assert [r["recording"] for r in rows] == [f"drive{i}" for i in range(DRIVES) for _ in range(6)]
    assert sum(name.startswith("masks/") for name in files) == DRIVES * 6
    assert not [name for name in files if name.endswith(".tmp")]


@pytest.mark.slow
def test_process_workers_give_the_serial_dataset(drives, serial, tmp_path):
    result = _run(*drives, tmp_path / "ds", "process", jobs=2)
    assert [r["name"] for r in result.extract.recordings] == [f"drive{i}" for i in range(DRIVES)]
    assert _contents(tmp_path / "ds") == serial


@pytest.mark.slow
def test_dask_run_on_a_local_cluster_gives_the_serial_dataset(drives, serial, tmp_path):
    pytest.importorskip("distributed")
    folder, rig, options_file = drives
    out = tmp_path / "ds"
    # through the command line: a quoted glob, two local Dask workers
    args = ["run", rig, str(folder / "*.bag"), "-o", out, "--options", options_file]
    args += ["--stages", ",".join(STAGES), "--executor", "dask", "-j", "2", "-q"]
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    assert _contents(out) == serial


def _kill_when(path_glob, root, pids, box):
    """Wait for the first file matching `path_glob` under `root`, then SIGKILL one worker."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if any(root.glob(path_glob)):
            box["stage_complete"] = bool((Dataset(root).stage("extract") or {}).get("complete"))
            os.kill(pids()[0], signal.SIGKILL)
            box["killed"] = True
            return
        time.sleep(0.005)


@pytest.mark.slow
def test_a_killed_dask_worker_still_gives_the_serial_dataset(drives, serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "ds"
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        pids = lambda: sorted(client.run(os.getpid).values())  # noqa: E731
        box = {}
        killer = threading.Thread(target=_kill_when, args=("frames/*/*.jpg", out, pids, box))
        killer.start()
        failed = None
        try:
            _run(*drives, out, "dask", scheduler=cluster.scheduler_address)
        except ExecutorError as err:  # every worker that ran the drive died: rerun
            failed = str(err)
        if failed is not None:
            assert "run the command again to resume" in failed
            _run(*drives, out, "dask", scheduler=cluster.scheduler_address)
        killer.join()
    assert box == {"killed": True, "stage_complete": False}  # killed during extract
    assert _contents(out) == serial


@pytest.mark.slow
def test_a_run_whose_worker_was_killed_resumes_to_the_serial_dataset(drives, serial, tmp_path):
    import multiprocessing

    out = tmp_path / "ds"
    box = {}

    def pids():
        return sorted(p.pid for p in multiprocessing.active_children())

    killer = threading.Thread(target=_kill_when, args=("frames/*/*.jpg", out, pids, box))
    killer.start()
    with pytest.raises(ExecutorError, match=r"a worker process died .* run the command again"):
        _run(*drives, out, "process", jobs=2)
    killer.join()
    assert box == {"killed": True, "stage_complete": False}
    assert not Dataset(out).stage("extract")["complete"]
    result = _run(*drives, out, "process", jobs=2)
    assert result.extract.resumed
    assert _contents(out) == serial


@pytest.mark.slow  # starts a 2-worker Dask cluster (or a pool)
def test_a_failing_frame_is_one_line_naming_it(drives, serial, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(SERIAL[0], out)
    bad = sorted((out / "frames" / "drive1").glob("*.jpg"))[2]
    bad.write_bytes(b"not a jpeg")
    try:
        import distributed  # noqa: F401
    except ImportError:
        executor = "process"
    else:
        executor = "dask"
    for _ in [executor]:
        args = ["views", str(out), "--executor", executor, "-j", "2", "-q"]
        result = CliRunner().invoke(main, args)
        assert result.exit_code == 1, result.output
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1, result.stderr
        assert lines[0].startswith(f"autolabel: error: frame drive1/{bad.stem}: ")
        assert "Traceback" not in result.output


def test_without_dask_the_executor_says_how_to_install_it(drives, serial, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    shutil.copytree(SERIAL[0], out)
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if the extra were not installed
    # other parameters (and --overwrite), so the stage has work to send
    args = ["project", str(out), "--extent", "4.5", "--overwrite", "--executor", "dask", "-q"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1
    assert result.stderr.strip() == (
        "autolabel: error: --executor dask needs Dask: pip install 'autolabel[dask]'"
    )
