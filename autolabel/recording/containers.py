"""Recordings on disk: which container a path is, and which files make one drive.

A drive recorded with `rosbag record --split` is several `<stem>_<N>.bag` files; a ROS 2 bag
folder lists its storage files in `metadata.yaml`. Both are one `Recording`; different
drives stay separate.
"""

from __future__ import annotations

import glob
import re
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from autolabel.errors import BagError

__all__ = ["Recording", "container_of", "expand_recordings", "group_recordings"]


@dataclass(frozen=True)
class Recording:
    """One drive: one or more files (split bags) read as one stream."""

    name: str
    paths: tuple[Path, ...]
    container: str
    """'ros1', 'ros2' (bag folder, .db3 or ros2-profile .mcap) or 'ros1-mcap'; a drive of
    several files joins its parts' containers with '+'."""
    parts: tuple[Recording, ...] = ()
    """The files of a drive recorded in several overlapping files (see `recording.drive`)."""

    def __str__(self) -> str:
        return ", ".join(str(p) for p in self.paths)


def _mcap_profile(path: Path) -> str:
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            profile = reader.get_header().profile
            if profile:
                return profile
            summary = reader.get_summary()
            encodings = (
                {c.message_encoding for c in summary.channels.values()} if summary else set()
            )
    except (McapError, EOFError, ValueError, struct.error) as err:
        raise BagError(
            f"{path}: not a readable MCAP file ({err}); check the file is complete"
        ) from err
    return "ros1" if "ros1" in encodings else "ros2"


def container_of(path: Path) -> str:
    """Return the container of one recording path, or raise BagError saying what is wrong."""
    if not path.exists():
        raise BagError(f"{path}: recording not found")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2"
        inside = sorted(p.name for p in path.iterdir() if p.suffix in {".db3", ".mcap"})
        if inside:
            raise BagError(
                f"{path}: ROS 2 bag folder without metadata.yaml; restore it, or give the "
                f"storage file(s) inside directly ({', '.join(inside)})"
            )
        raise BagError(f"{path}: folder is not a ROS 2 bag (no metadata.yaml)")
    if path.suffix == ".bag":
        return "ros1"
    if path.suffix == ".db3":
        return "ros2"
    if path.suffix == ".mcap":
        return "ros1-mcap" if _mcap_profile(path) == "ros1" else "ros2"
    raise BagError(
        f"{path}: not a recording (expected a .bag, .db3 or .mcap file or a ROS 2 bag folder)"
    )


_SPLIT = re.compile(r"^(?P<stem>.+?)_(?P<index>\d+)$")


def group_recordings(paths: Iterable[str | Path]) -> list[Recording]:
    """Group recording paths into drives: files named `<stem>_<N>` beside each other are one.

    `rosbag record --split` names its files `<stem>_0.bag`, `<stem>_1.bag`, ...; ROS 2 writes
    `<stem>_0.db3`, ... inside one bag folder (read through its metadata.yaml). Recordings
    keep the order of their first file; names are made unique with a numeric suffix.
    """
    groups: dict[tuple[Path, str, str], list[tuple[int, Path]]] = {}
    seen: set[Path] = set()
    for raw in paths:
        path = Path(raw)
        if path.resolve() in seen:
            continue  # the same file given twice
        seen.add(path.resolve())
        container = container_of(path)
        name = path.name if path.is_dir() else path.stem
        index = 0
        match = _SPLIT.match(name)
        if match and not path.is_dir():
            name, index = match["stem"], int(match["index"])
        key = (path.parent.resolve(), name, container)
        groups.setdefault(key, []).append((index, path))
    recordings: list[Recording] = []
    used: set[str] = set()
    for (_, name, container), members in groups.items():
        unique, n = name, 2
        while unique in used:
            unique, n = f"{name}-{n}", n + 1
        used.add(unique)
        ordered = tuple(p for _, p in sorted(members, key=lambda m: m[0]))
        recordings.append(Recording(unique, ordered, container))
    return recordings


def expand_recordings(
    arguments: Iterable[str | Path], listing: str | Path | None = None
) -> list[Path]:
    """Return the recording paths named by command-line arguments and a listing file.

    An argument that is no existing path but holds a glob pattern (`*`, `?`, `[`) stands for
    the paths it matches, sorted (quote it so the shell leaves it alone: `'drives/*.bag'`).
    The listing holds one path or pattern a line (blank lines and `#` comments skipped),
    relative to the listing's folder. Listed paths come after the arguments; repeats go.

    Raises:
        BagError: for a pattern that matches nothing, or a listing that cannot be read.
    """
    named: list[tuple[str, Path | None]] = [(str(a), None) for a in arguments]
    if listing is not None:
        where = Path(listing)
        try:
            lines = where.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as err:
            raise BagError(f"{where}: cannot read the list of recordings: {err}") from err
        for line in lines:
            text = line.split("#", 1)[0].strip()
            if text:
                named.append((text, where.parent))
    out: list[Path] = []
    seen: set[Path] = set()
    for text, base in named:
        path = Path(text) if base is None or Path(text).is_absolute() else base / text
        if path.exists() or not glob.has_magic(str(path)):
            matches = [path]
        else:
            # glob.glob: Path.glob takes no absolute pattern
            matches = [Path(m) for m in sorted(glob.glob(str(path)))]  # noqa: PTH207
            if not matches:
                raise BagError(f"{text}: no recording matches this pattern")
        for m in matches:
            if m not in seen:
                seen.add(m)
                out.append(m)
    return out
