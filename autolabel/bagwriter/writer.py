"""The recording writer: one class over rosbags' writers and the mcap writer.

Long because one class puts the three back ends (rosbags' ROS 1 and ROS 2 writers, mcap's
ROS 1 profile) behind the same typed write_* methods; each method is short.
"""

from __future__ import annotations

import shutil
import sqlite3
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from numpy.typing import ArrayLike
from rosbags.interfaces import Connection, Nodetype
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import denormalize_msgtype
from rosbags.typesys.store import Typestore

from autolabel.bagwriter.heading import heading_message
from autolabel.recording.msgdefs import bundled_types

__all__ = ["Container", "RecordingWriter"]


class Container(StrEnum):
    """Recording containers the writer produces."""

    ROS1 = "ros1"
    """ROS 1 `.bag`, uncompressed chunks."""
    ROS1_BZ2 = "ros1-bz2"
    """ROS 1 `.bag`, bz2-compressed chunks."""
    ROS1_LZ4 = "ros1-lz4"
    """ROS 1 `.bag`, lz4-compressed chunks."""
    DB3 = "db3"
    """ROS 2 bag folder (`metadata.yaml` + sqlite3 `.db3`)."""
    MCAP = "mcap"
    """ROS 2 bag folder (`metadata.yaml` + `.mcap`, ros2 profile, CDR)."""
    ROS1_MCAP = "ros1-mcap"
    """A single `.mcap` file in the ros1 profile (ROS 1 serialisation)."""


_BASE_DTYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


