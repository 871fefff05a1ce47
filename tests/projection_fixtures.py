"""A tiny dataset folder in the documented layout, for the project and views stage tests.

One straight surveyed row (a CSV survey in WGS84) heading north-east, a small equidistant
OcamCalib fisheye 0.9 m up and tilted 22.5 deg down, and a few frames along the row with known
offsets and heading errors (one without a pose). Frame images encode their own pixel
coordinates in the blue and green channels (u, v mod 256) and are written as real PNGs.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa

from autolabel.camera.formats import write_ocam_calib
from autolabel.camera.ocam import OcamCamera
from autolabel.dataset import FRAMES, Dataset, write_png
from autolabel.geo import LocalFrame

DATUM = (59.66, 10.77, 95.0)
FRAME = LocalFrame.enu(*DATUM)
ROW_YAW = math.radians(40.0)
ROW_START = np.array([2.0, -1.0])
XYZ = (0.4, 0.033, 0.9)
RPY_DEG = (0.0, 22.5, 0.0)
SIZE = (160, 120)
# (along the row m, lateral offset m, heading error deg, roll deg, pitch deg); None: no pose
POSES = [(3.0, 0.0, 0.0, 0.0, 0.0), (5.0, 0.12, 6.0, 2.0, -1.5), None, (8.0, -0.2, -9.0, -3.0, 2.0)]


def row_point(along: float, lateral: float) -> np.ndarray:
    u = np.array([math.cos(ROW_YAW), math.sin(ROW_YAW)])
    n = np.array([-u[1], u[0]])
    return ROW_START + along * u + lateral * n


def write_survey(path: Path, length: float = 30.0) -> Path:
    t = np.arange(0.0, length + 1e-9, 0.25)
    xy = np.stack([row_point(a, 0.0) for a in t])
    lla = FRAME.to_wgs84(np.column_stack([xy, np.zeros(len(xy))]))
    lines = ["lat,lon,alt,row"] + [f"{a!r},{b!r},{c!r},0" for a, b, c in lla.tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


def coordinate_image(width: int, height: int) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    return np.stack([u % 256, v % 256, np.full_like(u, 128)], axis=-1).astype(np.uint8)


def make_dataset(
    root: Path, size=SIZE, poses=POSES, camera: OcamCamera | None = None, base_z=None
) -> Path:
    """Write the dataset; returns its root. `base_z(along, lateral)`: the base z (else 0)."""
    width, height = size
    camera = camera or OcamCamera.fit_equidistant(width, height, 190.0)
    ds = Dataset(root)
    write_ocam_calib(camera, root / "camera" / "calib_results.txt")
    ds.update_manifest(
        local_frame=FRAME.to_dict(),
        camera={
            "intrinsics": "camera/calib_results.txt",
            "xyz": list(XYZ),
            "rpy_deg": list(RPY_DEG),
        },
    )
    image = coordinate_image(width, height)
    cols: dict[str, list] = {k: [] for k in ("frame_id", "recording", "stamp_ns", "image_path")}
    for k in ("width", "height"):
        cols[k] = []
    for k in ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"):
        cols[k] = []
    for i, pose in enumerate(poses):
        rel = f"frames/run1/{i:06d}.png"
        write_png(root / rel, image)
        cols["frame_id"].append(i)
        cols["recording"].append("run1")
        cols["stamp_ns"].append(1_700_000_000_000_000_000 + i * 200_000_000)
        cols["image_path"].append(rel)
        cols["width"].append(width)
        cols["height"].append(height)
        if pose is None:
            for k in ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"):
                cols[k].append(None)
            continue
        along, lateral, heading, roll, pitch = pose
        x, y = row_point(along, lateral)
        cols["x_m"].append(float(x))
        cols["y_m"].append(float(y))
        cols["z_m"].append(0.0 if base_z is None else float(base_z(along, lateral)))
        cols["roll_deg"].append(roll)
        cols["pitch_deg"].append(pitch)
        cols["yaw_deg"].append(math.degrees(ROW_YAW) + heading)
    table = pa.table(
        {
            "frame_id": pa.array(cols["frame_id"], pa.int64()),
            "recording": pa.array(cols["recording"], pa.string()),
            "stamp_ns": pa.array(cols["stamp_ns"], pa.int64()),
            "image_path": pa.array(cols["image_path"], pa.string()),
            "width": pa.array(cols["width"], pa.int32()),
            "height": pa.array(cols["height"], pa.int32()),
            **{
                k: pa.array(cols[k], pa.float64())
                for k in ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")
            },
        }
    )
    ds.write(FRAMES, table)
    write_survey(root.parent / f"{root.name}_rows.csv")
    return root


def survey_path(root: Path) -> Path:
    return root.parent / f"{root.name}_rows.csv"
