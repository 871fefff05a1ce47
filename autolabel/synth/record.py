"""A synthetic field recording: a drive through a `FieldScene`, written as a real ROS bag.

`write_synthetic(out, config)` renders the drive through a fitted ~190 deg fisheye and writes,
through the same libraries users' robots use (`autolabel.bagwriter.RecordingWriter`):

```
OUT/
  recording/            ROS 2 bag folder (MCAP or sqlite3), or recording.bag (ROS 1)
  rig.toml              the robot: camera mount, antennas, topics, field geometry
  calib_results.txt     the fisheye's OcamCalib calibration
  centreline.csv        the surveyed row: lat, lon, alt, row, a point every 0.25 m
  truth/poses.parquet   the exact base pose of every frame (and its row-relative pose)
  truth/masks/          the true label mask of every frame, named as extract names the
                        frame: masks/<recording>/<frame_id>.png (`autolabel evaluate
                        DATASET --labels truth/masks` scores against them)
  truth/edges/          beside each mask, every pixel's distance on the ground to the nearest
                        row edge in whole cm (255: none), to tell where label errors lie
  truth/truth.json      the scene (its `world`: outlines, canopy, terrain), the drive and the
                        noise that made the recording
```

The recording holds `CompressedImage` JPEG frames, `NavSatFix` fixes of the primary antenna
with RTK-like noise, and the attitude of a dual-antenna GNSS/INS receiver with its own noise:
by default its fused `sensor_msgs/Imu` orientation (yaw, pitch and roll of the base). Any
other heading message `RecordingWriter` writes can be chosen; the dual-antenna-only ones
(`atteuler`, `heading2`, `relposned`) measure the baseline, which points along the base's x,
so they give yaw and pitch but no roll, and the labels then show the paper's roll bias.
Noise comes from one seeded numpy Generator, so a configuration always writes the same
recording.

Long because the configuration, the rig, the truth and the recording written must agree,
and are kept together so that they cannot drift apart.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from autolabel.bagwriter import HEADING_KINDS, RecordingWriter
from autolabel.camera.formats import write_ocam_calib
from autolabel.camera.ocam import OcamCamera
from autolabel.dataset import write_bytes, write_json, write_png, write_table
from autolabel.errors import SynthError
from autolabel.geo import LocalFrame
from autolabel.synth.frames import render_frames
from autolabel.synth.raycast import terrain_of
from autolabel.synth.scene import FieldScene, Poses, Slalom

CONTAINERS = {"mcap": "recording", "db3": "recording", "ros1": "recording.bag"}
"""Recording containers `write_synthetic` writes, and the name of the recording in OUT."""

IMAGE_TOPIC = "/camera/image_raw/compressed"
FIX_TOPIC = "/gnss/fix"
HEADING_TOPIC = "/gnss/attitude"
_NS = 1_000_000_000
EDGES = "edges"
"""The truth's folder of per-pixel distances to the nearest row edge (`edge_png`)."""


