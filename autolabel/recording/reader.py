"""Read ROS 1, ROS 2 and MCAP recordings as one time-ordered stream of decoded messages.

Long because the back ends (rosbags, mcap's ROS 1 decoder, a drive's several files, and the
readers of files cut short: `salvage` for MCAP, `bag1` for ROS 1) share one reader interface;
each method is short.

rosbags' `AnyReader` reads ROS 1 bags (plain, bz2, lz4), ROS 2 bag folders and single
`.db3` / `.mcap` files; ROS 1-encoded MCAP, which rosbags refuses, is read with `mcap` and its
ROS 1 decoder. Several files of one drive (split bags) are one `Recording`. Only the
connections asked for are read, message by message, so memory stays bounded. An MCAP file
cut short (no summary, a recorder that crashed) is read up to the cut by `salvage.McapSalvage`,
a ROS 1 bag without its index by `bag1.Bag1Salvage`; what was lost is in
`RecordingReader.damage`.
"""

from __future__ import annotations

import heapq
import sqlite3
import struct
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import suppress
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import CRCValidationError
from mcap_ros1.decoder import DecoderFactory
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces.typing import Typesdict
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype

from autolabel.errors import BagError
from autolabel.recording.bag1 import Bag1Salvage, bag1_indexed
from autolabel.recording.containers import Recording, container_of, group_recordings
from autolabel.recording.salvage import Damage, McapSalvage, mcap_complete
from autolabel.recording.topics import (
    CAMERA_INFO_TYPE,
    IMAGE_TYPES,
    KIND_OPTIONS,
    TopicInfo,
    select_topic,
    topic_kind,
)

__all__ = [
    "CAMERA_INFO_TYPE",
    "IMAGE_TYPES",
    "KIND_OPTIONS",
    "Message",
    "Recording",
    "RecordingReader",
    "TopicInfo",
    "container_of",
    "group_recordings",
    "select_topic",
    "topic_kind",
]

_READ_ERRORS = (
    AnyReaderError, Reader1Error, Reader2Error, McapError, CRCValidationError, sqlite3.Error,
    EOFError, struct.error,
)  # fmt: skip


MAGIC = {".bag": b"#ROSBAG V", ".mcap": b"\x89MCAP0\r\n", ".db3": b"SQLite format 3\x00"}
"""The first bytes of each container's files."""


def check_magic(path: Path) -> None:
    """Raise a one-line BagError when a file is no recording at all (wrong first bytes)."""
    want = MAGIC.get(path.suffix.lower())
    if want is None or not path.is_file():
        return
    with path.open("rb") as f:
        head = f.read(len(want))
    if head != want:
        kind = {".bag": "ROS 1 bag", ".mcap": "MCAP file", ".db3": "ROS 2 SQLite bag"}
        raise BagError(
            f"{path}: not a {kind[path.suffix.lower()]} (it does not start with {want!r}); "
            "give a .bag, .mcap or ROS 2 bag folder"
        )


