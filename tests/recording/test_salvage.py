"""MCAP files cut short or with a damaged chunk: read up to the cut, count what was lost.

The truth is the intact file read by mcap's own non-seeking reader, in file order: what a cut
file yields must be exactly the messages of the chunks before the cut.
"""

import pytest
from drive_fixtures import FIX, IMAGE, write_drive
from mcap.data_stream import ReadDataStream
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk
from mcap.records import Message as McapMessage
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from autolabel.recording.reader import RecordingReader, group_recordings
from autolabel.recording.salvage import McapSalvage, mcap_complete

TOPICS = [FIX, IMAGE, "/h/heading2"]


def _file_order(path):
    """(topic, log_time, data) of every message, in file order, by mcap's non-seeking reader."""
    with path.open("rb") as f:
        return [
            (c.topic, m.log_time, m.data)
            for _, c, m in NonSeekingReader(f).iter_messages()
            if c.topic in TOPICS
        ]


def _chunks(path):
    """[start offset, end offset, messages as (topic, log_time)] of every chunk (its index)."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
        topics = {cid: c.topic for cid, c in summary.channels.items()}
        out = []
        for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
            f.seek(index.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            msgs = [r for r in breakup_chunk(chunk) if isinstance(r, McapMessage)]
            end = index.chunk_start_offset + index.chunk_length
            out.append(
                [index.chunk_start_offset, end, [(topics[m.channel_id], m.log_time) for m in msgs]]
            )
    return out


def _ros2_chunked(src, dst, chunk_size=1500):
    """Rewrite a rosbags ROS 2 MCAP (one big chunk) as a recorder would: small zstd chunks."""
    with src.open("rb") as f, dst.open("wb") as out:
        reader = make_reader(f)
        w = McapWriter(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="test")
        schema_ids, channel_ids = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schema_ids:
                schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id]
                )
            w.add_message(
                channel_ids[channel.id], message.log_time, message.data, message.publish_time
            )
        w.finish()
    return dst


@pytest.fixture(scope="module", params=["ros1-mcap", "ros2-mcap"])
def intact(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(request.param)
    if request.param == "ros1-mcap":
        return write_drive(tmp / "d.mcap", "ros1-mcap", duration=2.0, chunk_size=1500)
    src = write_drive(tmp / "big.mcap", "mcap", duration=2.0, single_file=True)
    return _ros2_chunked(src, tmp / "d.mcap")


def _read(path, topics=TOPICS):
    (rec,) = group_recordings([path])
    with RecordingReader(rec) as r:
        have = [t for t in topics if t in r.topics]
        msgs = list(r.messages(have)) if have else []
        return msgs, r.damage, r


def _damaged(intact, chunks):
    """The file's bytes with 8 bytes in the middle of its second chunk flipped."""
    data = bytearray(intact.read_bytes())
    start, end, _ = chunks[1]
    middle = (start + 60 + end) // 2
    data[middle : middle + 8] = bytes(b ^ 0x5A for b in data[middle : middle + 8])
    return data


def _cut(intact, tmp_path, at):
    path = tmp_path / "cut.mcap"
    path.write_bytes(intact.read_bytes()[:at])
    return path


def test_intact_file_is_not_salvaged(intact):
    assert mcap_complete(intact)
    msgs, damage, _ = _read(intact)
    assert damage == []
    assert len(msgs) == len(_file_order(intact))


def test_cut_at_many_offsets_reads_the_whole_chunks_before_the_cut(intact, tmp_path):
    truth = _file_order(intact)
    chunks = _chunks(intact)
    assert len(chunks) >= 4  # the test needs several chunks
    size = intact.stat().st_size
    ends = [c[1] for c in chunks]
    offsets = [
        chunks[0][0] + 5,  # inside the first chunk's header: nothing readable
        (chunks[1][0] + chunks[1][1]) // 2,  # mid-chunk
        chunks[2][1],  # exactly at a chunk's end
        chunks[-1][1] - 1,  # one byte short of the last chunk
        size - 20,  # inside the summary
    ]
    for at in offsets:
        path = _cut(intact, tmp_path, at)
        assert not mcap_complete(path)
        msgs, damage, _reader = _read(path)
        expected = [m for c in chunks if c[1] <= at for m in c[2] if m[0] in TOPICS]
        assert [(m.topic, m.receive_ns) for m in msgs] == expected, at  # in file order
        assert set(expected) <= {(t, n) for t, n, _ in truth}
        assert all(m.msg is not None for m in msgs)
        (d,) = damage
        if at <= ends[-1]:
            assert d.truncated
            # whole records only: the last whole chunk, maybe its message indexes after it
            assert max([e for e in ends if e <= at], default=0) <= d.read_to <= at
            assert d.bytes_lost == at - d.read_to
            assert f"truncated at byte {d.read_to} of {at}" in d.describe()
        else:
            assert d.summary_missing
            assert not d.truncated
            assert "no message lost" in d.describe()