@dataclass(frozen=True)
class SynthConfig:
    """Everything that defines a synthetic recording; angles in radians, lengths in metres."""

    frames: int = 100
    fps: float = 5.0
    width: int = 640
    height: int = 480
    fov: float = math.radians(190.0)
    camera_xyz: tuple[float, float, float] = (0.3, 0.0, 1.0)
    camera_rpy: tuple[float, float, float] = (0.0, math.radians(22.5), 0.0)
    antenna_xyz: tuple[float, float, float] = (-0.4, 0.0, 1.25)
    secondary_antenna_xyz: tuple[float, float, float] = (0.4, 0.0, 1.25)
    fix_rate: float = 10.0
    heading_rate: float = 10.0
    heading_kind: str = "imu"
    position_noise: float = 0.015
    """Standard deviation of each horizontal fix coordinate (twice that vertically), m."""
    heading_noise: float = math.radians(0.3)
    """Standard deviation of the measured heading, pitch and roll, rad."""
    survey_noise: float = 0.01
    """Standard deviation of each horizontal coordinate of a surveyed point, m."""
    survey_step: float = 0.25
    pixel_noise: float = 2.0
    """Standard deviation of sensor noise added to every pixel, grey levels."""
    jpeg_quality: int = 90
    container: str = "mcap"
    seed: int = 0
    datum: tuple[float, float, float] = (59.6639, 10.7620, 95.0)
    """WGS84 (lat, lon, alt) of the scene's field-frame origin (ENU)."""
    start_ns: int = 1_700_000_000 * _NS
    rows_each_side: int = 1
    extent: float = 5.0
    scene: FieldScene = field(default_factory=FieldScene)
    drive: Slalom = field(default_factory=Slalom)

    def __post_init__(self) -> None:
        if self.container not in CONTAINERS:
            raise SynthError(f"container {self.container!r}: expected one of {list(CONTAINERS)}")
        if self.heading_kind not in HEADING_KINDS:
            raise SynthError(f"heading kind {self.heading_kind!r}: expected one of {HEADING_KINDS}")
        if self.frames < 1 or self.width < 16 or self.height < 16:
            raise SynthError("give at least 1 frame and an image of at least 16x16 pixels")
        for name in ("position_noise", "heading_noise", "survey_noise", "pixel_noise"):
            if not getattr(self, name) >= 0:
                raise SynthError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (self.frames - 1) / self.fps

    def field_scene(self) -> FieldScene:
        """Return the scene, its rows long enough for the drive and the look-ahead."""
        need = self.drive.start + self.drive.speed * self.duration + self.extent + 2.0
        if self.scene.row_length >= need:
            return self.scene
        return dataclasses.replace(self.scene, row_length=math.ceil(need))

    def camera(self) -> OcamCamera:
        """Return the fisheye: OcamCalib fitted to an ideal equidistant lens."""
        return OcamCamera.fit_equidistant(self.width, self.height, math.degrees(self.fov))


@dataclass(frozen=True)
class SynthRecording:
    """Where `write_synthetic` put everything."""

    root: Path
    recording: Path
    rig: Path
    calibration: Path
    centrelines: Path
    truth: Path
    frames: int


def _rig_toml(c: SynthConfig, scene: FieldScene) -> str:
    def vec(v: tuple[float, ...]) -> str:
        return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"

    rpy = tuple(math.degrees(a) for a in c.camera_rpy)
    return f"""# The synthetic robot of `autolabel demo`: its camera, GNSS receiver and field.

[camera]
intrinsics = "calib_results.txt"
topic = "{IMAGE_TOPIC}"
xyz = {vec(c.camera_xyz)}
rpy_deg = {vec(rpy)}

[gnss]
fix_topic = "{FIX_TOPIC}"
heading_topic = "{HEADING_TOPIC}"
antenna_xyz = {vec(c.antenna_xyz)}
secondary_antenna_xyz = {vec(c.secondary_antenna_xyz)}

[field]
lane_spacing_m = {scene.lane_spacing:.6g}
crop_width_m = {scene.crop_width:.6g}
rows_each_side = {c.rows_each_side}
extent_m = {c.extent:.6g}

# What `autolabel run` does with this robot's recordings (see autolabel/pipeline.py).
[pipeline]
field = "centreline.csv"

[pipeline.project]
geometry = "map"        # the rows curve: label the curved polygons, not straight ones
attitude = true         # the receiver measures roll and pitch: apply them

[pipeline.views]
preset = "ranges-60"    # 60 deg views, one yaw from each of [-15,-5], [-5,5], [5,15]
{_view_size(c)}"""


def _view_size(c: SynthConfig) -> str:
    """The views' size line for a fisheye smaller than the default views (none otherwise).

    Views no larger than the image they are cut from: a small test recording's views would
    otherwise be rendered and scored at 640x480 from a few thousand pixels.
    """
    w, h = 640, 480  # the views stage's default size (stages.sampling.Sampling)
    if c.width >= w and c.height >= h:
        return ""
    return f'size = "{min(w, c.width)}x{min(h, c.height)}"  # no larger than the fisheye\n'


