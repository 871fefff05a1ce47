"""libjpeg's "Corrupt JPEG data" warnings: counted per frame, never printed (issue 16 item 14b)."""

import os
import sys

import cv2
import numpy as np
import pytest
from drive_fixtures import rig, write_drive

from autolabel.errors import CorruptFrame
from autolabel.recording.frames import compressed_frame, jpeg_warnings
from autolabel.recording.reader import RecordingReader, group_recordings
from autolabel.stages.extract.stage import ExtractOptions, extract


def _jpeg(shape=(96, 128)):
    rng = np.random.default_rng(3)
    noise = (rng.random((*shape, 3)) * 255).astype(np.uint8)
    return cv2.imencode(".jpg", cv2.GaussianBlur(noise, (0, 0), 2))[1].tobytes()


def _extraneous(data, n=3):
    """Garbage between two marker segments: libjpeg skips it with a warning."""
    sos = data.find(b"\xff\xda")
    return data[:sos] + bytes(range(1, n + 1)) + data[sos:]


def _premature(data):
    """The entropy-coded data cut in half, the end-of-image marker kept: a grey lower half."""
    sos = data.find(b"\xff\xda")
    return data[: (sos + len(data)) // 2] + b"\xff\xd9"


def test_a_clean_jpeg_has_no_warnings(capfd):
    frame = compressed_frame("jpeg", _jpeg())
    assert frame.warnings == ()
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        (_extraneous, "Corrupt JPEG data: 3 extraneous bytes before marker 0xda"),
        (_premature, "Corrupt JPEG data: premature end of data segment"),
    ],
)
def test_corrupt_jpegs_are_counted_not_printed(capfd, damage, expected):
    data = damage(_jpeg())
    frame = compressed_frame("jpeg", data)
    assert frame.warnings == (expected,)
    assert frame.data == data  # still stored unchanged: the frame is kept
    assert capfd.readouterr().err == ""  # nothing reached file descriptor 2
    # the independent check: a plain OpenCV decode does print exactly that to fd 2
    cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert expected in capfd.readouterr().err


def test_stderr_still_works_after_a_capture(capfd):
    jpeg_warnings(_extraneous(_jpeg()))
    os.write(2, b"fd two\n")
    print("python stderr", file=sys.stderr)
    err = capfd.readouterr().err
    assert "fd two" in err
    assert "python stderr" in err


def test_a_jpeg_libjpeg_cannot_decode_is_a_corrupt_frame(capfd):
    data = bytearray(_jpeg())
    sof = data.find(b"\xff\xc0")
    data[sof + 5 : sof + 9] = b"\x00\x00\x00\x00"  # a frame of size 0x0
    with pytest.raises(CorruptFrame):
        compressed_frame("jpeg", bytes(data))
    assert "Corrupt JPEG" not in capfd.readouterr().err


def test_real_jpeg_corrupted_is_counted(shared_data, capfd):
    (rec,) = group_recordings([shared_data / "bags" / "aruco_images.bag"])
    with RecordingReader(rec) as r:
        (m,) = list(r.messages(["/raspicam_node/image/compressed"]))
    data = bytes(memoryview(m.msg.data))
    assert compressed_frame("jpg", data).warnings == ()
    assert compressed_frame("jpg", _extraneous(data, 7)).warnings == (
        "Corrupt JPEG data: 7 extraneous bytes before marker 0xda",
    )
    assert compressed_frame("jpg", _premature(data)).warnings == (
        "Corrupt JPEG data: premature end of data segment",
    )
    assert capfd.readouterr().err == ""


def test_extract_counts_the_warnings_per_frame(tmp_path, capfd):
    bad = {2: _extraneous, 5: _premature}

    def jpeg_for(i, jpeg):
        return bad[i](jpeg) if i in bad else jpeg

    path = write_drive(tmp_path / "d.bag", duration=2.0, jpeg_for=jpeg_for)
    result = extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    (summary,) = result.recordings
    warned = summary["jpeg_warnings"]
    assert warned["frames"] == 2
    assert sorted(warned["by_frame"]) == ["d-000002", "d-000005"]
    assert warned["by_frame"]["d-000005"] == ["Corrupt JPEG data: premature end of data segment"]
    assert result.frames == summary["frames"]  # the warned frames are kept
    assert "Corrupt JPEG" not in capfd.readouterr().err
