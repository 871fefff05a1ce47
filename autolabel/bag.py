"""Read ROS 1, ROS 2 and MCAP recordings as one time-ordered stream of decoded messages.

rosbags' `AnyReader` reads ROS 1 bags (plain, bz2, lz4), ROS 2 bag folders and single
`.db3` / `.mcap` files; ROS 1-encoded MCAP, which rosbags refuses, is read with `mcap` and its
ROS 1 decoder. Several files of one drive (split bags) are one `Recording`. Only the
connections asked for are read, message by message, so memory stays bounded.
"""

from __future__ import annotations

import heapq
import re
import sqlite3
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces.typing import Typesdict
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore
from rosbags.typesys.msg import normalize_msgtype

from autolabel.errors import BagError
from autolabel.gnss import FIX_TYPE, HEADING_KINDS_BY_TYPE

__all__ = [
    "IMAGE_TYPES",
    "Message",
    "Recording",
    "RecordingReader",
    "TopicInfo",
    "group_recordings",
    "open_recording",
    "select_topic",
    "topic_kind",
]

IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"})
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
KIND_OPTIONS = {
    "image": "--image-topic",
    "camera_info": "[camera].info_topic",
    "fix": "--fix-topic",
    "heading": "--heading-topic",
}
_READ_ERRORS = (AnyReaderError, Reader1Error, Reader2Error, McapError, sqlite3.Error, EOFError)


def topic_kind(msgtype: str) -> str | None:
    """Return 'image', 'camera_info', 'fix', 'heading' or None for a message type."""
    if msgtype in IMAGE_TYPES:
        return "image"
    if msgtype == CAMERA_INFO_TYPE:
        return "camera_info"
    if msgtype == FIX_TYPE:
        return "fix"
    if msgtype in HEADING_KINDS_BY_TYPE:
        return "heading"
    return None


class TopicInfo(NamedTuple):
    """One topic of a recording."""

    name: str
    msgtype: str
    """Normalised type name, e.g. 'sensor_msgs/msg/NavSatFix'."""
    count: int

    @property
    def kind(self) -> str | None:
        """What autolabel uses the topic for, or None."""
        return topic_kind(self.msgtype)


class Message(NamedTuple):
    """One message, decoded; `msg` is None and `error` says why when it cannot be decoded."""

    topic: str
    msgtype: str
    receive_ns: int
    msg: Any
    error: str | None = None


@dataclass(frozen=True)
class Recording:
    """One drive: one or more files (split bags) read as one stream."""

    name: str
    paths: tuple[Path, ...]
    container: str
    """'ros1', 'ros2' (bag folder, .db3 or ros2-profile .mcap) or 'ros1-mcap'."""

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
    except (McapError, EOFError, ValueError) as err:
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
    for raw in paths:
        path = Path(raw)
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


