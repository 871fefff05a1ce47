"""Ctrl-C during a parallel stage: one line, exit 130, no worker left behind, a clean resume."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fault_fixtures import children, started
from projection_fixtures import make_dataset, survey_path

from autolabel.dataset import Dataset


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="process groups and ps as on Linux")
def test_ctrl_c_while_workers_start(tmp_path):
    dataset = make_dataset(tmp_path / "ds")
    cmd = [sys.executable, "-m", "autolabel", "project", str(dataset)]
    cmd += ["--field", str(survey_path(dataset)), "--jobs", "2"]
    # A terminal's Ctrl-C signals the whole process group, the workers included.
    proc = started(cmd, "project:")  # the stage has begun: its workers are being started
    deadline = time.monotonic() + 60
    while not (workers := children(proc.pid)) and time.monotonic() < deadline:
        time.sleep(0.02)  # the bar's first line comes before the stage starts its workers
    assert workers, "no worker process started"
    os.killpg(proc.pid, signal.SIGINT)
    rest = proc.stderr.read()
    assert proc.wait(timeout=60) == 130
    assert "Traceback" not in rest
    assert rest.strip().splitlines()[-1] == (
        "autolabel: interrupted; finished work is kept, re-run to resume"
    )
    time.sleep(0.5)
    alive = [Path(f"/proc/{pid}") for pid in workers if Path(f"/proc/{pid}").exists()]
    stray = [p for p in alive if "spawn_main" in (p / "cmdline").read_text()]
    assert not stray, "a worker outlived the interrupted run"
    assert not (Dataset(dataset).stage("project") or {}).get("complete")
    again = subprocess.run([*cmd, "-q"], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert Dataset(dataset).stage("project")["complete"]
    assert not list(dataset.rglob(".*.tmp"))
