"""The worker failure contract (`Guarded`): what the driver sees when a task fails on a worker.

OS errors pass through as themselves (they name their file), user errors keep their class and
gain the task's name, anything else becomes one `ExecutorError` line with the error's type and
first line; never the remote traceback. Checked on the objects, then through a real pool.
"""

import errno
from pathlib import Path
from typing import NamedTuple

import pytest

from autolabel.errors import AutolabelError, ExecutorError, ProjectError, ViewError
from autolabel.stages.executors import Guarded, one_line, spreads, sweep, task_name, use_executor
from autolabel.stages.runtime import run_tasks


class FrameTask(NamedTuple):
    image: Path


class DriveTask(NamedTuple):
    recording: object


class Named:
    name = "drive-7"


class PickyError(AutolabelError):
    """A user error whose constructor takes two arguments."""

    def __init__(self, what: str, where: str) -> None:
        super().__init__(f"{what} at {where}")


FRAME = FrameTask(Path("/data/ds/frames/run1/000042.jpg"))


def _raise(err):
    def work(task):
        raise err

    return work


def _failure(work, task=FRAME):
    try:
        Guarded(work)(task)
    except BaseException as err:  # what the driver receives, whatever its class
        return err
    raise AssertionError("the task did not fail")


def test_task_names():
    assert task_name(FRAME) == "frame run1/000042"
    assert task_name(DriveTask(Named())) == "recording drive-7"
    assert task_name(DriveTask("plain.bag")) == "recording plain.bag"
    long = "x" * 100
    assert task_name(long) == f"task {long!r:.60}"
    assert len(task_name(long)) == len("task ") + 60


def test_one_line_is_the_first_line_and_the_type_of_a_bug():
    assert one_line(ProjectError("first\nsecond")) == "first"
    assert one_line(ValueError("  bad value\nmore detail\n")) == "ValueError: bad value"
    assert one_line(KeyError("k")) == "KeyError: 'k'"
    assert one_line(RuntimeError()) == "RuntimeError"
    assert one_line(ViewError("")) == ""


def test_os_errors_and_interrupts_pass_through_as_themselves():
    err = OSError(errno.ENOSPC, "No space left on device", "/data/ds/masks/a.png")
    got = _failure(_raise(err))
    assert got is err  # the very object: its errno and file name reach the CLI's message
    assert got.filename == "/data/ds/masks/a.png"
    stop = KeyboardInterrupt()
    assert _failure(_raise(stop)) is stop
    missing = FileNotFoundError(errno.ENOENT, "gone", "x.png")  # a subclass too
    assert _failure(_raise(missing)) is missing


def test_a_user_error_keeps_its_class_and_gains_the_task():
    got = _failure(_raise(ProjectError("extent 0 m: give more\nsecond line")))
    assert type(got) is ProjectError
    assert str(got) == "frame run1/000042: extent 0 m: give more"
    assert got.__cause__ is None
    assert got.__suppress_context__  # `from None`: no chained traceback
    # A subclass that cannot be built from one message becomes an ExecutorError, same text.
    got = _failure(_raise(PickyError("bad", "there")))
    assert type(got) is ExecutorError
    assert str(got) == "frame run1/000042: bad at there"


def test_any_other_failure_is_one_executor_error_line():
    got = _failure(_raise(ZeroDivisionError("division by zero\n  in frame_mask")))
    assert type(got) is ExecutorError
    assert str(got) == "frame run1/000042: ZeroDivisionError: division by zero"
    assert got.__cause__ is None
    assert got.__suppress_context__
    assert str(_failure(_raise(IndexError()), DriveTask(Named()))) == (
        "recording drive-7: IndexError"
    )
    assert Guarded(lambda t: ("ok", t))(FRAME) == ("ok", FRAME)  # a success is returned as is


def test_spreads_only_several_tasks_to_workers():
    with use_executor("process"):
        assert spreads(2, 2)
        assert not spreads(2, 1)
        assert not spreads(1, 5)
    with use_executor("serial"):
        assert not spreads(4, 10)
    with use_executor("dask"):
        assert spreads(1, 2)
        assert not spreads(4, 1)


def test_sweep_clears_the_folders_but_not_the_tables(tmp_path):
    (tmp_path / "masks" / "run1").mkdir(parents=True)
    (tmp_path / "views").mkdir()
    cut = [tmp_path / "masks" / "run1" / ".a.png.k1ll.tmp", tmp_path / "views" / ".b.png.x.tmp"]
    top = tmp_path / ".frames.parquet.k1ll.tmp"  # the parent's own write: left alone
    kept = tmp_path / "masks" / "run1" / "a.png"
    for p in (*cut, top, kept):
        p.write_bytes(b"x")
    sweep(tmp_path)
    assert [p.exists() for p in cut] == [False, False]
    assert top.exists()
    assert kept.exists()
    sweep(tmp_path / "absent")  # nothing to sweep: no error


def _init():
    pass


def _work(task):
    if task == 3:
        raise ProjectError(f"frame {task} cannot be labelled\ndetail")
    if task == 5:
        raise OSError(errno.EACCES, "Permission denied", f"/ro/{task}.png")
    if task == 7:
        raise ValueError("a bug\nits traceback")
    return task * 10


@pytest.mark.slow  # starts a 2-process pool
@pytest.mark.parametrize(
    ("bad", "kind", "text"),
    [
        (3, ProjectError, "task 3: frame 3 cannot be labelled"),
        (7, ExecutorError, "task 7: ValueError: a bug"),
    ],
)
def test_the_contract_holds_through_a_real_pool(bad, kind, text):
    assert list(run_tasks([1, 2], _work, _init, (), jobs=2)) == [10, 20]
    with pytest.raises(kind) as info:
        list(run_tasks([1, 2, bad, 4], _work, _init, (), jobs=2))
    assert type(info.value) is kind
    assert str(info.value) == text


@pytest.mark.slow  # starts a 2-process pool
def test_an_os_error_on_a_worker_reaches_the_driver_as_an_os_error():
    with pytest.raises(OSError, match="Permission denied") as info:
        list(run_tasks([1, 5], _work, _init, (), jobs=2))
    assert info.value.errno == errno.EACCES
    assert info.value.filename == "/ro/5.png"
