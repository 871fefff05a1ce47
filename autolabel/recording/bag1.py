"""ROS 1 bags without their index (`rosbag record` killed): read the chunks up to the cut.

rosbags reads indexed bags only. A recorder that died leaves a bag whose header's
`index_pos` is 0 (or points past the end of a file cut short) but whose chunks are whole up
to the cut. `Bag1Salvage` walks the records from the start (format 2.0: a header of
`len=value` fields, then the data), reads each chunk (none, bz2 or lz4) and its connection and
message records, stops at the first record that runs past the end of the file, and skips a
chunk that does not decompress or parse, counting the messages its index records held.
ROS 1 bags carry no checksum: a damaged uncompressed chunk that still parses is not noticed.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO, NamedTuple

import lz4.frame

from autolabel.recording.salvage import Damage

__all__ = ["Bag1Salvage", "Connection1", "bag1_indexed"]

VERSION = b"#ROSBAG V2.0\n"
OP_MSG, OP_BAG, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONN = 2, 3, 4, 5, 6, 7


class Connection1(NamedTuple):
    """One connection record: its topic, type and message definition."""

    topic: str
    msgtype: str
    msgdef: str


def _fields(header: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos, n = 0, len(header)
    while pos + 4 <= n:
        (size,) = struct.unpack_from("<I", header, pos)
        field = header[pos + 4 : pos + 4 + size]
        if len(field) != size:
            raise ValueError("record header ends inside a field")
        name, sep, value = field.partition(b"=")
        if not sep:
            raise ValueError("record header field without '='")
        out[name.decode("ascii", "replace")] = value
        pos += 4 + size
    if pos != n:
        raise ValueError("record header ends inside a field length")
    return out


def _records(buf: bytes) -> Iterator[tuple[dict[str, bytes], bytes]]:
    """Yield (header fields, data) of every record of a chunk's contents; raise when cut."""
    pos, n = 0, len(buf)
    while pos < n:
        if pos + 4 > n:
            raise ValueError("chunk ends inside a record")
        (hlen,) = struct.unpack_from("<I", buf, pos)
        header = buf[pos + 4 : pos + 4 + hlen]
        pos += 4 + hlen
        if len(header) != hlen or pos + 4 > n:
            raise ValueError("chunk ends inside a record")
        (dlen,) = struct.unpack_from("<I", buf, pos)
        data = buf[pos + 4 : pos + 4 + dlen]
        if len(data) != dlen:
            raise ValueError("chunk ends inside a record")
        pos += 4 + dlen
        yield _fields(header), data


def bag1_indexed(path: Path) -> bool:
    """Return whether a ROS 1 bag's header points at an index inside the file."""
    with path.open("rb") as f:
        if f.read(len(VERSION)) != VERSION:
            return True  # not ours to judge: rosbags says what is wrong
        try:
            record = _read_top(f, path.stat().st_size, len(VERSION))
        except ValueError:
            return True
    if record is None or record[0].get("op") != bytes([OP_BAG]):
        return True
    raw = record[0].get("index_pos", b"")
    index_pos = struct.unpack("<Q", raw)[0] if len(raw) == 8 else 0
    return 0 < index_pos < path.stat().st_size


def _read_top(f: BinaryIO, size: int, pos: int) -> tuple[dict[str, bytes], bytes, int] | None:
    """Read one top-level record at `pos`; None when it runs past the end of the file."""
    head = f.read(4)
    if len(head) < 4:
        return None
    (hlen,) = struct.unpack("<I", head)
    if pos + 8 + hlen > size:
        return None
    header = f.read(hlen)
    (dlen,) = struct.unpack("<I", f.read(4))
    end = pos + 8 + hlen + dlen
    if end > size:
        return None
    return _fields(header), f.read(dlen), end


