"""Where the stages' per-frame work runs: in this process, a local process pool, or Dask.

The executor is chosen around a stage (or the whole pipeline) with `use_executor(...)`, which
`stages.runtime.run_tasks` consults; stage functions keep one signature whatever runs them.

- `serial`: every task in this process.
- `process` (the default): a pool of `jobs` spawned worker processes (in-process for one job).
- `dask`: Dask distributed (`pip install 'autolabel[dask]'`): a `LocalCluster` of `jobs`
  single-threaded worker processes, or the scheduler at `scheduler` (a cluster started with
  dask-jobqueue on SLURM or PBS, dask-kubernetes, or `dask scheduler` by hand). Tasks go out
  in batches; the stage's initial state (camera, field map, parameters) is scattered once to
  every worker and set up there once. Every task writes its own files atomically and returns
  its table rows, which this process merges, so a rerun after a lost worker finishes only the
  missing work. The dataset folder must be on a filesystem every worker sees: that is checked
  before any work is sent, naming the worker that cannot see it.

A task that fails on a worker (process or Dask) is reported as one line naming its frame (or
recording) and the error, not as the worker's traceback (`Guarded`); a worker that dies (killed,
out of memory) stops the stage with one line saying to run it again, which resumes.

Long because the three executors, their failure reporting and the Dask session's start-up and
shutdown (a Ctrl-C while the cluster starts included) belong together.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import multiprocessing
import multiprocessing.resource_tracker
import multiprocessing.spawn
import os
import shlex
import shutil
import signal
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autolabel.atomic import remove_temporaries
from autolabel.errors import AutolabelError, ExecutorError

EXECUTORS = ("serial", "process", "dask")
CONNECT_TIMEOUT_S = 20.0
"""How long to try reaching a Dask scheduler before giving up."""


@dataclass(frozen=True)
class Executor:
    """An executor and, for Dask, the scheduler to connect to (None: a local cluster)."""

    kind: str = "process"
    scheduler: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise ExecutorError(f"unknown executor {self.kind!r}: give serial, process or dask")
        if self.scheduler is not None and self.kind != "dask":
            raise ExecutorError("a scheduler address needs the dask executor (--executor dask)")


_CURRENT: ContextVar[Executor] = ContextVar("autolabel_executor", default=Executor())  # noqa: B039 - frozen


def current() -> Executor:
    """Return the executor stages run their tasks on here."""
    return _CURRENT.get()


@dataclass
class _Session:
    """The Dask client (and local cluster) the stages of one `use_executor` block share.

    The cluster starts in a thread of its own (`start`), which this process waits for
    (`connected`) in a join a Ctrl-C interrupts at once. Its worker processes ignore SIGINT
    from their first instruction on (`_Launcher`), so a Ctrl-C stops this process alone,
    which closes the cluster.
    """

    client: Any = None
    cluster: Any = None
    starting: threading.Thread | None = None
    error: BaseException | None = None
    launcher: _Launcher | None = None

    def start(self, jobs: int, scheduler: str | None) -> None:
        """Start connecting (a local cluster of `jobs` workers, or `scheduler`), unless begun."""
        if self.starting is not None or self.client is not None:
            return

        def connect() -> None:
            try:  # imported here: a Ctrl-C cuts the join short, never the import of distributed
                self.client, self.cluster, self.launcher = _connect(_distributed(), jobs, scheduler)
            except BaseException as err:  # raised where the client is wanted
                self.error = err

        self.starting = threading.Thread(target=connect, name="autolabel-dask-start", daemon=True)
        self.starting.start()

    def connected(self) -> Any:
        """Return the client, waiting for the start; raise what the start raised."""
        if self.starting is not None:
            self.starting.join()
        if self.error is not None:
            error, self.error = self.error, None
            self.starting = None
            raise error
        return self.client

    def close(self, quiet: bool = False) -> None:
        """Close the client and the local cluster.

        Closing ends an interrupted run too: a second Ctrl-C must not cut it short (the workers
        would outlive this process, and distributed's exit hook print tracebacks). `quiet`
        (the block is ending with an error, or a Ctrl-C) silences distributed's loggers and
        asyncio's from here on: the scheduler logs its closing after the one line the command
        prints, and a scatter cut short leaves a task whose KeyError asyncio logs with its
        traceback.
        """
        if quiet and (self.starting is not None or self.client is not None):
            for name in ("distributed", "asyncio"):
                logging.getLogger(name).setLevel(logging.CRITICAL)
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            if self.starting is not None:
                self.starting.join()
            if self.client is not None:
                with contextlib.suppress(Exception):
                    self.client.close()
            if self.cluster is not None:
                self.cluster.close()
        finally:
            if self.launcher is not None:
                self.launcher.close()
            self.client = self.cluster = self.starting = self.error = self.launcher = None
            if previous is not None:
                signal.signal(signal.SIGINT, previous)


_SESSION: ContextVar[_Session | None] = ContextVar("autolabel_dask_session", default=None)


@contextlib.contextmanager
def use_executor(kind: str = "process", scheduler: str | None = None) -> Iterator[Executor]:
    """Run the stages called inside the block on this executor.

    With Dask, the stages of the block share one client (and one local cluster, started by
    the first stage that needs it and closed when the block ends).
    """
    token = _CURRENT.set(Executor(kind, scheduler))
    session = _SESSION.set(_Session() if kind == "dask" else None)
    failed = False
    try:
        yield _CURRENT.get()
    except BaseException:
        failed = True
        raise
    finally:
        shared = _SESSION.get()
        if shared is not None:
            shared.close(quiet=failed)
        _SESSION.reset(session)
        _CURRENT.reset(token)


def _distributed() -> Any:
    try:
        import distributed  # an optional extra: imported only when asked for
    except ImportError as err:
        raise ExecutorError("--executor dask needs Dask: pip install 'autolabel[dask]'") from err
    return distributed  # partly typed: used through Any


class _Launcher:
    """Worker processes that ignore SIGINT: multiprocessing's spawn runs Python through this.

    A terminal's Ctrl-C signals the whole process group, and a Dask worker that gets it prints
    the KeyboardInterrupt traceback of whatever it was doing (importing, starting, working).
    The nanny starts each worker (and restarts a lost one) from threads of its own, so a
    blocked signal mask of this process's thread does not reach them; an ignored signal is
    kept through exec, and Python then leaves SIGINT ignored. So spawn runs a script (`trap
    '' INT; exec python ...`) until the cluster is closed (then this process's spawn is as it
    was). POSIX only; elsewhere a no-op.
    """

    def __init__(self) -> None:
        self.previous: str | None = None
        self.folder: str | None = None
        if os.name != "posix":
            return
        self.previous = os.fsdecode(multiprocessing.spawn.get_executable())
        self.folder = tempfile.mkdtemp(prefix="autolabel-dask-")
        script = Path(self.folder) / "python"
        script.write_text(f"#!/bin/sh\ntrap '' INT\nexec {shlex.quote(self.previous)} \"$@\"\n")
        script.chmod(0o700)
        multiprocessing.set_executable(str(script))
        # multiprocessing's resource tracker, which the workers share, started here through
        # the script: started later from a nanny's thread it died on a Ctrl-C during the
        # cluster's start, and the relaunch warned (seen in 2 of 3 runs on a fresh install)
        multiprocessing.resource_tracker.ensure_running()
        # Removed when this process ends, not when the cluster closes: a process the nanny
        # (or multiprocessing's resource tracker) starts while a Ctrl-C closes the cluster
        # must still find the script.
        atexit.register(shutil.rmtree, self.folder, ignore_errors=True)

    def close(self) -> None:
        """Spawn this process's Python again (the script stays until this process ends)."""
        if self.previous is not None:
            multiprocessing.set_executable(self.previous)
        self.previous = None


def _connect(dask_api: Any, jobs: int, scheduler: str | None) -> tuple[Any, Any, _Launcher | None]:
    """Return (client, local cluster or None, its launcher) for `jobs` workers or a scheduler."""
    try:
        if scheduler is None:
            cluster = client = None
            before = set(getattr(dask_api.SpecCluster, "_instances", ()))
            launcher = _Launcher()
            try:
                cluster = dask_api.LocalCluster(
                    n_workers=max(1, jobs),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,  # no dashboard; its HTTP server (health
                    # checks) on a free local port, not 8787, which another cluster may hold
                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                    # a worker closed while it is busy or starting logs errors with tracebacks
                    silence_logs=logging.CRITICAL,
                )
                client = dask_api.Client(cluster)
                return client, cluster, launcher
            except BaseException:  # Ctrl-C while the workers started: stop them here
                if client is not None:
                    with contextlib.suppress(Exception):
                        client.close()
                _close_quietly(dask_api, cluster, before)
                launcher.close()
                raise
        return dask_api.Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s"), None, None
    except OSError as err:
        raise ExecutorError(f"cannot reach the Dask scheduler at {scheduler}: {err}") from err


def _close_quietly(dask_api: Any, cluster: Any, before: set[Any]) -> None:
    """Close a local cluster cut short while starting (and any other it began meanwhile).

    Else distributed's exit hook tries to close it and prints a traceback after the
    one-line "interrupted" message.
    """
    instances: set[Any] = getattr(dask_api.SpecCluster, "_instances", set())
    for c in {*([cluster] if cluster is not None else []), *(set(instances) - before)}:
        with contextlib.suppress(Exception):
            c.close(timeout=5)
        instances.discard(c)


def spreads(jobs: int, tasks: int) -> bool:
    """Return whether `tasks` tasks go to workers on the current executor (else run here)."""
    kind = current().kind
    return tasks > 1 and (kind == "dask" or (kind == "process" and jobs > 1))


def run_on_dask(
    tasks: Sequence[Any],
    work: Callable[[Any], Any],
    init: Callable[..., None],
    initargs: tuple[Any, ...],
    jobs: int,
    scheduler: str | None,
    shared: Path | None = None,
) -> Iterator[Any]:
    """Yield `work(task)` for every task, in task order, computed on Dask workers."""
    dask_api = _distributed()
    session = _SESSION.get()
    cluster = launcher = None
    if session is not None:
        session.start(jobs, scheduler)
        client = session.connected()
    else:
        client, cluster, launcher = _connect(dask_api, jobs, scheduler)
    futures: list[Any] = []
    try:
        if shared is not None:
            _check_shared(client, shared)
        start = client.scatter((uuid.uuid4().hex, init, initargs), broadcast=True)
        workers = max(1, len(client.scheduler_info().get("workers", {})) or jobs)
        size = max(1, min(16, len(tasks) // (4 * workers)))
        batches = [list(tasks[i : i + size]) for i in range(0, len(tasks), size)]
        guarded = Guarded(work)
        futures = client.map(_run_batch, batches, start=start, work=guarded, pure=False)
        for future, batch in zip(futures, batches, strict=True):
            try:
                results = future.result()
            except dask_api.KilledWorker as err:
                raise ExecutorError(
                    f"{task_name(batch[0])}: the Dask workers running it died "
                    f"({getattr(err.last_worker, 'address', 'unknown')} last); "
                    "finished work is kept: run the command again to resume"
                ) from None
            yield from results
        if shared is not None:
            sweep(shared)  # what the writes of a killed worker left (its task was redone)
    finally:
        for future in futures:
            future.cancel()
        if session is None:  # not in a `use_executor` block: nothing else will use it
            client.close()
            if cluster is not None:
                cluster.close()
            if launcher is not None:
                launcher.close()


def _check_shared(client: Any, folder: Path) -> None:
    """Refuse to start when a worker cannot see the dataset folder."""
    seen = client.run(os.path.isdir, str(folder))
    blind = sorted(w for w, ok in seen.items() if not ok)
    if blind:
        raise ExecutorError(
            f"Dask worker {blind[0]} cannot see {folder}: put the dataset on a filesystem every "
            f"worker mounts at the same path ({len(blind)} of {len(seen)} workers cannot)"
        )


_READY: set[str] = set()
"""The stage states a worker process has set up (by the token scattered with them)."""


def _run_batch(
    batch: list[Any],
    start: tuple[str, Callable[..., None], tuple[Any, ...]],
    work: Callable[[Any], Any],
) -> list[Any]:
    token, init, initargs = start
    if token not in _READY:
        _READY.clear()  # one stage's state at a time per worker
        init(*initargs)
        _READY.add(token)
    return [work(task) for task in batch]


def task_name(task: Any) -> str:
    """Return how a task is named in an error: its frame, or its recording."""
    image = getattr(task, "image", None)
    if image is not None:
        image = Path(image)
        return f"frame {image.parent.name}/{image.stem}"
    recording = getattr(task, "recording", None)
    if recording is not None:
        return f"recording {getattr(recording, 'name', recording)}"
    return f"task {task!r:.60}"


def one_line(err: BaseException) -> str:
    """Return an exception as one line: its message (and its type, when not a user error)."""
    lines = str(err).strip().splitlines()
    text = lines[0] if lines else ""
    if isinstance(err, AutolabelError):
        return text
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


@dataclass(frozen=True)
class Guarded:
    """A task function whose failure on a worker is one line naming the task.

    User errors keep their class (the message gains the frame); OS errors stay OS errors (they
    name their file); anything else becomes an `ExecutorError` with the error's type and first
    line, so the driver shows no remote traceback.
    """

    work: Callable[[Any], Any]

    def __call__(self, task: Any) -> Any:
        """Return `work(task)`; raise its failure as one line naming the task."""
        try:
            return self.work(task)
        except (OSError, KeyboardInterrupt):
            raise
        except Exception as err:
            message = f"{task_name(task)}: {one_line(err)}"
            if isinstance(err, AutolabelError):
                try:
                    failed = type(err)(message)
                except TypeError:  # a subclass with another signature
                    failed = ExecutorError(message)
            else:
                failed = ExecutorError(message)
            raise failed from None


def sweep(root: Path) -> None:
    """Remove the temporaries of writes cut short in the dataset's folders (not its tables).

    Called when every task has finished, so no worker writes any more; the tables' and the
    manifest's temporaries at the top level belong to this process and are left alone.
    """
    if root.is_dir():
        for folder in root.iterdir():
            if folder.is_dir():
                remove_temporaries(folder)
