"""Write real ROS recordings: ROS 1 `.bag`, ROS 2 sqlite3 and MCAP, and ROS 1-encoded MCAP.

Tests and the synthetic demo use this to produce recordings the readers in `recording.reader`
must handle. ROS 1 bags and ROS 2 bags are written with rosbags' writers; ROS 1-encoded MCAP
(which rosbags does not write) with the `mcap` writer in the `ros1` profile, exactly the
records `mcap-ros1-support` writes. The GNSS heading types ROS does not ship are registered
from the `.msg` files in `autolabel/msgdefs/`.

Example:
    >>> with RecordingWriter(tmp / "drive.bag", "ros1") as w:  # doctest: +SKIP
    ...     w.write_fix("/gnss/fix", t, 59.66, 10.77, 95.0)
    ...     w.write_heading("/gnss/heading", t, "heading2", yaw=0.3)
    ...     w.write_compressed("/camera/image/compressed", t, jpeg_bytes, "jpeg")
"""

from autolabel.bagwriter.heading import (
    HEADING_KINDS,
    HEADING_TYPES,
    SEPTENTRIO_DO_NOT_USE,
    heading_message,
)
from autolabel.bagwriter.raw import encode_raw
from autolabel.bagwriter.writer import Container, RecordingWriter

__all__ = [
    "HEADING_KINDS",
    "HEADING_TYPES",
    "SEPTENTRIO_DO_NOT_USE",
    "Container",
    "RecordingWriter",
    "encode_raw",
    "heading_message",
]
