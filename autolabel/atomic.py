"""Atomic file writes: a temporary file in the same folder, then a rename onto the target.

An interrupted write leaves the target either complete or absent, never half-written. Every
layer that writes files (calibrations, field maps, datasets) goes through here.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` when the block succeeds.

    An error of the operating system that names no file (a full disk during a write, say) is
    raised again naming `path`, so the user learns where it happened.
    """
    target = Path(path)
    tmp_path: Path | None = None
    try:  # made inside: a Ctrl-C that lands on the close must not leave the temporary behind
        with _naming(target):
            fd, tmp_path = _create(target)
            os.close(fd)
            yield tmp_path
            tmp_path.replace(target)
    finally:
        if tmp_path is not None:
            tmp_path.unlink(missing_ok=True)


@contextlib.contextmanager
def _naming(target: Path) -> Iterator[None]:
    """Give an OSError without a file name the name of `target`."""
    try:
        yield
    except OSError as err:
        if err.filename is not None:
            raise
        raise OSError(err.errno, err.strerror or str(err), str(target)) from err


def remove_temporaries(folder: str | Path, *, recursive: bool = True) -> int:
    """Delete the temporary files that writes cut short (a killed process) left under `folder`.

    Returns how many were removed. Only names `atomic_path` makes (`.<name>.<random>.tmp`)
    are touched, in `folder`'s subfolders too unless not `recursive`; call it before a stage
    writes into `folder`, never while another run does.
    """
    root = Path(folder)
    if not root.is_dir():
        return 0
    found = root.rglob(".*.tmp") if recursive else root.glob(".*.tmp")
    stale = [p for p in found if p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return len(stale)


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` atomically.

    What `atomic_path` does, in four system calls (create, write, close, rename): the
    temporary is written through the descriptor that created it (no reopen).
    Masks and views are most of a dataset's writes; the general path spent about twice the
    CPU on each. Neither path syncs to disk: a killed process leaves the target whole or
    absent; a power cut may lose the last seconds' writes, with either (ext4 starts writing
    a file out at the close that follows a truncation, as the old reopen's was, which may
    have narrowed that window; it never closed it).
    """
    target = Path(path)
    tmp: Path | None = None
    try:
        with _naming(target):
            fd, tmp = _create(target)
            try:
                view = memoryview(data).cast("B")
                while view:
                    view = view[os.write(fd, view) :]
            finally:
                os.close(fd)
            tmp.replace(target)
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise


_CREATE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)


def _create(target: Path) -> tuple[int, Path]:
    """Create and open a new temporary `.<name>.<random>.tmp` beside `target` (folder made).

    Its mode is 0o666 less the umask, as an ordinary open() gives; a taken name is redrawn.
    """
    made = False
    while True:
        tmp = target.parent / f".{target.name}.{secrets.token_hex(4)}.tmp"
        try:
            return os.open(tmp, _CREATE, 0o666), tmp
        except FileExistsError:
            continue
        except OSError as err:  # named after its random temporary: name the file written
            if made or not isinstance(err, FileNotFoundError):
                raise OSError(err.errno, err.strerror or str(err), str(target)) from err
            target.parent.mkdir(parents=True, exist_ok=True)
            made = True
