"""The dask executor on a real LocalCluster gives the same dataset as serial work."""

import contextlib
import hashlib
import socket

import pytest
from projection_fixtures import make_dataset, survey_path

from autolabel.dataset import FRAMES, VIEWS, Dataset
from autolabel.errors import ExecutorError
from autolabel.stages.executors import Executor, current, use_executor
from autolabel.stages.project import project_dataset
from autolabel.stages.sampling import Sampling
from autolabel.stages.scene import SceneOptions
from autolabel.stages.views import views_dataset

pytest.importorskip("distributed")

SMALL = {"width": 64, "height": 48, "yaw_deg": (-10.0, 10.0)}


def _digest(root):
    files = sorted(p for p in root.rglob("*.png") if "masks" in p.parts or "views" in p.parts)
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def _run(root, **executor):
    with use_executor(**executor):
        project_dataset(root, scene=SceneOptions(field=survey_path(root)), jobs=2)
        views_dataset(root, Sampling(**SMALL), jobs=2)
    ds = Dataset(root)
    return ds.read(FRAMES), ds.read(VIEWS), _digest(root)


@pytest.mark.slow
def test_dask_local_cluster_equals_serial(tmp_path, recwarn):
    serial = _run(make_dataset(tmp_path / "serial"), kind="serial")
    with contextlib.ExitStack() as held:  # another cluster's dashboard port, held
        with contextlib.suppress(OSError):
            sock = held.enter_context(socket.socket())
            sock.bind(("127.0.0.1", 8787))
            sock.listen()
        dask = _run(make_dataset(tmp_path / "dask"), kind="dask")
    # no dashboard, and its HTTP server on a free port: no warning about 8787 being taken
    assert [str(w.message) for w in recwarn if "HTTP server" in str(w.message)] == []
    for a, b in zip(serial[:2], dask[:2], strict=True):
        assert a.drop_columns([c for c in a.column_names if c.endswith("_path")]).equals(
            b.drop_columns([c for c in b.column_names if c.endswith("_path")])
        )
    assert serial[2] == dask[2]
    assert current() == Executor()  # the block restored the default


def test_executor_choices_are_checked():
    with pytest.raises(ExecutorError, match="unknown executor 'spark'"):
        Executor("spark")
    with pytest.raises(ExecutorError, match="needs the dask executor"):
        Executor("process", scheduler="tcp://127.0.0.1:8786")


def test_an_unreachable_scheduler_is_one_error(tmp_path, monkeypatch):
    from autolabel.stages import executors

    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 2.0)
    root = make_dataset(tmp_path / "ds")
    with (
        use_executor("dask", scheduler="tcp://127.0.0.1:9"),
        pytest.raises(
            ExecutorError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9"
        ),
    ):
        project_dataset(root, scene=SceneOptions(field=survey_path(root)), jobs=2)


def test_the_command_line_and_the_rig_choose_the_executor(tmp_path):
    from click.testing import CliRunner

    from autolabel.cli import main
    from autolabel.errors import PipelineError
    from autolabel.stages.options import parse_options

    root = make_dataset(tmp_path / "ds")
    args = ["project", str(root), "--field", str(survey_path(root)), "--executor", "serial", "-q"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert Dataset(root).stage("project")["complete"]
    bad = CliRunner().invoke(main, [*args[:4], "--executor", "spark"])
    assert bad.exit_code == 2
    options = parse_options({"executor": "dask", "scheduler": "tcp://scheduler.example:8786"})
    assert (options.executor, options.scheduler) == ("dask", "tcp://scheduler.example:8786")
    with pytest.raises(ExecutorError, match="needs the dask executor"):
        parse_options({"executor": "process", "scheduler": "tcp://scheduler.example:8786"})
    with pytest.raises(PipelineError, match="expected a string"):
        parse_options({"executor": 3})