def _antenna_track(poses: Poses, xyz: tuple[float, float, float]) -> np.ndarray:
    """Return (N, 3) field positions of a point fixed in the base frame."""
    return np.stack([poses.rigid(i).apply(xyz) for i in range(len(poses.t))])


def _table(poses: Poses, frame: LocalFrame, stamps: np.ndarray, masks: list[str]) -> pa.Table:
    llh = frame.to_wgs84(np.stack([poses.x, poses.y, poses.z], axis=1))
    deg = np.degrees
    return pa.table(
        {
            "frame_index": np.arange(len(stamps)),
            "stamp_ns": stamps,
            "x_m": poses.x,
            "y_m": poses.y,
            "z_m": poses.z,
            "lat_deg": llh[:, 0],
            "lon_deg": llh[:, 1],
            "roll_deg": deg(poses.roll),
            "pitch_deg": deg(poses.pitch),
            "yaw_deg": deg(poses.yaw),
            "along_row_m": poses.along,
            "lateral_offset_m": poses.lateral,
            "heading_error_deg": deg(poses.heading_error),
            "mask_path": masks,
        }
    )


def truth_name(config: SynthConfig, i: int) -> str:
    """Return `<recording>/<frame_id>` of frame `i`, as extract names the frame in a dataset."""
    recording = CONTAINERS[config.container].removesuffix(".bag")
    return f"{recording}/{recording}-{i:06d}"


def write_synthetic(
    out: str | Path,
    config: SynthConfig | None = None,
    advance: Callable[[int], None] | None = None,
    jobs: int = 1,
) -> SynthRecording:
    """Render and write a synthetic recording, its rig, calibration, survey and truth.

    The recording is written in `OUT/.partial/` and moved into place when complete;
    `truth/truth.json` is written last, so an interrupted run is never taken for a finished
    one (see `existing_synthetic`).

    Args:
        out: Folder to create (it may exist, but must not hold a recording already).
        config: What to write; the defaults are the demo's.
        advance: Progress callback, called once per frame written.
        jobs: Processes rendering the frames.

    Raises:
        SynthError: for bad options, or when OUT already holds a recording.
    """
    c = config or SynthConfig()
    root = Path(out)
    recording = root / CONTAINERS[c.container]
    if recording.exists():
        raise SynthError(f"{recording} exists already; give an empty folder")
    partial = root / ".partial"
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    rng = np.random.default_rng(c.seed)
    scene = c.field_scene()
    camera = c.camera()
    frame = LocalFrame.enu(*c.datum)

    # GNSS covers the drive with half a second to spare; frames fall between fixes.
    t_frames = 0.037 + np.arange(c.frames) / c.fps
    t_fix = np.arange(-0.5, c.duration + 0.6, 1.0 / c.fix_rate)
    t_head = np.arange(-0.5, c.duration + 0.6, 1.0 / c.heading_rate) + 0.013
    fixes = _antenna_track(c.drive.poses(scene, t_fix), c.antenna_xyz)
    fixes += rng.normal(0.0, 1.0, fixes.shape) * c.position_noise * np.array([1.0, 1.0, 2.0])
    fix_llh = frame.to_wgs84(fixes)
    att = c.drive.poses(scene, t_head)
    att_noise = rng.normal(0.0, c.heading_noise, (len(t_head), 3))

    s = np.arange(0.0, scene.row_length + 1e-9, c.survey_step)
    sx, sy = scene.to_field(s, np.zeros_like(s))
    survey = np.stack([sx, sy, terrain_of(scene).height(s, np.zeros_like(s))], axis=1)
    survey[:, :2] += rng.normal(0.0, c.survey_noise, (len(s), 2))
    if not scene.world.flat:  # a surveyed height is as good as a fix's: twice the horizontal
        survey[:, 2] += rng.normal(0.0, 2 * c.survey_noise, len(s))
    survey_llh = frame.to_wgs84(survey)
    lines = ["lat,lon,alt,row"] + [f"{a:.10f},{b:.10f},{h:.4f},1" for a, b, h in survey_llh]
    write_bytes(root / "centreline.csv", ("\n".join(lines) + "\n").encode())
    write_ocam_calib(camera, root / "calib_results.txt")
    write_bytes(root / "rig.toml", _rig_toml(c, scene).encode())

    def ns(t: float) -> int:
        return c.start_ns + round(t * _NS)

    poses = c.drive.poses(scene, t_frames)
    truth = root / "truth"
    masks = []
    with RecordingWriter(partial / recording.name, c.container) as w:
        for i, t in enumerate(t_fix):
            lat, lon, alt = fix_llh[i]
            var = max(c.position_noise, 0.005) ** 2
            w.write_fix(
                FIX_TOPIC,
                ns(t) + 4_000_000,
                lat,
                lon,
                alt,
                2,
                [var, var, 4 * var],
                header_stamp_ns=ns(t),
            )
        for i, t in enumerate(t_head):
            yaw, pitch, roll = att.yaw[i], att.pitch[i], att.roll[i]
            dy, dp, dr = att_noise[i]
            w.write_heading(
                HEADING_TOPIC,
                ns(t) + 6_000_000,
                c.heading_kind,
                yaw + dy,
                pitch + dp,
                roll + dr,
                header_stamp_ns=ns(t),
            )
        for i, (t, shot) in enumerate(zip(t_frames, render_frames(c, poses, jobs), strict=True)):
            w.write_compressed(
                IMAGE_TOPIC, ns(t) + 21_000_000, shot.jpeg, "jpeg", header_stamp_ns=ns(t)
            )
            name = truth_name(c, i)
            write_png(truth / f"masks/{name}.png", shot.truth)
            write_png(truth / f"{EDGES}/{name}.png", shot.edges)
            masks.append(f"masks/{name}.png")
            if advance:
                advance(1)
    (partial / recording.name).replace(recording)
    partial.rmdir()
    stamps = np.array([ns(t) for t in t_frames], dtype=np.int64)
    write_table(truth / "poses.parquet", _table(poses, frame, stamps, masks))
    write_json(truth / "truth.json", _describe(c, scene))
    return _files(root, c)