def test_decoded_messages_equal_the_intact_ones(intact, tmp_path):
    chunks = _chunks(intact)
    path = _cut(intact, tmp_path, (chunks[-2][0] + chunks[-2][1]) // 2)
    cut, _, _ = _read(path, [FIX])
    whole, _, _ = _read(intact, [FIX])
    by_time = {m.receive_ns: m.msg for m in whole}
    assert cut
    for m in cut:
        assert m.msg.latitude == by_time[m.receive_ns].latitude
        assert m.msg.longitude == by_time[m.receive_ns].longitude


def test_a_damaged_chunk_is_skipped_and_counted(intact, tmp_path):
    chunks = _chunks(intact)
    data, (start, _, lost) = _damaged(intact, chunks), chunks[1]
    cut = (chunks[-1][0] + chunks[-1][1]) // 2  # and cut short too, so it is salvaged
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data[:cut]))
    msgs, damage, _ = _read(path)
    (d,) = damage
    assert d.damaged_chunks == 1
    assert d.damaged_at == [start]
    assert d.messages_in_damaged_chunks == len(lost)
    assert "1 damaged chunk(s) skipped" in d.describe()
    expected = [m for c in chunks[:-1] if c is not chunks[1] for m in c[2] if m[0] in TOPICS]
    assert sorted((m.topic, m.receive_ns) for m in msgs) == sorted(expected)


def test_time_ranges_and_counts_of_a_cut_file(intact, tmp_path):
    chunks = _chunks(intact)
    path = _cut(intact, tmp_path, chunks[3][1] + 3)
    msgs, _, reader = _read(path)
    for topic in {m.topic for m in msgs}:
        stamps = [m.receive_ns for m in msgs if m.topic == topic]
        assert reader.topics[topic].msgcount == len(stamps)
    salvage = McapSalvage(path).scan()
    assert sum(salvage.counts.values()) == sum(len(c[2]) for c in chunks[:4])