class Message(NamedTuple):
    """One message, decoded; `msg` is None and `error` says why when it cannot be decoded."""

    topic: str
    msgtype: str
    receive_ns: int
    msg: Any
    error: str | None = None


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
        self.end_ns = 0
        """Receive time of the recording's last message (ns)."""
        self._parts: list[RecordingReader] = []
        self._owner: dict[str, list[RecordingReader]] = {}
        self._salvage: list[McapSalvage] = []
        self._bag1: list[Bag1Salvage] = []
        self._typestore: Any = None
        self.damage: list[Damage] = []
        """What each file cut short or damaged lost (empty for intact recordings)."""

    def _error(self, err: BaseException, doing: str) -> BagError:
        hint = {
            "ros1": "if it was cut short, run 'rosbag reindex' on it",
            "ros1-mcap": "if it was cut short, run 'mcap recover' on it",
            "ros2": "if it was cut short, repair it ('mcap recover' for .mcap, "
            "sqlite3's .recover for .db3)",
        }[self.recording.container]
        if self.recording.container == "ros2":
            suffixes = {p.suffix for p in self.recording.paths}
            storage = {s for s in (".mcap", ".db3") if s in suffixes}
            if storage == {".mcap"}:
                hint = "if it was cut short, repair it with 'mcap recover'"
            elif storage == {".db3"}:
                hint = "if it was cut short, repair it with sqlite3's .recover"
        detail = str(err).strip().rstrip(".") or type(err).__name__
        return BagError(f"{self.recording}: cannot {doing} ({detail}); {hint}")

    def __enter__(self) -> RecordingReader:
        for path in self.recording.paths:
            check_magic(path)
        try:
            cut = self._cut_mcaps()
            if self.recording.parts:
                self._open_parts()
            elif cut:
                self._open_salvage(cut)
            elif self.recording.container == "ros1" and not all(
                bag1_indexed(p) for p in self.recording.paths
            ):
                self._open_bag1()
            elif self.recording.container == "ros1-mcap":
                self._open_mcap()
            else:
                self._open_rosbags()
        except (*_READ_ERRORS, TypesysError, KeyError, UnicodeDecodeError) as err:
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
        for part in self._parts:
            part.close()
        self._parts = []
        if self._any is not None:
            any_reader, self._any = self._any, None
            if any_reader.stack is not None:
                any_reader.close()
        for f in self._mcap_files:
            f.close()
        self._mcap_files, self._mcap_readers = [], []
        self._salvage, self._bag1 = [], []

    def _cut_mcaps(self) -> list[Path]:
        """Return the MCAP files of the recording when one of them is cut short, else []."""
        files = self._mcap_paths()
        return files if any(not mcap_complete(p) for p in files) else []

    def _open_salvage(self, paths: list[Path]) -> None:
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        for path in paths:
            salvage = McapSalvage(path).scan()
            self._salvage.append(salvage)
            for cid, channel in salvage.channels.items():
                schema = salvage.schemas.get(channel.schema_id)
                types[channel.topic] = normalize_msgtype(schema.name) if schema else "(no schema)"
                counts[channel.topic] = counts.get(channel.topic, 0) + salvage.counts.get(cid, 0)
            if salvage.damage.describe():
                self.damage.append(salvage.damage)
        self.topics = {t: TopicInfo(t, types[t], counts[t]) for t in sorted(types)}
        spans = [r for s in self._salvage for r in s.ranges.values()]
        self.start_ns = min((lo for lo, _ in spans), default=0)
        self.end_ns = max((hi for _, hi in spans), default=0)
        if self.recording.container != "ros1-mcap":
            store = get_typestore(Stores.LATEST)
            if self.extra_types:
                store.register(self.extra_types)
            for salvage in self._salvage:
                for schema in salvage.schemas.values():
                    if schema.encoding != "ros2msg":
                        continue
                    name = normalize_msgtype(schema.name)
                    try:
                        store.register(get_types_from_msg(schema.data.decode(), name))
                    except (TypesysError, UnicodeDecodeError):
                        continue  # the store's own definition stays
            self._typestore = store

    def _open_rosbags(self) -> None:
        ros1 = self.recording.container == "ros1"
        default = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
        if self.extra_types:
            default.register(self.extra_types)
        reader = AnyReader(list(self.recording.paths), default_typestore=default)
        reader.open()
        self._any = reader
        self.start_ns = reader.start_time if reader.message_count else 0
        self.end_ns = reader.end_time if reader.message_count else 0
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
        ends: list[int] = []
        for path in self.recording.paths:
            f = path.open("rb")
            self._mcap_files.append(f)
            reader = make_reader(f, validate_crcs=True)  # a damaged chunk raises, never decodes
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:  # written without one
                for opened in self._mcap_files:
                    opened.close()
                self._mcap_files, self._mcap_readers = [], []
                self._open_salvage(list(self.recording.paths))
                return
            self._mcap_readers.append(reader)
            if summary.statistics.message_count:
                starts.append(summary.statistics.message_start_time)
                ends.append(summary.statistics.message_end_time)
            for cid, channel in summary.channels.items():
                schema = summary.schemas.get(channel.schema_id)
                msgtype = normalize_msgtype(schema.name) if schema else "(no schema)"
                types[channel.topic] = msgtype
                n = summary.statistics.channel_message_counts.get(cid, 0)
                counts[channel.topic] = counts.get(channel.topic, 0) + n
        self.topics = {t: TopicInfo(t, types[t], counts[t]) for t in sorted(types)}
        self.start_ns = min(starts, default=0)
        self.end_ns = max(ends, default=0)

    def _open_bag1(self) -> None:
        """ROS 1 bags without their index: walk their chunks (see `bag1`)."""
        store = get_typestore(Stores.ROS1_NOETIC)
        if self.extra_types:
            store.register(self.extra_types)
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        for path in self.recording.paths:
            bag = Bag1Salvage(path).scan()
            self._bag1.append(bag)
            for cid, conn in bag.connections.items():
                msgtype = normalize_msgtype(conn.msgtype)
                types[conn.topic] = msgtype
                counts[conn.topic] = counts.get(conn.topic, 0) + bag.counts.get(cid, 0)
                if conn.msgdef and msgtype not in store.fielddefs:
                    with suppress(TypesysError):  # check_decodable names the type
                        store.register(get_types_from_msg(conn.msgdef, msgtype))
            if bag.damage.describe():
                self.damage.append(bag.damage)
        self.topics = {t: TopicInfo(t, types[t], counts[t]) for t in sorted(types)}
        spans = [r for b in self._bag1 for r in b.ranges.values()]
        self.start_ns = min((lo for lo, _ in spans), default=0)
        self.end_ns = max((hi for _, hi in spans), default=0)
        self._typestore = store

    def _bag1_messages(self, topics: Sequence[str]) -> Iterator[Message]:
        store = self._typestore
        streams = []
        for bag in self._bag1:
            ids = {cid for cid, c in bag.connections.items() if c.topic in set(topics)}

            def stream(b: Bag1Salvage = bag, wanted: set[int] = ids) -> Iterator[Message]:
                for cid, t, raw in b.messages(wanted):
                    conn = b.connections[cid]
                    msgtype = normalize_msgtype(conn.msgtype)
                    try:
                        msg = store.deserialize_ros1(raw, msgtype)
                    except Exception as err:  # bad bytes raise anything
                        yield Message(conn.topic, msgtype, t, None, str(err) or type(err).__name__)
                        continue
                    yield Message(conn.topic, msgtype, t, msg)

            streams.append(stream())
        yield from heapq.merge(*streams, key=lambda m: m.receive_ns)

    def _open_parts(self) -> None:
        """Open each file of a drive; a topic autolabel reads may come from one file only."""
        try:
            self._join_parts()
        except BagError:
            self.close()
            raise

    def _join_parts(self) -> None:
        for rec in self.recording.parts:
            part = RecordingReader(rec, self.extra_types)
            self._parts.append(part.__enter__())
        for part in self._parts:
            for name, info in part.topics.items():
                owners = self._owner.setdefault(name, [])
                if info.kind is not None and info.msgcount:
                    for other in owners:
                        _refuse_overlap(name, other, part)
                owners.append(part)
                count = info.msgcount + (self.topics[name].msgcount if name in self.topics else 0)
                self.topics[name] = info._replace(msgcount=count)
        self.start_ns = min(p.start_ns for p in self._parts)
        self.end_ns = max(p.end_ns for p in self._parts)
        self.damage = [d for p in self._parts for d in p.damage]

    def topic(self, name: str) -> TopicInfo:
        """Return one topic, or raise BagError listing the topics there are."""
        if name not in self.topics:
            listing = ", ".join(f"{t.name} ({t.msgtype})" for t in self.topics.values())
            raise BagError(f"{self.recording}: no topic {name!r}; topics: {listing or 'none'}")
        return self.topics[name]

    def check_decodable(self, name: str) -> None:
        """Raise BagError when the messages of topic `name` cannot be decoded."""
        info = self.topic(name)
        if self._parts:
            for part in self._owner[name]:
                part.check_decodable(name)
            return
        store = self._any.typestore if self._any is not None else self._typestore
        if store is not None and info.msgtype not in store.fielddefs:
            raise BagError(
                f"{self.recording}: topic {name} has type {info.msgtype}, whose definition the "
                "recording does not carry; give its .msg files with --msg-dir DIR"
            )

    def messages(
        self, topics: Sequence[str], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[Message]:
        """Yield the messages of `topics` in receive-time order, decoded.

        A message that does not decode is yielded with `msg=None` and the reason in `error`;
        a container that cannot be read any further raises BagError. With `start_ns` and
        `stop_ns`, only messages received in [start_ns, stop_ns): intact containers seek to
        them through their index, salvaged ones (cut short, damaged) are read and filtered.
        """
        for name in topics:
            self.check_decodable(name)
        lo = -(2**63) if start_ns is None else start_ns
        hi = 2**63 if stop_ns is None else stop_ns
        if self._parts:
            streams = [
                p.messages([t for t in topics if p in self._owner[t]], start_ns, stop_ns)
                for p in self._parts
            ]
            yield from heapq.merge(*streams, key=lambda m: m.receive_ns)
            return
        # What was yielded before a damaged chunk, as a count: one topic may hold two messages
        # of one stamp, and the walk after the damage must skip only as many as were yielded.
        done: Counter[tuple[str, int]] = Counter()
        try:
            if self._any is not None:
                stream = self._rosbags_messages(topics, start_ns, stop_ns)
            elif self._salvage:
                stream = self._salvage_messages(topics)
            elif self._bag1:
                stream = self._bag1_messages(topics)
            else:
                stream = self._mcap_messages(topics, start_ns, stop_ns)
            for m in stream:
                done[m.topic, m.receive_ns] += 1
                if lo <= m.receive_ns < hi:
                    yield m
        except (*_READ_ERRORS, RuntimeError) as err:  # lz4/zstd raise RuntimeError
            mcaps = self._mcap_paths()
            if self._salvage or self._bag1 or not mcaps:
                if isinstance(err, RuntimeError):  # not a decompressor's: a bug, shown as one
                    raise
                raise self._error(err, "read messages") from err
            # A whole MCAP with a damaged chunk: walk it in file order, skipping and counting
            # the damage, and yield what the index had not reached yet.
            self.close()
            self._open_salvage(mcaps)
            for m in self._salvage_messages(topics):
                if done[m.topic, m.receive_ns] > 0:
                    done[m.topic, m.receive_ns] -= 1
                elif lo <= m.receive_ns < hi:
                    yield m

    def _mcap_paths(self) -> list[Path]:
        """Return the recording's MCAP files (inside ROS 2 bag folders too)."""
        files: list[Path] = []
        for path in self.recording.paths:
            if path.is_dir():
                files.extend(sorted(path.glob("*.mcap")))
            elif path.suffix == ".mcap":
                files.append(path)
        return files

    def _rosbags_messages(
        self, topics: Sequence[str], start_ns: int | None = None, stop_ns: int | None = None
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
        self, topics: Sequence[str], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[Message]:
        factory = DecoderFactory()
        streams = []
        for reader in self._mcap_readers:
            decoders: dict[int, Callable[[bytes], Any] | None] = {}

            def stream(r: Any = reader, d: dict[int, Any] = decoders) -> Iterator[Message]:
                span = r.iter_messages(
                    topics=list(topics), starting_at=start_ns, ending_before=stop_ns
                )
                for schema, channel, record in span:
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

    def _salvage_messages(self, topics: Sequence[str]) -> Iterator[Message]:
        factory = DecoderFactory()
        store = self._typestore
        streams = []
        for salvage in self._salvage:
            ids = {cid for cid, c in salvage.channels.items() if c.topic in set(topics)}

            def stream(s: McapSalvage = salvage, wanted: set[int] = ids) -> Iterator[Message]:
                decoders: dict[int, Callable[[bytes], Any] | None] = {}
                for schema, channel, record in s.messages(wanted):
                    msgtype = normalize_msgtype(schema.name) if schema else "(no schema)"
                    try:
                        if store is not None:
                            msg = store.deserialize_cdr(record.data, msgtype)
                        else:
                            if channel.id not in decoders:
                                decoders[channel.id] = factory.decoder_for(
                                    channel.message_encoding, schema
                                )
                            decoder = decoders[channel.id]
                            if decoder is None:
                                raise ValueError(
                                    f"no ROS 1 decoder for encoding {channel.message_encoding!r}"
                                )
                            msg = decoder(record.data)
                    except Exception as err:  # genpy and CDR raise anything on bad bytes
                        error = str(err) or type(err).__name__
                        yield Message(channel.topic, msgtype, record.log_time, None, error)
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
        if self._parts:
            for part in self._parts:
                for name, (lo, hi) in part.time_ranges(advance).items():
                    a, b = ranges.get(name, (lo, hi))
                    ranges[name] = (min(a, lo), max(b, hi))
            return ranges

        def note(topic: str, t: int) -> None:
            lo, hi = ranges.get(topic, (t, t))
            ranges[topic] = (min(lo, t), max(hi, t))

        try:
            if self._bag1:
                for bag in self._bag1:
                    for cid, (lo, hi) in bag.ranges.items():
                        note(bag.connections[cid].topic, lo)
                        note(bag.connections[cid].topic, hi)
                        if advance:
                            advance(bag.counts[cid])
            elif self._any is not None and self.recording.container == "ros1":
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
            elif self._salvage:
                for salvage in self._salvage:
                    for cid, (lo, hi) in salvage.ranges.items():
                        note(salvage.channels[cid].topic, lo)
                        note(salvage.channels[cid].topic, hi)
                        if advance:
                            advance(salvage.counts[cid])
            else:
                for reader in self._mcap_readers:
                    for _, channel, record in reader.iter_messages(log_time_order=False):
                        note(channel.topic, record.log_time)
                        if advance:
                            advance(1)
        except _READ_ERRORS as err:
            raise self._error(err, "read messages") from err
        return ranges


def _refuse_overlap(topic: str, a: RecordingReader, b: RecordingReader) -> None:
    """Raise BagError when `topic` has overlapping messages in two files of one drive."""
    ra, rb = a.time_ranges().get(topic), b.time_ranges().get(topic)
    if ra and rb and ra[0] <= rb[1] and rb[0] <= ra[1]:
        raise BagError(
            f"{a.recording} and {b.recording} both hold {topic} over the same time; one drive "
            "needs each topic from one file: give only one of them, or extract them separately"
        )