class RecordingWriter:
    """Write one recording in any container; use as a context manager.

    Args:
        path: The `.bag` file, ROS 2 bag folder, or `.mcap` file to create (must not exist).
            With `single_file`, the `.db3` or `.mcap` file to create.
        container: A `Container` value.
        single_file: For `db3` and `mcap`: leave only the storage file, without the folder
            and its `metadata.yaml` (as people copy them around).
        strip_definitions: For `db3`: drop the embedded message definitions after writing, as
            in bags recorded before ROS 2 Iron; readers then need the types from elsewhere.
        chunk_size: Chunk size in bytes for ROS 1 bags and MCAP files.
    """

    def __init__(
        self,
        path: str | Path,
        container: str | Container = Container.ROS1,
        *,
        single_file: bool = False,
        strip_definitions: bool = False,
        chunk_size: int = 1 << 20,
    ) -> None:
        self.path = Path(path)
        self.container = Container(container)
        ros1 = {Container.ROS1, Container.ROS1_BZ2, Container.ROS1_LZ4, Container.ROS1_MCAP}
        self.ros: Literal[1, 2] = 1 if self.container in ros1 else 2
        if single_file and self.container not in {Container.DB3, Container.MCAP}:
            raise ValueError("single_file applies to the db3 and mcap containers only")
        if strip_definitions and self.container is not Container.DB3:
            raise ValueError("strip_definitions applies to the db3 container only")
        self.single_file = single_file
        self.strip_definitions = strip_definitions
        self.chunk_size = chunk_size
        self.typestore: Typestore = get_typestore(
            Stores.ROS1_NOETIC if self.ros == 1 else Stores.ROS2_HUMBLE
        )
        self.typestore.register(bundled_types(self.ros))
        self._writer: Any = None
        self._mcap_file: Any = None
        self._connections: dict[tuple[str, str], Any] = {}
        self._schemas: dict[str, int] = {}
        self._seq: dict[str, int] = {}

    # -- lifecycle -------------------------------------------------------------------------

    @property
    def _folder(self) -> Path:
        if self.single_file:
            return self.path.parent / f".{self.path.name}.bagdir"
        return self.path

    def open(self) -> None:
        """Create the recording."""
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists already, not overwriting")
        c = self.container
        if c in {Container.ROS1, Container.ROS1_BZ2, Container.ROS1_LZ4}:
            w1 = Writer1(self.path)
            if c is Container.ROS1_BZ2:
                w1.set_compression(Writer1.CompressionFormat.BZ2)
            elif c is Container.ROS1_LZ4:
                w1.set_compression(Writer1.CompressionFormat.LZ4)
            w1.chunk_threshold = self.chunk_size
            w1.open()
            self._writer = w1
        elif c is Container.ROS1_MCAP:
            self._mcap_file = self.path.open("xb")
            mw = McapWriter(
                self._mcap_file, chunk_size=self.chunk_size, compression=CompressionType.LZ4
            )
            mw.start(profile="ros1", library="autolabel bagwriter")
            self._writer = mw
        else:
            plugin = StoragePlugin.SQLITE3 if c is Container.DB3 else StoragePlugin.MCAP
            if self._folder.exists():
                shutil.rmtree(self._folder)
            w2 = Writer2(self._folder, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
            w2.open()
            self._writer = w2

    def close(self) -> None:
        """Finish the recording: write indexes, summaries and metadata."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        if self.container is Container.ROS1_MCAP:
            writer.finish()
            self._mcap_file.close()
            return
        writer.close()
        if self.container in {Container.DB3, Container.MCAP}:
            storage = next(p for p in self._folder.iterdir() if p.suffix in {".db3", ".mcap"})
            if self.strip_definitions:
                with sqlite3.connect(storage) as db:
                    db.execute("DELETE FROM message_definitions")
                db.close()
            if self.single_file:
                storage.replace(self.path)
                shutil.rmtree(self._folder)

    def __enter__(self) -> RecordingWriter:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- generic messages ------------------------------------------------------------------

    def make(self, msgtype: str, **fields: Any) -> Any:
        """Return a message of `msgtype` with `fields` set and every other field at its default."""
        _, defs = self.typestore.fielddefs[msgtype]
        values = {}
        for name, (nodetype, desc) in defs:
            values[name] = fields.pop(name) if name in fields else self._default(nodetype, desc)
        if fields:
            raise TypeError(f"{msgtype} has no field(s) {sorted(fields)}")
        return self.typestore.types[msgtype](**values)

    def _default(self, nodetype: int, desc: Any) -> Any:
        if nodetype == Nodetype.BASE:
            typ = desc[0]
            if typ == "string":
                return ""
            if typ == "bool":
                return False
            return 0.0 if typ.startswith("float") else 0
        if nodetype == Nodetype.NAME:
            return self.make(desc)
        (sub_type, sub_desc), length = desc
        count = length if nodetype == Nodetype.ARRAY else 0
        if sub_type == Nodetype.BASE and sub_desc[0] in _BASE_DTYPES:
            return np.zeros(count, dtype=_BASE_DTYPES[sub_desc[0]])
        return [self._default(sub_type, sub_desc) for _ in range(count)]

    def stamp(self, stamp_ns: int) -> Any:
        """Return a builtin_interfaces/msg/Time of an integer nanosecond stamp."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self.make("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)

    def header(self, stamp_ns: int, frame_id: str = "", topic: str = "") -> Any:
        """Return a std_msgs/msg/Header (with a per-topic sequence number in ROS 1)."""
        fields: dict[str, Any] = {"stamp": self.stamp(stamp_ns), "frame_id": frame_id}
        if self.ros == 1:
            fields["seq"] = self._seq.get(topic, 0)
            self._seq[topic] = fields["seq"] + 1
        return self.make("std_msgs/msg/Header", **fields)

    def _connection(self, topic: str, msgtype: str) -> Any:
        key = (topic, msgtype)
        if key in self._connections:
            return self._connections[key]
        if self._writer is None:
            raise RuntimeError(
                "the recording is not open; use RecordingWriter as a context manager"
            )
        if self.container is Container.ROS1_MCAP:
            if msgtype not in self._schemas:
                text, _ = self.typestore.generate_msgdef(msgtype)
                self._schemas[msgtype] = self._writer.register_schema(
                    name=denormalize_msgtype(msgtype), encoding="ros1msg", data=text.encode()
                )
            conn = self._writer.register_channel(
                topic=topic, message_encoding="ros1", schema_id=self._schemas[msgtype]
            )
        else:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        self._connections[key] = conn
        return conn

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare a topic without writing to it (an empty topic, as recorders leave them)."""
        self._connection(topic, msgtype)

    def serialize(self, message: Any, msgtype: str) -> bytes:
        """Serialise a message the way this container stores it (ROS 1 or CDR)."""
        if self.ros == 1:
            return bytes(self.typestore.serialize_ros1(message, msgtype))
        return bytes(self.typestore.serialize_cdr(message, msgtype))

    def write_raw(self, topic: str, msgtype: str, stamp_ns: int, data: bytes) -> None:
        """Store already-serialised bytes (or deliberately corrupt ones) as one message."""
        conn = self._connection(topic, msgtype)
        if self.container is Container.ROS1_MCAP:
            self._writer.add_message(
                channel_id=conn, log_time=int(stamp_ns), publish_time=int(stamp_ns), data=data
            )
        else:
            assert isinstance(conn, Connection)
            self._writer.write(conn, int(stamp_ns), data)

    def write(self, topic: str, msgtype: str, stamp_ns: int, message: Any) -> None:
        """Serialise and store a message at receive time `stamp_ns`."""
        self.write_raw(topic, msgtype, stamp_ns, self.serialize(message, msgtype))

    # -- camera ----------------------------------------------------------------------------

    def write_image(
        self,
        topic: str,
        stamp_ns: int,
        image: ArrayLike,
        encoding: str = "bgr8",
        *,
        header_stamp_ns: int | None = None,
        step: int | None = None,
        is_bigendian: bool = False,
        frame_id: str = "camera",
        height: int | None = None,
    ) -> None:
        """Write a sensor_msgs/Image whose pixel array is already in `encoding`'s layout.

        `image` is (H, W) for one-channel, bayer and (with H = 1.5 height) nv12/nv21 data,
        (H, W, 2) for uyvy/yuyv and (H, W, C) otherwise (see `encode_raw`). `step` larger than
        the row size pads each row with zeros; `height` overrides the header's height (nv12).
        """
        arr = np.ascontiguousarray(image)
        if is_bigendian and arr.dtype.itemsize > 1:
            arr = arr.astype(arr.dtype.newbyteorder(">"))
        rows = arr.shape[0]
        width = arr.shape[1]
        row = arr.reshape(rows, -1).view(np.uint8)
        row_bytes = row.shape[1]
        step = row_bytes if step is None else step
        if step < row_bytes:
            raise ValueError(f"step {step} is smaller than a row ({row_bytes} bytes)")
        if step > row_bytes:
            row = np.pad(row, ((0, 0), (0, step - row_bytes)))
        if encoding in {"nv12", "nv21"} and height is None:
            height = rows * 2 // 3
        msg = self.make(
            "sensor_msgs/msg/Image",
            header=self.header(
                stamp_ns if header_stamp_ns is None else header_stamp_ns, frame_id, topic
            ),
            height=rows if height is None else height,
            width=width,
            encoding=encoding,
            is_bigendian=int(is_bigendian),
            step=step,
            data=np.ascontiguousarray(row).reshape(-1),
        )
        self.write(topic, "sensor_msgs/msg/Image", stamp_ns, msg)

    def write_compressed(
        self,
        topic: str,
        stamp_ns: int,
        data: bytes,
        format: str = "jpeg",
        *,
        header_stamp_ns: int | None = None,
        frame_id: str = "camera",
    ) -> None:
        """Write a sensor_msgs/CompressedImage holding `data` (e.g. JPEG bytes) unchanged."""
        msg = self.make(
            "sensor_msgs/msg/CompressedImage",
            header=self.header(
                stamp_ns if header_stamp_ns is None else header_stamp_ns, frame_id, topic
            ),
            format=format,
            data=np.frombuffer(data, dtype=np.uint8),
        )
        self.write(topic, "sensor_msgs/msg/CompressedImage", stamp_ns, msg)

    def write_camera_info(
        self,
        topic: str,
        stamp_ns: int,
        width: int,
        height: int,
        K: ArrayLike,
        D: ArrayLike = (),
        distortion_model: str = "plumb_bob",
        *,
        R: ArrayLike | None = None,
        P: ArrayLike | None = None,
        header_stamp_ns: int | None = None,
        frame_id: str = "camera",
    ) -> None:
        """Write a sensor_msgs/CameraInfo; P defaults to [K | 0], R to the identity."""
        k = np.asarray(K, dtype=np.float64).reshape(3, 3)
        r = np.eye(3) if R is None else np.asarray(R, dtype=np.float64).reshape(3, 3)
        p = np.hstack([k, np.zeros((3, 1))]) if P is None else np.asarray(P, dtype=np.float64)
        names = ("D", "K", "R", "P") if self.ros == 1 else ("d", "k", "r", "p")
        arrays = (np.asarray(D, dtype=np.float64).reshape(-1), k.reshape(-1), r.reshape(-1))
        fields = dict(zip(names, (*arrays, p.reshape(-1)), strict=True))
        msg = self.make(
            "sensor_msgs/msg/CameraInfo",
            header=self.header(
                stamp_ns if header_stamp_ns is None else header_stamp_ns, frame_id, topic
            ),
            width=width,
            height=height,
            distortion_model=distortion_model,
            **fields,
        )
        self.write(topic, "sensor_msgs/msg/CameraInfo", stamp_ns, msg)

    # -- GNSS ------------------------------------------------------------------------------

    def write_fix(
        self,
        topic: str,
        stamp_ns: int,
        lat: float,
        lon: float,
        alt: float = 0.0,
        status: int = 2,
        cov: ArrayLike | None = None,
        *,
        cov_type: int | None = None,
        header_stamp_ns: int | None = None,
        frame_id: str = "gnss",
    ) -> None:
        """Write a sensor_msgs/NavSatFix.

        Args:
            topic: Topic name.
            stamp_ns: Receive time, ns.
            lat: Latitude, degrees.
            lon: Longitude, degrees.
            alt: Altitude above the ellipsoid, m.
            status: NavSatStatus (-1 no fix, 0 fix, 1 SBAS, 2 GBAS, the usual RTK value).
            cov: Position covariance, m^2, ENU row-major: 9 values, or 3 diagonal variances.
                None writes an unknown covariance (type 0).
            cov_type: Covariance type; defaults to 3 (known) for 9 values, 2 for a diagonal.
            header_stamp_ns: Header stamp, ns; defaults to `stamp_ns`.
            frame_id: Header frame id.
        """
        if cov is None:
            c, ctype = np.zeros(9), 0
        else:
            arr = np.asarray(cov, dtype=np.float64).reshape(-1)
            c, ctype = (np.diag(arr).reshape(-1), 2) if arr.size == 3 else (arr, 3)
        navstatus = self.make("sensor_msgs/msg/NavSatStatus", status=int(status), service=1)
        msg = self.make(
            "sensor_msgs/msg/NavSatFix",
            header=self.header(
                stamp_ns if header_stamp_ns is None else header_stamp_ns, frame_id, topic
            ),
            status=navstatus,
            latitude=float(lat),
            longitude=float(lon),
            altitude=float(alt),
            position_covariance=c,
            position_covariance_type=ctype if cov_type is None else cov_type,
        )
        self.write(topic, "sensor_msgs/msg/NavSatFix", stamp_ns, msg)

    def write_heading(
        self,
        topic: str,
        stamp_ns: int,
        kind: str,
        yaw: float,
        pitch: float = 0.0,
        roll: float = 0.0,
        *,
        valid: bool = True,
        header_stamp_ns: int | None = None,
        frame_id: str = "gnss",
    ) -> None:
        """Write one heading/attitude sample of `kind` (one of `HEADING_KINDS`).

        Angles are what the message reports, converted here into its own convention:
        `yaw` is ENU (radians, 0 = east, counter-clockwise) of the sensor (imu, quaternion,
        odometry), of the direction of travel (gpsfix track) or of the antenna baseline
        (atteuler, heading2, relposned); `pitch` and `roll` are REP 103 radians (positive
        pitch = nose down). NED messages get heading = 90 deg - yaw, pitch negated.
        `valid=False` writes the message's own "do not use" marking.
        """
        stamp = stamp_ns if header_stamp_ns is None else header_stamp_ns
        hdr = self.header(stamp, frame_id, topic)
        msgtype, msg = heading_message(self, kind, stamp_ns, hdr, yaw, pitch, roll, valid)
        self.write(topic, msgtype, stamp_ns, msg)
