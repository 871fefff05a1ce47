"""The extract stage's outputs: table schemas, the GNSS table, inputs, camera files.

Kept apart from `extract.py` (the stage's control flow) because these change with the
dataset format (`docs/dataset.md`), not with how recordings are read.

Long because every table extract writes is defined here, beside the camera files, so the
whole dataset format of this stage is read in one place.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from autolabel.dataset import Dataset, sha256_of, write_bytes
from autolabel.errors import BagError, CameraError
from autolabel.recording.gnss import FIX_TYPE
from autolabel.recording.reader import CAMERA_INFO_TYPE, Recording, TopicInfo
from autolabel.rig import Rig
from autolabel.sync.track import Track

__all__ = [
    "FRAME_SCHEMA",
    "GNSS_SCHEMA",
    "FrameSink",
    "camera_entry",
    "frame_table",
    "gnss_columns",
    "gnss_table",
    "info_topic_for",
    "input_files",
    "plain_camera_info",
    "save_camera_info",
]

FRAME_SCHEMA = pa.schema(
    [
        ("frame_id", pa.string()),
        ("recording", pa.string()),
        ("topic", pa.string()),
        ("index", pa.int64()),
        ("stamp_ns", pa.int64()),
        ("receive_ns", pa.int64()),
        ("clock", pa.string()),
        ("image_path", pa.string()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("encoding", pa.string()),
        ("stored_as", pa.string()),
        ("lat_deg", pa.float64()),
        ("lon_deg", pa.float64()),
        ("alt_m", pa.float64()),
        ("x_m", pa.float64()),
        ("y_m", pa.float64()),
        ("z_m", pa.float64()),
        ("roll_deg", pa.float64()),
        ("pitch_deg", pa.float64()),
        ("yaw_deg", pa.float64()),
        ("attitude", pa.string()),
        ("fix_status", pa.int8()),
        ("horizontal_std_m", pa.float64()),
        ("gap_s", pa.float64()),
        ("heading_gap_s", pa.float64()),
        ("heading_source", pa.string()),
    ]
)
"""Columns of frames.parquet (see docs/dataset.md)."""

GNSS_SCHEMA = pa.schema(
    [
        ("recording", pa.string()),
        ("topic", pa.string()),
        ("kind", pa.string()),
        ("msgtype", pa.string()),
        ("receive_ns", pa.int64()),
        ("header_ns", pa.int64()),
        ("stamp_ns", pa.int64()),
        ("clock", pa.string()),
        ("used", pa.bool_()),
        ("reject_reason", pa.string()),
        ("lat_deg", pa.float64()),
        ("lon_deg", pa.float64()),
        ("alt_m", pa.float64()),
        ("x_m", pa.float64()),
        ("y_m", pa.float64()),
        ("z_m", pa.float64()),
        ("fix_status", pa.int8()),
        ("covariance_type", pa.int8()),
        ("position_covariance", pa.list_(pa.float64(), 9)),
        ("horizontal_std_m", pa.float64()),
        ("yaw_deg", pa.float64()),
        ("pitch_deg", pa.float64()),
        ("roll_deg", pa.float64()),
        ("base_x_m", pa.float64()),
        ("base_y_m", pa.float64()),
        ("base_z_m", pa.float64()),
        ("base_yaw_deg", pa.float64()),
        ("base_pitch_deg", pa.float64()),
        ("base_roll_deg", pa.float64()),
    ]
)
"""Columns of gnss.parquet (see docs/dataset.md)."""


def frame_table(rows: Sequence[dict[str, Any]]) -> pa.Table:
    """Return frames.parquet's table of frame rows (typed even when empty)."""
    columns = {f.name: [r[f.name] for r in rows] for f in FRAME_SCHEMA}
    return pa.table(columns, schema=FRAME_SCHEMA)


class FrameSink:
    """Write frames.parquet rows to `path` in batches, so memory stays bounded.

    Rows come one at a time (`add`, a drive read here) or as a drive's table (`add_table`, a
    worker's); either way the file holds row groups of `batch` rows, so it is the same file.
    """

    def __init__(self, path: Path, batch: int = 4096) -> None:
        self.path, self.batch = path, batch
        self.rows: list[dict[str, Any]] = []
        self.tables: list[pa.Table] = []
        self.queued = 0
        self.count = 0
        self._writer: pq.ParquetWriter | None = None

    def __enter__(self) -> FrameSink:
        self._writer = pq.ParquetWriter(self.path, FRAME_SCHEMA, compression="zstd")
        return self

    def add(self, row: dict[str, Any]) -> None:
        """Queue one row; write a batch when enough are queued."""
        self.rows.append(row)
        self._queued(1)

    def add_table(self, table: pa.Table) -> None:
        """Queue a table of rows (FRAME_SCHEMA); write whole batches when enough are queued."""
        if self.rows:
            self.tables.append(frame_table(self.rows))
            self.rows = []
        self.tables.append(table)
        self._queued(table.num_rows)

    def _queued(self, n: int) -> None:
        self.count += n
        self.queued += n
        if self.queued >= self.batch:
            self.flush(whole=True)

    def flush(self, whole: bool = False) -> None:
        """Write the queued rows (only whole batches when `whole`)."""
        if self._writer is None or not self.queued:
            return
        table = pa.concat_tables([*self.tables, frame_table(self.rows)])
        self.rows = []
        keep = table.num_rows % self.batch if whole else 0
        for start in range(0, table.num_rows - keep, self.batch):
            end = min(start + self.batch, table.num_rows - keep)
            self._writer.write_table(table.slice(start, end - start))
        self.tables = [table.slice(table.num_rows - keep)] if keep else []
        self.queued = keep

    def __exit__(self, *exc: object) -> None:
        if self._writer is not None:
            if exc[0] is None:
                self.flush()
            self._writer.close()
            self._writer = None


