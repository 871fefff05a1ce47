"""MCAP files cut short (a recorder that crashed): read up to the cut, count what was lost.

A complete MCAP file ends with a summary section and a footer, which the indexed readers
(mcap's seeking reader, rosbags) need. A recorder killed mid-drive leaves only the data
section, possibly ending inside a record. `McapSalvage` walks that data section record by
record, as mcap's non-seeking reader does, but stops cleanly at the first record that runs
past the end of the file, and skips a chunk that does not decompress, fails its CRC or does
not parse, counting the messages its message indexes say it held. Messages come in file
order (the order they were recorded), decoded as the indexed readers decode them: ROS 1
profile with mcap's ROS 1 decoder, ROS 2 profile (CDR) with rosbags' typestore.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO

import lz4.frame
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, MessageIndex, Schema
from mcap.records import Message as McapMessage

__all__ = ["MAGIC", "Damage", "McapSalvage", "mcap_complete"]

MAGIC = b"\x89MCAP0\r\n"

_PARSE_ERRORS = (McapError, EOFError, ValueError, struct.error, RuntimeError, zlib.error)


def mcap_complete(path: Path) -> bool:
    """Return whether an MCAP file ends with its footer and closing magic (not cut short)."""
    with path.open("rb") as f:
        f.seek(0, 2)
        size = f.tell()
        if size < 2 * len(MAGIC) + 9 + 20:
            return False
        f.seek(size - len(MAGIC) - 29)
        tail = f.read()
    return tail[-8:] == MAGIC and tail[0] == Opcode.FOOTER


@dataclass
class Damage:
    """What one file lost: where it was cut, and the chunks skipped as damaged."""

    path: str
    size: int
    """File size (bytes)."""
    read_to: int = 0
    """Bytes read as whole records; the file is cut at this offset when `truncated`."""
    truncated: bool = False
    summary_missing: bool = False
    """The messages are whole but the index (summary, footer) after them is missing."""
    damaged_chunks: int = 0
    messages_in_damaged_chunks: int = 0
    """Messages the damaged chunks held, from their message indexes (0 when none follow)."""
    damaged_at: list[int] = field(default_factory=list)
    """Byte offsets of the damaged chunks."""
    messages_without_channel: int = 0
    """Messages skipped because their channel was defined in a damaged chunk."""

    @property
    def bytes_lost(self) -> int:
        """Bytes after the cut: a partial record, whose messages cannot be counted."""
        return self.size - self.read_to if self.truncated else 0

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready record (the manifest's `damage` entry)."""
        return {**asdict(self), "bytes_lost": self.bytes_lost}

    def describe(self) -> str:
        """Return one clause: 'truncated at byte N (M bytes lost), K damaged chunks skipped'."""
        parts = []
        if self.truncated:
            parts.append(
                f"truncated at byte {self.read_to} of {self.size} ({self.bytes_lost} bytes "
                "after the cut lost, their messages uncounted)"
            )
        elif self.summary_missing:
            parts.append(f"index or summary missing after byte {self.read_to} (no message lost)")
        if self.damaged_chunks:
            parts.append(
                f"{self.damaged_chunks} damaged chunk(s) skipped "
                f"({self.messages_in_damaged_chunks} messages)"
            )
        if self.messages_without_channel:
            parts.append(f"{self.messages_without_channel} messages of a lost channel skipped")
        return f"{self.path}: " + ", ".join(parts) if parts else ""


def _chunk_records(chunk: Chunk) -> list[Schema | Channel | McapMessage]:
    """Return the records of one chunk; raise a parse error when it is damaged."""
    if chunk.compression == "lz4":
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "zstd":
        import zstandard  # mcap's own optional dependency

        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"unknown chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise McapError("chunk size does not match its header")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError("chunk CRC mismatch")
    out: list[Schema | Channel | McapMessage] = []
    pos, n = 0, len(data)
    while pos < n:
        if pos + 9 > n:
            raise McapError("chunk ends inside a record")
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        body = data[pos + 9 : pos + 9 + length]
        if len(body) != length:
            raise McapError("chunk ends inside a record")
        record = _parse(opcode, body)
        if record is not None:
            out.append(record)
        pos += 9 + length
    return out