class Bag1Salvage:
    """The connections and raw messages of one ROS 1 bag, read without its index."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        self.connections: dict[int, Connection1] = {}
        self.counts: dict[int, int] = {}
        self.ranges: dict[int, tuple[int, int]] = {}
        self.damage = Damage(str(path), self.size)

    def scan(self) -> Bag1Salvage:
        """Read the whole file once: connections, per-connection counts and times, damage."""
        for conn, t, _ in self._walk(None, count=True):
            self.counts[conn] = self.counts.get(conn, 0) + 1
            lo, hi = self.ranges.get(conn, (t, t))
            self.ranges[conn] = (min(lo, t), max(hi, t))
        return self

    def messages(self, wanted: set[int] | None = None) -> Iterator[tuple[int, int, bytes]]:
        """Yield (connection id, receive time ns, raw ROS 1 bytes), in file order."""
        yield from self._walk(wanted, count=False)

    def _walk(self, wanted: set[int] | None, *, count: bool) -> Iterator[tuple[int, int, bytes]]:
        damage = self.damage
        with self.path.open("rb") as f:
            if f.read(len(VERSION)) != VERSION:
                raise ValueError(f"{self.path}: not a ROS 1 bag (format 2.0)")
            pos = len(VERSION)
            in_damaged = False
            while True:
                try:
                    record = _read_top(f, self.size, pos)
                except ValueError:
                    record = None  # a damaged record header: nothing after it can be found
                if record is None:
                    if count:
                        damage.read_to, damage.truncated = pos, pos < self.size
                        damage.summary_missing = not damage.truncated
                    return
                start = pos
                fields, data, pos = record
                op = fields.get("op", b"\0")[0]
                if op == OP_INDEX:
                    if in_damaged and count and len(fields.get("count", b"")) == 4:
                        damage.messages_in_damaged_chunks += struct.unpack("<I", fields["count"])[0]
                    continue
                in_damaged = False
                if op == OP_CONN:
                    self._connection(fields, data)
                elif op == OP_MSG:
                    yield from self._message(fields, data, wanted, count)
                elif op == OP_CHUNK:
                    try:
                        inner = list(_records(_decompress(fields, data)))
                    except (ValueError, OSError, RuntimeError, struct.error, EOFError):
                        in_damaged = True
                        if count:
                            damage.damaged_chunks += 1
                            damage.damaged_at.append(start)
                        continue
                    for f_in, d_in in inner:
                        op_in = f_in.get("op", b"\0")[0]
                        if op_in == OP_CONN:
                            self._connection(f_in, d_in)
                        elif op_in == OP_MSG:
                            yield from self._message(f_in, d_in, wanted, count)

    def _connection(self, fields: dict[str, bytes], data: bytes) -> None:
        conn = struct.unpack("<I", fields["conn"])[0]
        info = _fields(data)
        self.connections[conn] = Connection1(
            fields["topic"].decode(),
            info["type"].decode(),
            info.get("message_definition", b"").decode("utf-8", "replace"),
        )

    def _message(
        self, fields: dict[str, bytes], data: bytes, wanted: set[int] | None, count: bool
    ) -> Iterator[tuple[int, int, bytes]]:
        conn = struct.unpack("<I", fields["conn"])[0]
        if conn not in self.connections:
            if count:
                self.damage.messages_without_channel += 1
            return
        if wanted is None or conn in wanted:
            sec, nsec = struct.unpack("<II", fields["time"])
            yield conn, sec * 1_000_000_000 + nsec, data


def _decompress(fields: dict[str, bytes], data: bytes) -> bytes:
    kind = fields.get("compression", b"none")
    if kind == b"none":
        out = data
    elif kind == b"bz2":
        out = bz2.decompress(data)
    elif kind == b"lz4":
        out = lz4.frame.decompress(data)
    else:
        raise ValueError(f"unknown chunk compression {kind!r}")
    if len(fields.get("size", b"")) == 4 and struct.unpack("<I", fields["size"])[0] != len(out):
        raise ValueError("chunk size does not match its header")
    return out