def test_extract_of_a_cut_recording_equals_the_intact_prefix(tmp_path):
    """extract reads a crashed recording up to the cut and says so in summary and manifest."""
    from drive_fixtures import rig

    from autolabel.cli.extract import _damage_line
    from autolabel.dataset import Dataset
    from autolabel.stages.extract.stage import ExtractOptions, extract

    (tmp_path / "whole").mkdir()
    (tmp_path / "cut").mkdir()
    whole = write_drive(tmp_path / "whole/d.mcap", "ros1-mcap", duration=2.0, chunk_size=1500)
    chunks = _chunks(whole)
    cut = tmp_path / "cut/d.mcap"
    cut.write_bytes(whole.read_bytes()[: (chunks[-2][0] + chunks[-2][1]) // 2])
    a = extract([whole], tmp_path / "a", rig(tmp_path), ExtractOptions())
    b = extract([cut], tmp_path / "b", rig(tmp_path), ExtractOptions())
    fa = Dataset(tmp_path / "a").read().to_pandas()
    fb = Dataset(tmp_path / "b").read().to_pandas()
    assert 0 < len(fb) < len(fa)
    cols = ["frame_id", "stamp_ns", "x_m", "y_m", "yaw_deg", "width", "height"]
    assert fb[cols].equals(fa[cols].iloc[: len(fb)])  # the frames before the cut, unchanged
    for name in fb["image_path"]:
        assert (tmp_path / "b" / name).read_bytes() == (tmp_path / "a" / name).read_bytes()
    (damage,) = b.recordings[0]["damage"]
    assert a.recordings[0]["damage"] == []
    assert damage["truncated"]
    assert damage["bytes_lost"] == cut.stat().st_size - damage["read_to"] > 0
    assert _damage_line(damage).startswith(f"d.mcap: truncated at byte {damage['read_to']} ")
    (entry,) = Dataset(tmp_path / "b").manifest()["inputs"]
    assert entry["damage"] == {**damage, "path": "d.mcap"}  # named portably, as the input


def test_ros2_bag_folder_with_a_cut_mcap(tmp_path):
    """A ROS 2 bag folder (metadata.yaml) whose storage file was cut: read up to the cut."""
    folder = write_drive(tmp_path / "bag", "mcap", duration=2.0)
    (storage,) = folder.glob("*.mcap")
    chunked = _ros2_chunked(storage, tmp_path / "chunked.mcap")
    chunks = _chunks(chunked)
    storage.write_bytes(chunked.read_bytes()[: chunks[2][1] + 5])
    msgs, (damage,), _ = _read(folder)
    assert damage.path == str(storage)
    assert [(m.topic, m.receive_ns) for m in msgs] == [
        m for c in chunks[:3] for m in c[2] if m[0] in TOPICS
    ]


def test_a_complete_mcap_without_summary_is_read_by_walking_it(tmp_path):
    """Footer present, summary left out by its writer: no index to seek with; nothing lost."""
    src = write_drive(tmp_path / "src.mcap", "ros1-mcap", duration=2.0, chunk_size=1500)
    path = tmp_path / "d.mcap"
    with src.open("rb") as f, path.open("wb") as out:
        reader = make_reader(f)
        w = McapWriter(out, chunk_size=1500, use_statistics=False, use_summary_offsets=False)
        w.start(profile="ros1", library="test")
        ids = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sid)
            w.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()
    assert mcap_complete(path)
    msgs, (damage,), _ = _read(path)
    assert damage.summary_missing
    assert not damage.truncated
    assert len(msgs) == len(_file_order(src))


def test_a_damaged_chunk_of_a_complete_file_is_skipped_and_counted(intact, tmp_path):
    """A whole file (summary and footer intact) with one damaged chunk: read around it."""
    chunks = _chunks(intact)
    data, (start, _, lost) = _damaged(intact, chunks), chunks[1]
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    assert mcap_complete(path)
    msgs, damage, _ = _read(path)
    (d,) = damage
    assert (d.damaged_chunks, d.damaged_at, d.truncated) == (1, [start], False)
    assert d.messages_in_damaged_chunks == len(lost)
    expected = [m for c in chunks if c is not chunks[1] for m in c[2] if m[0] in TOPICS]
    assert sorted((m.topic, m.receive_ns) for m in msgs) == sorted(expected)  # none twice


def test_a_chunk_whose_bytes_decompress_but_fail_its_crc_is_skipped_and_counted(tmp_path):
    """64 bytes flipped inside an LZ4 chunk that still decompresses: its CRC gives it away.

    Without the check the chunk's messages came out with other bytes than were recorded and
    nothing was counted as lost.
    """
    intact = write_drive(tmp_path / "d.mcap", "ros1-mcap", duration=2.0, chunk_size=1500)
    with RecordingReader(group_recordings([intact])[0]) as r:
        truth = {(m.topic, m.receive_ns): str(m.msg) for m in r.messages(TOPICS)}
    chunks = _chunks(intact)
    for k in (7, 9, 11):
        start, end, lost = chunks[k]
        data = bytearray(intact.read_bytes())
        at = start + 60 + (end - start - 60) * 3 // 10
        data[at : at + 64] = bytes(b ^ 0x5A for b in data[at : at + 64])
        path = tmp_path / f"damaged{k}.mcap"
        path.write_bytes(bytes(data))
        msgs, damage, _ = _read(path)
        (d,) = damage
        assert (d.damaged_chunks, d.damaged_at) == (1, [start])
        assert d.messages_in_damaged_chunks == len(lost) > 0
        got = {(m.topic, m.receive_ns): str(m.msg) for m in msgs}
        assert len(got) == len(truth) - len([m for m in lost if m[0] in TOPICS])
        assert all(truth[key] == value for key, value in got.items())  # none altered


def test_the_walk_after_a_damaged_chunk_keeps_two_messages_of_one_stamp(tmp_path):
    """One message a chunk: a fix, an image and the fix again, all at one stamp.

    The indexed read yields the first fix, then fails on the damaged image chunk (same stamp,
    later in the file); the walk that takes over must skip that one fix, not every message of
    its topic and stamp: the second fix was dropped.
    """
    src = write_drive(tmp_path / "src.mcap", "ros1-mcap", duration=2.0, chunk_size=1500)
    path = tmp_path / "d.mcap"
    with src.open("rb") as f, path.open("wb") as out:
        w = McapWriter(out, chunk_size=1)  # every message its own chunk
        w.start(profile="ros1", library="test")
        ids, image = {}, None
        records = list(make_reader(f).iter_messages(log_time_order=False))
        for schema, channel, _ in records:
            if channel.id not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sid)
        image = next(m for _, c, m in records if c.topic == IMAGE)
        image_id = next(ids[c.id] for _, c, _ in records if c.topic == IMAGE)
        for _, channel, message in records:
            if channel.topic != FIX:
                continue
            t = message.log_time
            w.add_message(ids[channel.id], t, message.data, t)
            w.add_message(image_id, t, image.data, t)  # the image between, at the same stamp
            w.add_message(ids[channel.id], t, message.data, t)
        w.finish()
    chunks = _chunks(path)
    images = [c for c in chunks if c[2] and c[2][0][0] == IMAGE]
    start, end, _ = images[len(images) // 2]
    data = bytearray(path.read_bytes())
    data[(start + end) // 2 : (start + end) // 2 + 8] = bytes(8)
    path.write_bytes(bytes(data))
    msgs, (d,), _ = _read(path, [FIX, IMAGE])
    assert d.damaged_chunks == 1
    fixes = [m.receive_ns for m in msgs if m.topic == FIX]
    assert len(fixes) == 2 * len(images)  # both fixes of every stamp, the damaged one's too
    assert sorted(set(fixes)) == sorted({c[2][0][1] for c in images})
    assert sum(m.topic == IMAGE for m in msgs) == len(images) - 1
