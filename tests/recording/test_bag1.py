"""ROS 1 bags without their index, cut short or with a damaged chunk: read up to the cut.

The truth is the intact bag read by rosbags from its index (chunk positions, per-message
index entries); the salvaged reader walks the records without it.
"""

import struct

import pytest
from drive_fixtures import FIX, IMAGE, write_drive
from rosbags.rosbag1 import Reader as Reader1

from autolabel.errors import BagError
from autolabel.recording.bag1 import bag1_indexed
from autolabel.recording.reader import RecordingReader, group_recordings

TOPICS = [FIX, IMAGE, "/h/heading2"]


def _chunks(path):
    """[(start, end, sorted (topic, time) of its messages)] of every chunk, from the index."""
    data = path.read_bytes()
    with Reader1(path) as r:
        topic = {c.id: c.topic for c in r.connections}
        starts = sorted({c.pos for c in r.chunk_infos})
        msgs = {s: [] for s in starts}
        for cid, entries in r.indexes.items():
            for e in entries:
                msgs[e.chunk_pos].append((topic[cid], e.time))
    out = []
    for s in starts:
        (hlen,) = struct.unpack_from("<I", data, s)
        (dlen,) = struct.unpack_from("<I", data, s + 4 + hlen)
        out.append((s, s + 8 + hlen + dlen, sorted(m for m in msgs[s] if m[0] in TOPICS)))
    return out


def _unindex(data):
    """The bag as `rosbag record` leaves it when killed: header index_pos 0."""
    data = bytearray(data)
    i = data.find(b"index_pos=")
    data[i + 10 : i + 18] = struct.pack("<Q", 0)
    return data


def _read(path, topics=TOPICS):
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as r:
        have = [t for t in topics if t in r.topics]
        return (list(r.messages(have)) if have else []), r.damage


@pytest.fixture(scope="module", params=["ros1", "ros1-bz2", "ros1-lz4"])
def intact(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(request.param)
    return write_drive(tmp / "d.bag", request.param, duration=2.0, chunk_size=1500)


def test_unindexed_bag_reads_every_message(intact, tmp_path):
    chunks = _chunks(intact)
    index_pos = chunks[-1][1]  # the index section starts after the last chunk's index data
    path = tmp_path / "u.bag"
    path.write_bytes(bytes(_unindex(intact.read_bytes())))
    assert bag1_indexed(intact)
    assert not bag1_indexed(path)
    msgs, (damage,) = _read(path)
    assert sorted((m.topic, m.receive_ns) for m in msgs) == sorted(m for c in chunks for m in c[2])
    assert not damage.truncated
    assert damage.summary_missing
    assert damage.read_to == path.stat().st_size > index_pos


def test_cut_unindexed_bag_reads_the_whole_chunks_before_the_cut(intact, tmp_path):
    chunks = _chunks(intact)
    assert len(chunks) >= 4
    data = _unindex(intact.read_bytes())
    for at in (
        chunks[0][0] + 3,
        (chunks[1][0] + chunks[1][1]) // 2,
        chunks[2][1],
        chunks[-1][1] - 1,
    ):
        path = tmp_path / "cut.bag"
        path.write_bytes(bytes(data[:at]))
        msgs, damage = _read(path)
        expected = sorted(m for c in chunks if c[1] <= at for m in c[2])
        assert sorted((m.topic, m.receive_ns) for m in msgs) == expected, at
        assert all(m.msg is not None for m in msgs)
        (d,) = damage
        assert d.truncated or (d.summary_missing and d.read_to == at)  # cut between records
        assert max([c[1] for c in chunks if c[1] <= at], default=0) <= d.read_to <= at
        assert d.bytes_lost == at - d.read_to


def test_decoded_messages_equal_the_intact_ones(intact, tmp_path):
    chunks = _chunks(intact)
    path = tmp_path / "cut.bag"
    path.write_bytes(bytes(_unindex(intact.read_bytes())[: chunks[-2][1]]))
    cut, _ = _read(path, [FIX])
    whole, _ = _read(intact, [FIX])
    by_time = {m.receive_ns: m.msg for m in whole}
    assert cut
    for m in cut:
        assert (m.msg.latitude, m.msg.longitude) == (
            by_time[m.receive_ns].latitude,
            by_time[m.receive_ns].longitude,
        )


def test_a_damaged_compressed_chunk_is_skipped_and_counted(intact, tmp_path):
    if intact.parent.name.startswith("ros10"):  # uncompressed: no checksum to notice it
        pytest.skip("an uncompressed ROS 1 chunk has no checksum")
    chunks = _chunks(intact)
    data = _unindex(intact.read_bytes())
    start, end, lost = chunks[1]
    middle = (start + end) // 2 + 20
    data[middle : middle + 16] = bytes(b ^ 0x5A for b in data[middle : middle + 16])
    path = tmp_path / "damaged.bag"
    path.write_bytes(bytes(data))
    msgs, (d,) = _read(path)
    assert d.damaged_chunks == 1
    assert d.damaged_at == [start]
    expected = sorted(m for c in chunks if c[0] != start for m in c[2])
    assert sorted((m.topic, m.receive_ns) for m in msgs) == expected
    assert d.messages_in_damaged_chunks >= len(lost)


def test_an_indexed_bag_cut_short_is_read_too(intact, tmp_path):
    """Cut inside its chunks, the header's index_pos points past the end: no index either."""
    chunks = _chunks(intact)
    path = tmp_path / "cut.bag"
    path.write_bytes(intact.read_bytes()[: chunks[2][1]])
    msgs, (d,) = _read(path)
    assert sorted((m.topic, m.receive_ns) for m in msgs) == sorted(
        m for c in chunks[:3] for m in c[2]
    )
    assert d.read_to == chunks[2][1]


def test_a_file_that_is_not_a_bag_stays_an_error(tmp_path):
    path = tmp_path / "x.bag"
    path.write_bytes(b"#ROSBAG V1.2\n" + bytes(100))
    (rec,) = group_recordings([path])
    with pytest.raises(BagError, match=r"x\.bag: cannot open the recording"):
        RecordingReader(rec).__enter__()
