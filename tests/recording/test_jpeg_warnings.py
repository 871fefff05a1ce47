"""libjpeg's "Corrupt JPEG data" warnings: counted per frame, never printed (issue 16 item 14b).

The truth is libjpeg itself: what OpenCV's decoder prints to file descriptor 2.
"""

import os
import sys

import cv2
import numpy as np
import pytest
from drive_fixtures import rig, write_drive

from autolabel.recording.frames import compressed_frame, jpeg_structure_warnings, jpeg_warnings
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


def _restart_swapped(data=None):
    """Restart markers out of order: RST1 where RST0... follows RST0."""
    rng = np.random.default_rng(5)
    pixels = (rng.random((64, 64, 3)) * 255).astype(np.uint8)
    ok = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_RST_INTERVAL, 1])[1].tobytes()
    bad = bytearray(ok)
    i = ok.find(b"\xff\xd1")
    bad[i + 1] = 0xD3
    return bytes(bad)


def _stuffed_header(data):
    """An FF00 pair and fill bytes between header segments (libjpeg counts the pair)."""
    sos = data.find(b"\xff\xda")
    return data[:sos] + b"\x07\xff\x00\xff\xff" + data[sos:]


def _premature(data):
    """The entropy-coded data cut in half, the end-of-image marker kept: a grey lower half."""
    sos = data.find(b"\xff\xda")
    return data[: (sos + len(data)) // 2] + b"\xff\xd9"


def _libjpeg_says(capfd, data):
    """What a plain OpenCV decode prints to fd 2 (the independent truth)."""
    capfd.readouterr()
    cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    return tuple(line.strip() for line in capfd.readouterr().err.splitlines() if line.strip())


def test_a_clean_jpeg_has_no_warnings(capfd):
    data = _jpeg()
    assert compressed_frame("jpeg", data).warnings == ()
    assert jpeg_warnings(data) == (True, ())
    assert _libjpeg_says(capfd, data) == ()


@pytest.mark.parametrize(
    "damage",
    [_extraneous, lambda d: _extraneous(d, 11), _stuffed_header, _restart_swapped],
    ids=["extraneous-3", "extraneous-11", "stuffed-header", "restart-order"],
)
def test_structure_warnings_are_libjpegs_own(capfd, damage):
    """Marker-level damage: found without decoding, worded exactly as libjpeg prints it."""
    data = damage(_jpeg())
    frame = compressed_frame("jpeg", data)
    assert capfd.readouterr().err == ""  # nothing reached file descriptor 2
    said = _libjpeg_says(capfd, data)
    assert said  # libjpeg does complain
    assert frame.warnings[:1] == said  # libjpeg prints only its first warning
    assert frame.data == data  # still stored unchanged: the frame is kept


def test_decoding_damage_is_found_by_decoding_only(capfd):
    """The entropy data cut short: only a decode notices; jpeg_warnings captures it."""
    data = _premature(_jpeg())
    assert jpeg_structure_warnings(data) == ()
    decodable, warnings = jpeg_warnings(data)
    assert capfd.readouterr().err == ""
    assert decodable
    assert warnings == ("Corrupt JPEG data: premature end of data segment",)
    assert warnings == _libjpeg_says(capfd, data)


def test_stderr_still_works_after_a_capture(capfd):
    jpeg_warnings(_extraneous(_jpeg()))
    os.write(2, b"fd two\n")
    print("python stderr", file=sys.stderr)
    err = capfd.readouterr().err
    assert "fd two" in err
    assert "python stderr" in err


def test_real_jpeg_corrupted_is_counted(shared_data, capfd):
    (rec,) = group_recordings([shared_data / "bags" / "aruco_images.bag"])
    with RecordingReader(rec) as r:
        (m,) = list(r.messages(["/raspicam_node/image/compressed"]))
    data = bytes(memoryview(m.msg.data))
    assert compressed_frame("jpg", data).warnings == ()
    bad = _extraneous(data, 7)
    assert compressed_frame("jpg", bad).warnings == (
        "Corrupt JPEG data: 7 extraneous bytes before marker 0xda",
    )
    assert jpeg_warnings(_premature(data)) == (
        True,
        ("Corrupt JPEG data: premature end of data segment",),
    )
    assert capfd.readouterr().err == ""
    assert _libjpeg_says(capfd, bad) == compressed_frame("jpg", bad).warnings


def test_extract_counts_the_warnings_per_frame(tmp_path, capfd):
    bad = {2: _extraneous, 5: _stuffed_header}

    def jpeg_for(i, jpeg):
        return bad[i](jpeg) if i in bad else jpeg

    path = write_drive(tmp_path / "d.bag", duration=2.0, jpeg_for=jpeg_for)
    result = extract([path], tmp_path / "ds", rig(tmp_path), ExtractOptions())
    (summary,) = result.recordings
    warned = summary["jpeg_warnings"]
    assert warned["frames"] == 2
    assert warned["by_frame"] == {
        "d-000002": ["Corrupt JPEG data: 3 extraneous bytes before marker 0xda"],
        "d-000005": ["Corrupt JPEG data: 3 extraneous bytes before marker 0xda"],
    }
    assert result.frames == summary["frames"]  # the warned frames are kept
    assert "Corrupt JPEG" not in capfd.readouterr().err
