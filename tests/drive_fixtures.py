"""A known drive, written as real recordings: the truth the extract tests compare against.

The base drives forwards along a circle of radius R at angular rate W (1 m/s) from yaw YAW0,
on flat ground, near Oslo. The primary antenna sits at LEVER in the base frame, a
second antenna at SECONDARY (baseline along base x). Fixes come at 10 Hz, headings at 20 Hz
(every kind on its own topic), frames at 5 Hz; receive times lag header stamps a little.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from autolabel.bagwriter import RecordingWriter, encode_raw
from autolabel.geo import LocalFrame
from autolabel.recording.reader import RecordingReader, group_recordings
from autolabel.rig import parse_rig

T0 = 1_700_000_000 * 10**9
TRUTH = LocalFrame.enu(59.66, 10.77, 90.0)
R, W, YAW0 = 10.0, 0.1, 0.3
LEVER = np.array([0.2, 0.3, 1.2])
SECONDARY = np.array([1.0, 0.3, 1.2])
FIX_DT, HEADING_DT, FRAME_DT, FRAME_T0 = 0.1, 0.05, 0.2, 0.03
IMAGE = "/cam/image_raw/compressed"
RAW_IMAGE = "/cam/image_raw"
FIX = "/gnss/fix"
INFO = "/cam/camera_info"


def heading_topic(kind: str) -> str:
    return f"/h/{kind}"


def base_pose(t):
    """Return ((N, 3) base position in TRUTH's frame, (N,) yaw) at times t (s)."""
    t = np.asarray(t, dtype=np.float64)
    yaw = W * t + YAW0
    x = R * (np.sin(yaw) - np.sin(YAW0))
    y = R * (np.cos(YAW0) - np.cos(yaw))
    return np.stack([x, y, np.zeros_like(t)], axis=-1), yaw


def antenna_xyz(t, lever=LEVER):
    xyz, yaw = base_pose(t)
    c, s = np.cos(yaw), np.sin(yaw)
    offset = np.stack(
        [c * lever[0] - s * lever[1], s * lever[0] + c * lever[1], np.full_like(c, lever[2])], -1
    )
    return xyz + offset


def ns(t: float) -> int:
    return T0 + round(float(t) * 1e9)


def card_image(width: int = 32, height: int = 24) -> np.ndarray:
    """A BGR test card: colour bars and a gradient, so colour order and position show."""
    img = np.zeros((height, width, 3), np.uint8)
    img[:, : width // 3] = (255, 0, 0)
    img[:, width // 3 : 2 * width // 3] = (0, 255, 0)
    img[:, 2 * width // 3 :] = (0, 0, 255)
    img[height // 2 :] //= 2
    return img


def rig(tmp_path: Path, secondary=SECONDARY, **camera):
    """A parsed rig with the drive's antennas (and a pinhole camera_info camera)."""
    data = {
        "camera": {
            "intrinsics": "camera_info",
            "xyz": [0.3, 0.0, 1.0],
            "rpy_deg": [0.0, 20.0, 0.0],
            **camera,
        },
        "gnss": {"antenna_xyz": LEVER.tolist()},
        # the drive's odometry is written with the true yaw: tell autolabel it is north-based
        "attitude": [{"topic": heading_topic("odometry"), "earth_referenced": True}],
    }
    if secondary is not None:
        data["gnss"]["secondary_antenna_xyz"] = list(secondary)
    return parse_rig(data, where="test rig", base=tmp_path)


def write_drive(
    path: Path,
    container: str = "ros1",
    *,
    kinds=("heading2",),
    duration: float = 3.0,
    image: str = "jpeg",
    encoding: str = "bgr8",
    secondary=SECONDARY,
    header_offset_ns: int = 0,
    raw=None,
    step=None,
    fixes: bool = True,
    jpeg_for=None,
    **writer_options,
):
    """Write the drive; returns the path. `image` is 'jpeg', 'raw' or None (no camera).

    `fixes=False` leaves the fixes out (with `kinds=()`: a camera-only file of the drive).
    `jpeg_for(i, jpeg)` returns the bytes of JPEG frame i (default: `jpeg` unchanged).

    Raw frames are `card_image()` in `encoding`, or `raw` (already laid out) when given.
    """
    card = card_image()
    pixels = encode_raw(card, encoding) if raw is None else raw
    jpeg = cv2.imencode(".jpg", card)[1].tobytes()
    baseline = (
        0.0 if secondary is None else float(np.arctan2(*(np.subtract(secondary, LEVER)[1::-1])))
    )
    with RecordingWriter(path, container, **writer_options) as w:
        tf = np.arange(0.0, duration, FIX_DT) if fixes else np.zeros(0)
        for t, (lat, lon, alt) in zip(tf, TRUTH.to_wgs84(antenna_xyz(tf)), strict=True):
            w.write_fix(
                FIX,
                ns(t) + 3_000_000,
                lat,
                lon,
                alt,
                2,
                [1e-4, 1e-4, 4e-4],
                header_stamp_ns=ns(t) + header_offset_ns,
            )
        th = np.arange(0.0, duration, HEADING_DT)
        _, yaw = base_pose(th)
        for kind in kinds:
            extra = baseline if kind in {"atteuler", "heading2", "relposned"} else 0.0
            # NAV-RELPOSNED9 has no header: its receive time is its only stamp
            lag = 0 if kind == "relposned" else 2_000_000
            for t, y in zip(th, yaw, strict=True):
                w.write_heading(
                    heading_topic(kind),
                    ns(t) + lag,
                    kind,
                    float(y + extra),
                    header_stamp_ns=ns(t) + header_offset_ns,
                )
        if image is not None:
            w.write_camera_info(
                INFO, ns(0), 32, 24, [[20, 0, 16], [0, 20, 12], [0, 0, 1]], [0.01, 0, 0, 0, 0]
            )
            for i, t in enumerate(np.arange(FRAME_T0, duration, FRAME_DT)):
                stamp = ns(t) + header_offset_ns
                if image == "jpeg":
                    data = jpeg if jpeg_for is None else jpeg_for(i, jpeg)
                    w.write_compressed(
                        IMAGE, ns(t) + 20_000_000, data, "jpeg", header_stamp_ns=stamp
                    )
                else:
                    w.write_image(
                        RAW_IMAGE,
                        ns(t) + 20_000_000,
                        pixels,
                        encoding,
                        header_stamp_ns=stamp,
                        step=step,
                    )
    return path


def frame_times(duration: float = 3.0) -> np.ndarray:
    return np.arange(FRAME_T0, duration, FRAME_DT)


def copy_messages(src: Path, w: RecordingWriter) -> None:
    """Write every message of the recording `src` into `w`, as recorded."""
    (rec,) = group_recordings([src])
    with RecordingReader(rec) as reader:
        for m in reader.messages(list(reader.topics)):
            w.write(m.topic, m.msgtype, m.receive_ns, m.msg)


@contextmanager
def damaged_copy(src: Path, out: Path) -> Iterator[RecordingWriter]:
    """Write `out`: `src` plus a corrupt image message (received T0 + 1.01 s) and a JPEG cut off
    after 100 bytes (T0 + 1.02 s, stamped T0 + 1 s); yields the writer for more."""
    jpeg = cv2.imencode(".jpg", card_image())[1].tobytes()
    with RecordingWriter(out) as w:
        copy_messages(src, w)
        w.write_raw(IMAGE, "sensor_msgs/msg/CompressedImage", T0 + 1_010_000_000, b"\x00\x01")
        w.write_compressed(IMAGE, T0 + 1_020_000_000, jpeg[:100], header_stamp_ns=T0 + 10**9)
        yield w