def _deg(a: Any) -> np.ndarray:
    return np.degrees(np.asarray(a, dtype=np.float64))


def gnss_columns(recording: str, track: Track) -> dict[str, Any]:
    """Return the gnss.parquet columns of one recording: every fix, then every heading sample."""
    f = track.fixes
    n = len(f)
    nan = np.full(n, np.nan)
    reason = np.asarray(track.fix_reason, dtype=object)
    used = reason == ""
    base = np.full((n, 4), np.nan)
    if track.trajectory is not None and used.any():
        poses = track.trajectory.pose_at(track.fix_stamp_ns[used])
        base[used] = np.column_stack([poses.xyz, _deg(poses.yaw)])
    fixes: dict[str, Any] = {
        "recording": [recording] * n,
        "topic": [track.fix_topic] * n,
        "kind": ["fix"] * n,
        "msgtype": [FIX_TYPE] * n,
        "receive_ns": np.asarray(f.receive_ns, dtype=np.int64),
        "header_ns": np.asarray(f.header_ns, dtype=np.int64),
        "stamp_ns": track.fix_stamp_ns,
        "clock": [track.clock] * n,
        "used": used,
        "reject_reason": list(reason),
        "lat_deg": np.asarray(f.lat),
        "lon_deg": np.asarray(f.lon),
        "alt_m": np.asarray(f.alt),
        "x_m": track.fix_xyz[:, 0],
        "y_m": track.fix_xyz[:, 1],
        "z_m": track.fix_xyz[:, 2],
        "fix_status": np.asarray(f.status, dtype=np.int8),
        "covariance_type": np.asarray(f.cov_type, dtype=np.int8),
        "position_covariance": [c.tolist() for c in f.cov],
        "horizontal_std_m": f.horizontal_std(),
        "yaw_deg": nan,
        "pitch_deg": nan,
        "roll_deg": nan,
        "base_x_m": base[:, 0],
        "base_y_m": base[:, 1],
        "base_z_m": base[:, 2],
        "base_yaw_deg": base[:, 3],
        "base_pitch_deg": nan,
        "base_roll_deg": nan,
    }
    m = track.heading_stamp_ns.size
    h = track.headings
    order = track.heading_order
    mnan = np.full(m, np.nan)

    def measured(values: Any) -> Any:
        return mnan if h is None else _deg(np.asarray(values)[order])

    headings: dict[str, Any] = {
        "recording": [recording] * m,
        "topic": [track.heading_topic or ""] * m,
        "kind": ["heading"] * m,
        "msgtype": [track.heading_source] * m,
        "receive_ns": track.heading_stamp_ns if h is None else np.asarray(h.receive_ns)[order],
        "header_ns": track.heading_stamp_ns if h is None else np.asarray(h.header_ns)[order],
        "stamp_ns": track.heading_stamp_ns,
        "clock": [track.clock] * m,
        "used": np.ones(m, dtype=bool),
        "reject_reason": [""] * m,
        "position_covariance": [None] * m,
        "yaw_deg": measured(None if h is None else h.yaw),
        "pitch_deg": measured(None if h is None else h.pitch),
        "roll_deg": measured(None if h is None else h.roll),
        "base_yaw_deg": _deg(track.heading_base[0]),
        "base_pitch_deg": _deg(track.heading_base[1]),
        "base_roll_deg": _deg(track.heading_base[2]),
    }
    for name in ("lat_deg", "lon_deg", "alt_m", "x_m", "y_m", "z_m", "horizontal_std_m"):
        headings[name] = mnan
    for name in ("base_x_m", "base_y_m", "base_z_m"):
        headings[name] = mnan
    headings["fix_status"] = np.full(m, -1, dtype=np.int8)
    headings["covariance_type"] = np.full(m, -1, dtype=np.int8)
    return {k: (fixes[k], headings[k]) for k in fixes}