class RecordingReader:
    """Topics and decoded messages of one `Recording`; use as a context manager.

    Args:
        recording: The recording to read.
        extra_types: Message definitions for ROS 2 bags that carry none (`--msg-dir`).
    """

    def __init__(self, recording: Recording, extra_types: Typesdict | None = None) -> None:
        self.recording = recording
        self.extra_types = extra_types or {}
        self._any: AnyReader | None = None
        self._mcap_files: list[Any] = []
        self._mcap_readers: list[Any] = []
        self.topics: dict[str, TopicInfo] = {}
        self.start_ns = 0
        """Receive time of the recording's first message (ns)."""

    def _error(self, err: BaseException, doing: str) -> BagError:
        hint = {
            "ros1": "if the recording was cut short, run 'rosbag reindex' on it",
            "ros1-mcap": "if the recording was cut short, run 'mcap recover' on it",
            "ros2": "if the recording was cut short, re-export it (e.g. 'ros2 bag convert')",
        }[self.recording.container]
        detail = str(err).strip().rstrip(".") or type(err).__name__
        return BagError(f"{self.recording}: cannot {doing} ({detail}); {hint}")

    def __enter__(self) -> RecordingReader:
        try:
            if self.recording.container == "ros1-mcap":
                self._open_mcap()
            else:
                self._open_rosbags()
        except (*_READ_ERRORS, TypesysError, KeyError) as err:
            self.close()
            raise self._error(err, "open the recording") from err
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close every file."""
        if self._any is not None:
            any_reader, self._any = self._any, None
            if any_reader.stack is not None:
                any_reader.close()
        for f in self._mcap_files:
            f.close()
        self._mcap_files, self._mcap_readers = [], []

    def _open_rosbags(self) -> None:
        ros1 = self.recording.container == "ros1"
        default = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
        if self.extra_types:
            default.register(self.extra_types)
        reader = AnyReader(list(self.recording.paths), default_typestore=default)
        reader.open()
        self._any = reader
        self.start_ns = reader.start_time if reader.message_count else 0
        for name, info in reader.topics.items():
            if info.msgtype is not None:
                self.topics[name] = TopicInfo(name, info.msgtype, info.msgcount)
        if self.extra_types:
            # Bags that carry definitions ignore the default typestore; add --msg-dir types.
            missing = {
                k: v for k, v in self.extra_types.items() if k not in reader.typestore.fielddefs
            }
            if missing:
                reader.typestore.register(missing)

    def _open_mcap(self) -> None:
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        starts: list[int] = []
        for path in self.recording.paths:
            f = path.open("rb")
            self._mcap_files.append(f)
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise McapError("no summary section")
            self._mcap_readers.append(reader)
            if summary.statistics.message_count:
                starts.append(summary.statistics.message_start_time)
            for cid, channel in summary.channels.items():
                schema = summary.schemas.get(channel.schema_id)
                msgtype = normalize_msgtype(schema.name) if schema else "(no schema)"
                types[channel.topic] = msgtype
                n = summary.statistics.channel_message_counts.get(cid, 0)
                counts[channel.topic] = counts.get(channel.topic, 0) + n
        self.topics = {t: TopicInfo(t, types[t], counts[t]) for t in sorted(types)}
        self.start_ns = min(starts, default=0)

    def topic(self, name: str) -> TopicInfo:
        """Return one topic, or raise BagError listing the topics there are."""
        if name not in self.topics:
            listing = ", ".join(f"{t.name} ({t.msgtype})" for t in self.topics.values())
            raise BagError(f"{self.recording}: no topic {name!r}; topics: {listing or 'none'}")
        return self.topics[name]

    def check_decodable(self, name: str) -> None:
        """Raise BagError when the messages of topic `name` cannot be decoded."""
        info = self.topic(name)
        if self._any is not None and info.msgtype not in self._any.typestore.fielddefs:
            raise BagError(
                f"{self.recording}: topic {name} has type {info.msgtype}, whose definition the "
                "recording does not carry; give its .msg files with --msg-dir DIR"
            )

    def messages(
        self, topics: Sequence[str], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[Message]:
        """Yield the messages of `topics` in receive-time order, decoded.

        A message that does not decode is yielded with `msg=None` and the reason in `error`;
        a container that cannot be read any further raises BagError.
        """
        for name in topics:
            self.check_decodable(name)
        try:
            if self._any is not None:
                yield from self._rosbags_messages(topics, start_ns, stop_ns)
            else:
                yield from self._mcap_messages(topics, start_ns, stop_ns)
        except _READ_ERRORS as err:
            raise self._error(err, "read messages") from err

    def _rosbags_messages(
        self, topics: Sequence[str], start_ns: int | None, stop_ns: int | None
    ) -> Iterator[Message]:
        reader = self._any
        assert reader is not None
        wanted = set(topics)
        connections = [c for c in reader.connections if c.topic in wanted]
        if not connections:
            return
        for conn, t, raw in reader.messages(connections=connections, start=start_ns, stop=stop_ns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except (AnyReaderError, SerdeError, ValueError, IndexError, UnicodeDecodeError) as err:
                yield Message(conn.topic, conn.msgtype, t, None, str(err) or type(err).__name__)
                continue
            yield Message(conn.topic, conn.msgtype, t, msg)

    def _mcap_messages(
        self, topics: Sequence[str], start_ns: int | None, stop_ns: int | None
    ) -> Iterator[Message]:
        factory = DecoderFactory()
        streams = []
        for reader in self._mcap_readers:
            decoders: dict[int, Callable[[bytes], Any] | None] = {}

            def stream(r: Any = reader, d: dict[int, Any] = decoders) -> Iterator[Message]:
                for schema, channel, record in r.iter_messages(
                    topics=list(topics), start_time=start_ns, end_time=stop_ns
                ):
                    msgtype = normalize_msgtype(schema.name) if schema else "(no schema)"
                    try:
                        if channel.id not in d:
                            d[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                        decoder = d[channel.id]
                        if decoder is None:
                            raise ValueError(
                                f"no ROS 1 decoder for encoding {channel.message_encoding!r}"
                            )
                        msg = decoder(record.data)
                    except Exception as err:  # genpy raises anything on bad bytes
                        yield Message(
                            channel.topic,
                            msgtype,
                            record.log_time,
                            None,
                            str(err) or type(err).__name__,
                        )
                        continue
                    yield Message(channel.topic, msgtype, record.log_time, msg)

            streams.append(stream())
        yield from heapq.merge(*streams, key=lambda m: m.receive_ns)

    def time_ranges(
        self, advance: Callable[[int], None] | None = None
    ) -> dict[str, tuple[int, int]]:
        """Return (first, last) receive time (ns) of every topic with messages.

        ROS 1 bags answer from their index; other containers are scanned without decoding.
        """
        ranges: dict[str, tuple[int, int]] = {}

        def note(topic: str, t: int) -> None:
            lo, hi = ranges.get(topic, (t, t))
            ranges[topic] = (min(lo, t), max(hi, t))

        try:
            if self._any is not None and self.recording.container == "ros1":
                for reader in self._any.readers:
                    for conn in reader.connections:
                        index = reader.indexes.get(conn.id, [])  # type: ignore[union-attr]
                        if index:
                            note(conn.topic, index[0].time)
                            note(conn.topic, index[-1].time)
                            if advance:
                                advance(len(index))
            elif self._any is not None:
                for conn, t, _ in self._any.messages():
                    note(conn.topic, t)
                    if advance:
                        advance(1)
            else:
                for reader in self._mcap_readers:
                    for _, channel, record in reader.iter_messages(log_time_order=False):
                        note(channel.topic, record.log_time)
                        if advance:
                            advance(1)
        except _READ_ERRORS as err:
            raise self._error(err, "read messages") from err
        return ranges


def open_recording(recording: Recording, extra_types: Typesdict | None = None) -> RecordingReader:
    """Return a `RecordingReader` (enter it with `with`)."""
    return RecordingReader(recording, extra_types)


def _listing(topics: Iterable[TopicInfo]) -> str:
    return ", ".join(f"{t.name} ({t.msgtype}, {t.count})" for t in topics)


def select_topic(
    recording: Recording,
    topics: dict[str, TopicInfo],
    kind: str,
    requested: str | None,
) -> str | None:
    """Return the topic of `kind` to use: `requested`, else the only candidate, else None.

    Raises:
        BagError: when `requested` is missing, of the wrong type or empty, or when several
            candidates exist and none was requested (the message lists them).
    """
    option = KIND_OPTIONS[kind]
    candidates = [t for t in topics.values() if t.kind == kind]
    if requested is not None:
        if requested not in topics:
            raise BagError(
                f"{recording}: no topic {requested!r} ({option}); "
                f"{kind} topics: {_listing(candidates) or 'none'}"
            )
        info = topics[requested]
        if info.kind != kind:
            raise BagError(
                f"{recording}: topic {requested} is {info.msgtype}, not a {kind} topic; "
                f"{kind} topics: {_listing(candidates) or 'none'}"
            )
        if info.count == 0:
            others = [t for t in candidates if t.count and t.name != requested]
            raise BagError(
                f"{recording}: topic {requested} has no messages; choose another with {option}"
                f" ({_listing(others) or 'no other candidates'})"
            )
        return requested
    usable = [t for t in candidates if t.count > 0]
    if len(usable) == 1:
        return usable[0].name
    if not usable:
        return None
    raise BagError(
        f"{recording}: {len(usable)} {kind} topics, choose one with {option}: {_listing(usable)}"
    )
