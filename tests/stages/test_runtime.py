"""The worker pool's start-up: set-up data of any size reaches every worker, nothing is left."""

import tempfile

import numpy as np
import pytest

from autolabel import png
from autolabel.stages import runtime
from autolabel.stages.runtime import run_tasks

_SEEN: list[int] = []


def _init(data, offset):
    _SEEN[:] = [int(data.sum()) + offset]


def _work(task):
    return task, _SEEN[0], png.current_level()


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """Temporary files of this process go to a folder of the test's own."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    before = png.current_level()
    yield tmp_path
    png.set_level(before)


@pytest.mark.slow
@pytest.mark.parametrize("size", [16, 300_000])
def test_set_up_data_of_any_size_reaches_every_worker(private_tmp, size):
    """Beyond a pipe's worth (`_PIPE_BYTES`) the set-up goes through a file, removed after."""
    data = np.arange(size, dtype=np.int64)
    assert (data.nbytes > runtime._PIPE_BYTES) == (size > 16)
    png.set_level(7)
    out = list(run_tasks(range(6), _work, _init, (data, 3), jobs=2))
    assert out == [(k, int(data.sum()) + 3, 7) for k in range(6)]
    assert list(private_tmp.iterdir()) == []


@pytest.mark.slow
def test_without_a_writable_temporary_folder_the_pipe_still_serves(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "missing"))
    data = np.arange(300_000, dtype=np.int64)
    out = list(run_tasks(range(3), _work, _init, (data, 1), jobs=2))
    assert [o[:2] for o in out] == [(k, int(data.sum()) + 1) for k in range(3)]