def _parse(opcode: int, body: bytes) -> Schema | Channel | McapMessage | None:
    stream = ReadDataStream(BytesIO(body))
    record: Schema | Channel | McapMessage | None = None
    if opcode == Opcode.SCHEMA:
        record = Schema.read(stream)
    elif opcode == Opcode.CHANNEL:
        record = Channel.read(stream)
    elif opcode == Opcode.MESSAGE:
        record = McapMessage.read(stream, len(body))
    return record


class McapSalvage:
    """The schemas, channels and messages of one MCAP file read without its index.

    `scan()` walks the file once for topics, counts and times (and `damage`); `messages()`
    walks it again for the messages of the channels asked for.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.ranges: dict[int, tuple[int, int]] = {}
        self.damage = Damage(str(path), self.size)
        self.profile = ""

    def scan(self) -> McapSalvage:
        """Read the whole file once: channels, per-channel counts and time ranges, damage."""
        for _, channel, record in self._walk(None, count=True):
            cid = channel.id
            self.counts[cid] = self.counts.get(cid, 0) + 1
            lo, hi = self.ranges.get(cid, (record.log_time, record.log_time))
            self.ranges[cid] = (min(lo, record.log_time), max(hi, record.log_time))
        return self

    def messages(
        self, channel_ids: set[int] | None = None
    ) -> Iterator[tuple[Schema | None, Channel, McapMessage]]:
        """Yield (schema, channel, message) of `channel_ids` (None: all), in file order."""
        yield from self._walk(channel_ids, count=False)

    def _walk(
        self, wanted: set[int] | None, *, count: bool
    ) -> Iterator[tuple[Schema | None, Channel, McapMessage]]:
        with self.path.open("rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise McapError(f"{self.path}: not an MCAP file (bad magic)")
            yield from self._records(f, wanted, count)

    def _records(
        self, f: BinaryIO, wanted: set[int] | None, count: bool
    ) -> Iterator[tuple[Schema | None, Channel, McapMessage]]:
        damage = self.damage
        pos = len(MAGIC)
        in_damaged = False
        while True:
            head = f.read(9)
            if len(head) < 9 or (length := struct.unpack_from("<Q", head, 1)[0]) > (
                self.size - pos - 9
            ):
                if count:  # a clean end without footer still counts as cut short
                    damage.read_to, damage.truncated = pos, True
                return
            opcode = head[0]
            body = f.read(length)
            pos += 9 + length
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                if count:
                    damage.read_to, damage.summary_missing = pos, True
                return
            if opcode == Opcode.HEADER:
                self.profile = self.profile or _header_profile(body)
                continue
            if opcode == Opcode.MESSAGE_INDEX:
                if in_damaged and count:
                    index = MessageIndex.read(ReadDataStream(BytesIO(body)))
                    damage.messages_in_damaged_chunks += len(index.records)
                continue
            in_damaged = False
            try:
                if opcode == Opcode.CHUNK:
                    records = _chunk_records(Chunk.read(ReadDataStream(BytesIO(body))))
                else:
                    one = _parse(opcode, body)
                    records = [] if one is None else [one]
            except _PARSE_ERRORS:
                if opcode != Opcode.CHUNK:
                    raise
                in_damaged = True
                if count:
                    damage.damaged_chunks += 1
                    damage.damaged_at.append(pos - 9 - length)
                continue
            for record in records:
                if isinstance(record, Schema):
                    self.schemas[record.id] = record
                elif isinstance(record, Channel):
                    self.channels[record.id] = record
                elif record.channel_id not in self.channels:
                    if count:
                        damage.messages_without_channel += 1
                elif wanted is None or record.channel_id in wanted:
                    channel = self.channels[record.channel_id]
                    yield self.schemas.get(channel.schema_id), channel, record


def _header_profile(body: bytes) -> str:
    (n,) = struct.unpack_from("<I", body, 0)
    return body[4 : 4 + n].decode("utf-8", "replace")
