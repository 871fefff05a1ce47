"""Ctrl-C during `autolabel run --executor dask`: one line, exit 130, no worker's traceback.

A terminal's Ctrl-C signals the whole process group, the Dask workers included. SIGINT goes
to the group at seeded moments (while the local cluster starts, while its workers work);
each run resumes the one before, and the last, left alone, gives the serial dataset. (The
moments count from the first line the command prints: before, Python is still importing the
command line, whatever the executor; tests/cli/test_cli.py covers a Ctrl-C there.)
"""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fault_fixtures import children, started
from test_executors_drives import STAGES, _contents, drives, serial  # noqa: F401 - fixtures

INTERRUPTED = "autolabel: interrupted; finished work is kept, re-run to resume"


def _is_worker(pid):
    """Whether `pid` is a live worker process (spawned by multiprocessing, not a zombie)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        command = Path(f"/proc/{pid}/cmdline").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z" and "spawn_main" in command


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="process groups and ps as on Linux")
def test_ctrl_c_at_any_moment_is_one_line_and_the_run_resumes(drives, serial, tmp_path):  # noqa: F811
    pytest.importorskip("distributed")
    folder, rig, options_file = drives
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "autolabel", "run", str(rig), str(folder / "*.bag")]
    cmd += ["-o", str(out), "--options", str(options_file), "--stages", ",".join(STAGES)]
    cmd += ["--executor", "dask", "-j", "2"]
    rng = random.Random(15)
    delays = [0.1 + rng.random(), 3.0 + 4 * rng.random()]  # the cluster starting; working
    for delay in delays:
        proc = started(cmd, "extract:")  # the CLI is up (before, Python is still importing it)
        time.sleep(delay)
        workers = [p for c in children(proc.pid) for p in [c, *children(c)]]
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        rest = proc.stderr.read()
        code = proc.wait(timeout=120)
        assert "Traceback" not in rest, f"after {delay:.2f} s:\n{rest}"
        if code == 0:  # finished before the signal
            break
        assert code == 130, rest
        assert rest.strip().splitlines()[-1] == INTERRUPTED
        deadline = time.monotonic() + 10
        while (stray := [p for p in workers if _is_worker(p)]) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not stray, f"a worker outlived the run interrupted after {delay:.2f} s"
    again = subprocess.run([*cmd, "-q"], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert "Traceback" not in again.stderr
    assert _contents(out) == serial