def existing_synthetic(out: str | Path, config: SynthConfig) -> SynthRecording | None:
    """Return the recording `write_synthetic(out, config)` wrote, or None when OUT holds none.

    Raises:
        SynthError: when OUT holds another synthetic recording, or an interrupted one.
    """
    root = Path(out)
    recording = root / CONTAINERS[config.container]
    info = root / "truth" / "truth.json"
    if not recording.exists() and not info.exists():
        return None
    want = json.loads(json.dumps(_describe(config, config.field_scene()), default=str))
    try:
        have = json.loads(info.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        have = None
    if have != want or not recording.exists():
        raise SynthError(
            f"{root}: holds another or an interrupted synthetic recording; "
            "give a new folder or delete this one"
        )
    return _files(root, config)


def _files(root: Path, config: SynthConfig) -> SynthRecording:
    """Return where `write_synthetic(root, config)` puts everything."""
    return SynthRecording(
        root,
        root / CONTAINERS[config.container],
        root / "rig.toml",
        root / "calib_results.txt",
        root / "centreline.csv",
        root / "truth",
        config.frames,
    )


def _describe(c: SynthConfig, scene: FieldScene) -> dict[str, Any]:
    d = dataclasses.asdict(c)
    d["scene"] = dataclasses.asdict(scene)
    d["drive"] = dataclasses.asdict(c.drive)
    d["datum"] = {"lat_deg": c.datum[0], "lon_deg": c.datum[1], "alt_m": c.datum[2]}
    if math.isinf(scene.radius):
        d["scene"]["radius"] = None  # JSON has no infinity: null means straight rows
    return d