def gnss_table(parts: Sequence[dict[str, Any]]) -> pa.Table:
    """Return gnss.parquet's table from the `gnss_columns` of each recording."""
    arrays = []
    for f in GNSS_SCHEMA:
        chunks = [
            pa.array(list(c) if isinstance(c, list) else c, type=f.type)
            for p in parts
            for c in p[f.name]
        ]
        arrays.append(
            pa.chunked_array(chunks, type=f.type) if chunks else pa.chunked_array([], type=f.type)
        )
    return pa.Table.from_arrays(arrays, schema=GNSS_SCHEMA).combine_chunks()


def input_files(recordings: Sequence[Recording]) -> list[dict[str, Any]]:
    """Return every input file (ROS 2 folders: each file inside) with its size and sha256."""
    out = []
    for rec in recordings:
        for path in rec.paths:
            files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
            for file in files:
                out.append(
                    {
                        "recording": rec.name,
                        "path": str(file.resolve()),
                        "size": file.stat().st_size,
                        "sha256": sha256_of(file),
                    }
                )
    return out


def info_topic_for(
    rec: Recording, topics: dict[str, TopicInfo], image_topic: str, rig: Rig | None
) -> str | None:
    """Return the camera's CameraInfo topic: the rig's, the image namespace's, or the only one."""
    wanted = rig.camera.info_topic if rig else None
    infos = [t for t in topics.values() if t.msgtype == CAMERA_INFO_TYPE and t.msgcount]
    if wanted:
        if wanted not in topics or topics[wanted].msgtype != CAMERA_INFO_TYPE:
            listing = ", ".join(t.name for t in infos) or "none"
            raise BagError(
                f"{rec}: no CameraInfo topic {wanted!r} ([camera].info_topic); "
                f"CameraInfo topics: {listing}"
            )
        return wanted
    parts = image_topic.rstrip("/").split("/")
    while parts and parts[-1] in {"compressed", "theora", "compressedDepth"}:
        parts.pop()
    namespace = "/".join(parts[:-1])
    candidate = f"{namespace}/camera_info"
    if candidate in topics and topics[candidate].msgtype == CAMERA_INFO_TYPE:
        return candidate
    return infos[0].name if len(infos) == 1 else None


def _field(msg: Any, upper: str) -> Any:
    return getattr(msg, upper) if hasattr(msg, upper) else getattr(msg, upper.lower())


def plain_camera_info(msg: Any) -> SimpleNamespace:
    """Return the fields of a CameraInfo message `save_camera_info` reads, as plain values.

    A worker returns these: the message's class exists only in the process that read it.
    """
    return SimpleNamespace(
        width=int(msg.width), height=int(msg.height), distortion_model=str(msg.distortion_model),
        **{k: [float(x) for x in _field(msg, k)] for k in ("D", "K", "R", "P")},
    )  # fmt: skip


def save_camera_info(ds: Dataset, info: tuple[str, Any], notes: list[str]) -> str | None:
    """Save a recorded CameraInfo as camera/camera_info.yaml; return its relative path."""
    from autolabel.camera.formats import write_camera_info_yaml

    topic, msg = info
    relative = "camera/camera_info.yaml"
    try:
        write_camera_info_yaml(
            ds.path(relative),
            int(msg.width),
            int(msg.height),
            str(msg.distortion_model),
            [float(x) for x in _field(msg, "D")],
            [float(x) for x in _field(msg, "K")],
            [float(x) for x in _field(msg, "R")],
            [float(x) for x in _field(msg, "P")],
            name=topic,
        )
    except CameraError as err:
        notes.append(f"{topic}: recorded CameraInfo not saved: {err}")
        return None
    return relative


def camera_entry(
    ds: Dataset, rig: Rig | None, camera_info: str | None, recordings: Sequence[Recording]
) -> dict[str, Any] | None:
    """Copy the rig's calibration into camera/ and return the manifest's `camera` entry.

    Raises:
        CameraError: when the rig asks for the recorded CameraInfo and there is none.
    """
    if rig is None:
        return None if camera_info is None else {"intrinsics": camera_info}
    if rig.camera.intrinsics is not None:
        relative = f"camera/{rig.camera.intrinsics.name}"
        write_bytes(ds.path(relative), rig.camera.intrinsics.read_bytes())
    elif camera_info is not None:
        relative = camera_info
    else:
        names = ", ".join(r.name for r in recordings)
        raise CameraError(
            f"{rig.path or 'rig'}: [camera].intrinsics = 'camera_info' but {names} hold no "
            "usable sensor_msgs/CameraInfo; give a calibration file or [camera].info_topic"
        )
    entry: dict[str, Any] = {
        "intrinsics": relative,
        "xyz": list(rig.camera.xyz),
        "rpy_deg": [math.degrees(a) for a in rig.camera.rpy],
    }
    if rig.camera.max_incidence is not None:
        entry["max_incidence_deg"] = math.degrees(rig.camera.max_incidence)
    return entry
