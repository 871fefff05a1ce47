"""One MCAP file that Foxglove opens: the drive with its labels, on Foxglove's own schemas.

Topics (protobuf, the `foxglove.*` schemas of `foxglove-schemas-protobuf`):

- `/camera/image/compressed`: `CompressedImage`, each frame's stored bytes;
- `/camera/mask/compressed`: `CompressedImage`, the mask as a colour PNG (crop green, lane
  magenta, background black) for an Image panel;
- `/base/pose`: `PoseInFrame` of the base in the dataset's local frame (`frame_id` `local`);
- `/base/fix`: `LocationFix` of the base, and `/gnss/fix`: every used GNSS fix (Map panel);
- `/field`: `GeoJSON`, the field map's crop and lane polygons and centrelines, once;
- `/views/<k>/image/compressed`, `/views/<k>/mask/compressed`: the k-th view of each frame
  (the image as JPEG by default, `view_format`; the stored PNG with `png`);
- `/tf`: `FrameTransform`s `local` -> `base` (each frame's pose) and `base` -> `camera` (the
  rig's mount, once); `/camera/calibration`: `CameraCalibration` (pinhole, or the fisheye as
  a fitted `kannala_brandt`); `/camera/annotations`: `ImageAnnotations`, the crop and lane
  outlines on the camera image (`export/foxglove.py`).

Messages are logged at the frame's (or fix's) stamp.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from autolabel.atomic import atomic_path
from autolabel.dataset import FRAMES, GNSS, VIEWS, Dataset, read_png
from autolabel.errors import ExportError
from autolabel.export.foxglove import (
    annotations_message,
    calibration_message,
    calibration_of,
    transform_message,
)
from autolabel.export.samples import read_stored
from autolabel.field.io import to_geojson
from autolabel.label.draw import PALETTE
from autolabel.stages.runtime import dataset_camera, dataset_field
from autolabel.transform import Rigid, rpy_to_quaternion

Message = tuple[int, str, Any]
"""Log time (ns), topic, protobuf message."""


VIEW_FORMATS = ("jpeg", "png")
JPEG_QUALITY = 90
"""Quality of the views re-encoded as JPEG (the stored PNGs are lossless, and 10-20x larger)."""


def _schemas() -> Any:
    try:
        from foxglove_schemas_protobuf import (
            CameraCalibration_pb2,
            CompressedImage_pb2,
            FrameTransform_pb2,
            GeoJSON_pb2,
            ImageAnnotations_pb2,
            LocationFix_pb2,
            PointsAnnotation_pb2,
            PoseInFrame_pb2,
        )
        from mcap_protobuf.writer import Writer
    except ImportError as err:
        raise ExportError(
            "--format mcap needs mcap-protobuf-support and foxglove-schemas-protobuf: "
            "pip install 'autolabel[mcap]'"
        ) from err
    extra = (CameraCalibration_pb2, FrameTransform_pb2, ImageAnnotations_pb2, PointsAnnotation_pb2)
    return (CompressedImage_pb2, GeoJSON_pb2, LocationFix_pb2, PoseInFrame_pb2, Writer, *extra)


def colour_mask(mask: np.ndarray) -> bytes:
    """Return label ids as a colour PNG: the overlay palette, background black."""
    lut = np.zeros((256, 3), dtype=np.uint8)
    for label, colour in PALETTE.items():
        lut[label] = colour
    ok, data = cv2.imencode(".png", lut[mask])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise ExportError("cannot encode a mask as PNG")
    return bytes(data.tobytes())


def _finite(v: Any) -> bool:
    return v is not None and math.isfinite(float(v))


def _jpeg(data: bytes) -> bytes:
    """Return a stored image re-encoded as JPEG (views: their PNGs are lossless and large)."""
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ExportError("a view image the dataset holds cannot be decoded; re-run 'views'")
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:  # pragma: no cover - OpenCV encodes any 8-bit BGR image
        raise ExportError("cannot encode a view as JPEG")
    return bytes(encoded.tobytes())


def write_mcap(
    ds: Dataset, out: Path, advance: Callable[[int], None], view_format: str = "jpeg"
) -> dict[str, int]:
    """Write the dataset as one MCAP file (atomically); return the messages per kind."""
    if view_format not in VIEW_FORMATS:
        raise ExportError(f"--view-format {view_format!r}: give jpeg or png")
    image_pb, geojson_pb, fix_pb, pose_pb, writer_cls, cal_pb, tf_pb, ann_pb, pts_pb = _schemas()
    frames = ds.read(FRAMES).to_pylist()
    views: dict[str, list[dict[str, Any]]] = {}
    if ds.path(VIEWS).is_file():
        for v in ds.read(VIEWS).to_pylist():
            views.setdefault(str(v["frame_id"]), []).append(v)
    fixes = []
    if ds.path(GNSS).is_file():
        fixes = [g for g in ds.read(GNSS).to_pylist() if g["kind"] == "fix" and g["used"]]
    fixes.sort(key=lambda g: int(g["stamp_ns"]))
    frames.sort(key=lambda f: int(f["stamp_ns"]))
    counts = {"frames": 0, "masks": 0, "poses": 0, "fixes": 0, "views": 0, "field": 0}
    counts |= {"transforms": 0, "calibrations": 0, "annotations": 0}

    def image(ns: int, frame_id: str, data: bytes, fmt: str) -> Any:
        msg = image_pb.CompressedImage(frame_id=frame_id, data=data, format=fmt)
        msg.timestamp.FromNanoseconds(ns)
        return msg

    def location(ns: int, lat: float, lon: float, alt: float, cov: list[float], kind: int) -> Any:
        msg = fix_pb.LocationFix(
            frame_id="gnss", latitude=lat, longitude=lon, altitude=alt,
            position_covariance=cov, position_covariance_type=kind,
        )  # fmt: skip
        msg.timestamp.FromNanoseconds(ns)
        return msg

    def frame_messages(f: dict[str, Any]) -> Iterator[Message]:
        ns = int(f["stamp_ns"])
        suffix = Path(f["image_path"]).suffix.lower()
        fmt = "jpeg" if suffix in (".jpg", ".jpeg") else "png"
        yield (
            ns,
            "/camera/image/compressed",
            image(ns, "camera", read_stored(ds, f["image_path"]), fmt),
        )
        counts["frames"] += 1
        if f.get("mask_path"):
            ids = read_png(ds.path(f["mask_path"]))
            yield ns, "/camera/mask/compressed", image(ns, "camera", colour_mask(ids), "png")
            yield ns, "/camera/annotations", annotations_message(ann_pb, pts_pb, ids, ns)
            counts["masks"] += 1
            counts["annotations"] += 1
        if all(_finite(f.get(k)) for k in ("x_m", "y_m", "yaw_deg")):
            msg = pose_pb.PoseInFrame(frame_id="local")
            msg.timestamp.FromNanoseconds(ns)
            p = msg.pose.position
            p.x, p.y, p.z = f["x_m"], f["y_m"], f.get("z_m") or 0.0
            rpy = [math.radians(f.get(k) or 0.0) for k in ("roll_deg", "pitch_deg", "yaw_deg")]
            q = msg.pose.orientation
            q.x, q.y, q.z, q.w = rpy_to_quaternion(*rpy)
            yield ns, "/base/pose", msg
            counts["poses"] += 1
            T = Rigid.from_xyz_rpy([p.x, p.y, p.z], rpy)
            yield ns, "/tf", transform_message(tf_pb, "local", "base", T, ns)
            counts["transforms"] += 1
        if _finite(f.get("lat_deg")) and _finite(f.get("lon_deg")):
            std = f.get("horizontal_std_m")
            var = float(std) ** 2 / 2 if std is not None and _finite(std) else 0.0
            cov, kind = ([var, 0, 0, 0, var, 0, 0, 0, 0], 2) if var else ([0.0] * 9, 0)
            lla = (f["lat_deg"], f["lon_deg"], f.get("alt_m") or 0.0)
            yield ns, "/base/fix", location(ns, *lla, cov, kind)
        for v in views.get(str(f["frame_id"]), []):
            k = str(v["view_id"]).rsplit("/", 1)[-1]
            data = read_stored(ds, v["image_path"])
            if view_format == "jpeg":
                data = _jpeg(data)
            yield ns, f"/views/{k}/image/compressed", image(ns, f"view_{k}", data, view_format)
            if v.get("mask_path"):
                mask = colour_mask(read_png(ds.path(v["mask_path"])))
                yield ns, f"/views/{k}/mask/compressed", image(ns, f"view_{k}", mask, "png")
            counts["views"] += 1

    def fix_message(g: dict[str, Any]) -> Message:
        ns = int(g["stamp_ns"])
        cov = [float(c) for c in (g.get("position_covariance") or [0.0] * 9)]
        kind = int(g.get("covariance_type") or 0)
        counts["fixes"] += 1
        return ns, "/gnss/fix", location(ns, g["lat_deg"], g["lon_deg"], g["alt_m"], cov, kind)

    field = _field(ds)
    firsts = [int(f["stamp_ns"]) for f in frames[:1]] + [int(g["stamp_ns"]) for g in fixes[:1]]
    start = min(firsts, default=0)
    with atomic_path(out) as tmp, tmp.open("wb") as stream:
        writer = writer_cls(stream)
        if field is not None:
            writer.write_message("/field", geojson_pb.GeoJSON(geojson=field), start, start)
            counts["field"] = 1
        for topic, msg in _camera_messages(ds, cal_pb, tf_pb, start):
            writer.write_message(topic, msg, start, start)
            counts["transforms" if topic == "/tf" else "calibrations"] += 1
        g = 0
        for f in frames:
            while g < len(fixes) and int(fixes[g]["stamp_ns"]) <= int(f["stamp_ns"]):
                writer.write_message(*_at(fix_message(fixes[g])))
                g += 1
            for message in frame_messages(f):
                writer.write_message(*_at(message))
            advance(1)
        for fix in fixes[g:]:
            writer.write_message(*_at(fix_message(fix)))
        writer.finish()
    return counts


def _camera_messages(ds: Dataset, cal_pb: Any, tf_pb: Any, ns: int) -> list[tuple[str, Any]]:
    """Return the camera's mount (`base` -> `camera`) and calibration; none without a camera."""
    if not (ds.manifest().get("camera") or {}).get("intrinsics"):
        return []
    camera, mount, _ = dataset_camera(ds)
    cal = calibration_of(camera)
    return [
        ("/tf", transform_message(tf_pb, "base", "camera", mount, ns)),
        ("/camera/calibration", calibration_message(cal_pb, cal, ns)),
    ]


def _at(message: Message) -> tuple[str, Any, int, int]:
    ns, topic, msg = message
    return topic, msg, ns, ns


def _field(ds: Dataset) -> str | None:
    """Return the field map the masks were made with as WGS84 GeoJSON text (None without)."""
    stored = ds.stage_params("project").get("field") or ds.stage_params("fieldmap").get("field")
    path = ds.stored_path(stored)
    if path is None or not path.is_file():
        return None
    fmap = dataset_field(ds.manifest(), path, str(ds.manifest_path))
    return json.dumps(to_geojson(fmap))
