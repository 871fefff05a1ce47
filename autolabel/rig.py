"""The rig file: one TOML file that describes a robot. The one place that reads configuration.

`examples/rig.toml` in the source tree is an annotated example (errors never point there: a
pip install has no examples). Relative paths resolve against the rig file. Errors name the
file, the key, the form the value takes and, for a misspelt key, the key meant.

Long because every table of the rig (camera, gnss, attitude mounts, checks, field) is
validated here, with errors naming the file and key.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, replace
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.errors import RigError
from autolabel.transform import Rigid, camera_mount

CAMERA_INFO = "camera_info"
"""Value of `[camera].intrinsics` that means: use the recording's sensor_msgs/CameraInfo."""


@dataclass(frozen=True, slots=True)
class CameraRig:
    """The camera: where its calibration is, which topic it publishes, how it is mounted."""

    intrinsics: Path | None
    """Calibration file, or None to use the recording's CameraInfo."""
    image_topic: str | None
    info_topic: str | None
    xyz: tuple[float, float, float]
    """Optical centre in the base frame, metres."""
    rpy: tuple[float, float, float]
    """Camera body orientation in the base frame, radians (REP 103, positive pitch = down)."""
    max_incidence: float | None = None
    """Largest angle (rad) from the optical axis that the lens images, i.e. half the field of
    view of its image circle; None: what the calibration allows. Calibration files such as
    OcamCalib's have no image circle, so pixels in a fisheye's black corners would be labelled."""

    @property
    def T_base_camera(self) -> Rigid:
        """Transform from the camera optical frame into the robot base frame."""
        return camera_mount(self.xyz, self.rpy)


@dataclass(frozen=True, slots=True)
class GnssRig:
    """The GNSS receiver: topics and antenna positions in the base frame."""

    fix_topic: str | None
    heading_topic: str | None
    antenna_xyz: tuple[float, float, float]
    """Primary antenna (the one whose fixes are published) in the base frame, metres."""
    secondary_antenna_xyz: tuple[float, float, float] | None
    """Second antenna of a dual-antenna receiver; the heading is that of primary -> secondary."""
    heading_offset: float
    """Extra yaw (radians) added to the measured heading, e.g. for a baseline not along x."""

    @property
    def baseline_yaw(self) -> float:
        """Yaw (radians) of the antenna baseline in the base frame; 0 without a second antenna."""
        if self.secondary_antenna_xyz is None:
            return 0.0
        d = np.subtract(self.secondary_antenna_xyz, self.antenna_xyz)
        return float(math.atan2(d[1], d[0]))


@dataclass(frozen=True, slots=True)
class AttitudeMount:
    """How a heading/attitude sensor is mounted: its frame's rotation in the base frame."""

    topic: str | None
    """The source this mount is for; None: whichever heading topic is used."""
    rpy: tuple[float, float, float] | None
    """Sensor frame in the base frame, REP 103 roll, pitch, yaw (radians); None with from_tf."""
    from_tf: bool = False
    """Read base_frame -> the message's header.frame_id from the recording's /tf_static."""
    base_frame: str = "base_link"
    """The base's frame id in /tf_static (with from_tf)."""
    earth_referenced: bool | None = None
    """Whether the source's yaw is referenced to true north; None: by message type."""


@dataclass(frozen=True, slots=True)
class Checks:
    """Limits of extract's pose plausibility checks (SI units, radians)."""

    min_speed: float = 0.3
    """m/s: the heading is compared with the course over ground only faster than this."""
    max_heading_offset: float = math.radians(3.0)
    """Largest median |base yaw - course over ground| accepted."""
    max_tilt: float = math.radians(15.0)
    """Largest median |roll| or |pitch| accepted."""
    accept_heading_offset: bool = False
    """Go on (knowingly) with a larger heading offset."""
    accept_tilt: bool = False
    """Go on (knowingly) with a larger median roll or pitch."""


@dataclass(frozen=True, slots=True)
class FieldDefaults:
    """Field geometry defaults for the field-map stage."""

    lane_spacing: float = 1.25
    """Centre of one crop row to the centre of the next, metres."""
    crop_width: float = 0.6125
    """Width of a crop row, metres."""
    rows_each_side: int = 1
    """Unsurveyed neighbouring rows generated on each side of a surveyed row."""
    extent: float = 5.0
    """Look-ahead distance of the labelled ground, metres."""
    crop_fraction: float | None = None
    """The fraction of the lane spacing `crop_width` was derived from; None when the rig gave
    the width itself (a spacing given elsewhere then scales the default width, not this one)."""
    canopy_height: float = 0.0
    """Height of the crop rows' canopy above the ground, metres (0: flat strips)."""
    canopy_heights: tuple[tuple[int, float], ...] = ()
    """(field row id, canopy height m) of the rows not `canopy_height` high, by row id."""


@dataclass(frozen=True, slots=True)
class Rig:
    """A robot: camera, GNSS and field defaults, plus the raw table for provenance."""

    path: Path | None
    camera: CameraRig
    gnss: GnssRig
    field: FieldDefaults
    pipeline: dict[str, Any] = dataclass_field(default_factory=dict)
    """The optional `[pipeline]` table: per-stage options for `autolabel run`."""
    raw: dict[str, Any] = dataclass_field(default_factory=dict)
    """The parsed TOML, copied into every dataset."""
    attitude: tuple[AttitudeMount, ...] = ()
    """The `[attitude]` mount(s) of the heading/attitude sources."""
    checks: Checks = dataclass_field(default_factory=Checks)
    """The `[checks]` limits."""

    def mount_for(self, topic: str | None) -> AttitudeMount | None:
        """Return the mount given for `topic` (or the one without a topic), or None."""
        named = [m for m in self.attitude if m.topic is not None and m.topic == topic]
        found = named or [m for m in self.attitude if m.topic is None]
        return found[0] if found else None


_METRES = "[x, y, z] in metres in the base frame (x forward, y left, z up)"
FORMS = {
    "intrinsics": f"a calibration file (relative to the rig) or {CAMERA_INFO!r}",
    "topic": 'a topic name such as "/camera/image_raw/compressed"',
    "info_topic": 'a topic name such as "/camera/camera_info"',
    "fix_topic": 'a topic name such as "/gnss/fix"',
    "heading_topic": 'a topic name such as "/gnss/heading"',
    "xyz": _METRES,
    "antenna_xyz": _METRES,
    "secondary_antenna_xyz": _METRES,
    "rpy_deg": "[roll, pitch, yaw] in degrees (REP 103; positive pitch tilts down)",
    "max_incidence_deg": "degrees from the optical axis, between 0 and 180",
    "heading_offset_deg": "a number of degrees",
    "lane_spacing_m": "metres from one row's centre to the next, e.g. 1.25",
    "crop_width_m": "metres, less than lane_spacing_m, e.g. 0.6",
    "extent_m": "metres ahead, e.g. 5",
    "rows_each_side": "a whole number >= 0, e.g. 1",
    "min_speed_m_s": "metres per second, e.g. 0.3",
    "max_heading_offset_deg": "degrees, e.g. 3",
    "max_tilt_deg": "degrees, e.g. 15",
    "base_frame": 'a frame id such as "base_link"',
}
"""The form each rig value takes, named in the error when a value is wrong."""


ALIASES = {
    **dict.fromkeys(("roll", "pitch", "yaw", "rpy", "rpy_rad", "orientation"), "rpy_deg"),
    **dict.fromkeys(("x", "y", "z", "position", "pos", "translation", "offset"), "xyz"),
    **dict.fromkeys(("antenna", "antenna_position", "lever_arm"), "antenna_xyz"),
    **dict.fromkeys(("calibration", "calib", "intrinsic"), "intrinsics"),
    **dict.fromkeys(("image_topic", "camera_topic"), "topic"),
}
"""Keys people write for a rig key: suggested when the key itself is not near any."""


def near_key(key: str, known: set[str] | list[str]) -> str:
    """Return 'did you mean X?' for the known key a misspelt one means, else the known keys."""
    close = difflib.get_close_matches(key, sorted(known), n=1, cutoff=0.7)
    meant = close[0] if close else ALIASES.get(key.lower())
    if meant in known:
        return f"did you mean {meant}?"
    return f"known keys: {', '.join(sorted(known))}"


class _Table:
    """Typed access to one TOML table, with errors that name the file and key."""

    def __init__(self, data: dict[str, Any], name: str, where: str, base: Path) -> None:
        self.data, self.name, self.where, self.base = data, name, where, base
        self.used: set[str] = set()

    def error(self, key: str, msg: str) -> RigError:
        return RigError(f"{self.where}: [{self.name}].{key}: {msg}")

    def form(self, key: str, fallback: str) -> str:
        return FORMS.get(key, fallback)

    def get(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def str_(self, key: str, default: str | None = None) -> str | None:
        v = self.get(key, default)
        if v is not None and not isinstance(v, str):
            raise self.error(key, f"expected {self.form(key, 'a string')}, got {v!r}")
        return v

    def num(self, key: str, default: float, *, positive: bool = False) -> float:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.error(key, f"expected {self.form(key, 'a number')}, got {v!r}")
        if positive and v <= 0:
            raise self.error(key, f"must be > 0 ({self.form(key, 'a number')}), got {v!r}")
        return float(v)

    def vec3(self, key: str, default: tuple[float, float, float] | None) -> Any:
        v = self.get(key, default)
        if v is None:
            return None
        ok = isinstance(v, list | tuple) and len(v) == 3
        if not ok or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v
        ):
            raise self.error(
                key, f"expected {self.form(key, 'three numbers [x, y, z]')}, got {v!r}"
            )
        return tuple(float(x) for x in v)

    def path(self, key: str) -> Path | None:
        v = self.str_(key)
        if v is None or v == CAMERA_INFO:
            return None
        p = Path(v).expanduser()
        p = p if p.is_absolute() else self.base / p
        if not p.is_file():
            raise self.error(key, f"file not found: {p}")
        return p

    def check_unknown(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], f"unknown key; {near_key(unknown[0], self.used)}")


def _table(data: dict[str, Any], name: str, where: str, base: Path) -> _Table:
    sub = data.get(name, {})
    if not isinstance(sub, dict):
        raise RigError(f"{where}: [{name}] must be a table")
    return _Table(sub, name, where, base)


def parse_rig(
    data: dict[str, Any], where: str = "rig", base: Path | None = None, *, camera: bool = True
) -> Rig:
    """Validate a parsed rig table; `where` names it in errors, `base` resolves paths.

    With `camera` False (a GNSS track alone, `extract --track-only`) the rig needs no
    `[camera]` table, nor `[camera].intrinsics`.
    """
    base = base or Path.cwd()
    known = {"camera", "gnss", "field", "pipeline", "attitude", "checks"}
    for key in data:
        if key not in known:
            close = difflib.get_close_matches(key, sorted(known), n=1, cutoff=0.6)
            hint = f"did you mean [{close[0]}]?" if close else f"expected one of {sorted(known)}"
            raise RigError(f"{where}: [{key}]: unknown table; {hint}")

    cam = _table(data, "camera", where, base)
    intrinsics_value = cam.str_("intrinsics")
    if intrinsics_value is None and camera:
        raise cam.error("intrinsics", f"missing: give {FORMS['intrinsics']}")
    max_incidence = None
    if cam.get("max_incidence_deg") is not None:
        value = cam.num("max_incidence_deg", 0.0)
        if not 0 < value < 180:
            raise cam.error("max_incidence_deg", f"must be between 0 and 180 degrees, got {value}")
        max_incidence = math.radians(value)
    camera_rig = CameraRig(
        intrinsics=cam.path("intrinsics"),
        image_topic=cam.str_("topic"),
        info_topic=cam.str_("info_topic"),
        xyz=cam.vec3("xyz", (0.0, 0.0, 1.0)),
        rpy=tuple(math.radians(a) for a in cam.vec3("rpy_deg", (0.0, 0.0, 0.0))),  # type: ignore[arg-type]
        max_incidence=max_incidence,
    )
    if camera_rig.xyz[2] <= 0:
        raise cam.error(
            "xyz", f"the camera must be above the ground (z > 0), got {camera_rig.xyz[2]}"
        )
    cam.check_unknown()

    gn = _table(data, "gnss", where, base)
    gnss = GnssRig(
        fix_topic=gn.str_("fix_topic"),
        heading_topic=gn.str_("heading_topic"),
        antenna_xyz=gn.vec3("antenna_xyz", (0.0, 0.0, 0.0)),
        secondary_antenna_xyz=gn.vec3("secondary_antenna_xyz", None),
        heading_offset=math.radians(gn.num("heading_offset_deg", 0.0)),
    )
    if gnss.secondary_antenna_xyz is not None and np.allclose(
        gnss.secondary_antenna_xyz[:2], gnss.antenna_xyz[:2]
    ):
        raise gn.error("secondary_antenna_xyz", "must differ from antenna_xyz in x or y")
    gn.check_unknown()

    field_defaults = parse_field(data, where)

    pipeline = data.get("pipeline", {})
    if not isinstance(pipeline, dict):
        raise RigError(f"{where}: [pipeline] must be a table")
    return Rig(
        None, camera_rig, gnss, field_defaults, pipeline, data,
        attitude=parse_attitude(data, where, base), checks=parse_checks(data, where, base),
    )  # fmt: skip


def parse_attitude(data: dict[str, Any], where: str, base: Path) -> tuple[AttitudeMount, ...]:
    """Validate `[attitude]` (one table) or `[[attitude]]` (one per source, each with a topic)."""
    raw = data.get("attitude", [])
    entries = [raw] if isinstance(raw, dict) else raw
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise RigError(f"{where}: [attitude] must be a table or an array of tables")
    mounts: list[AttitudeMount] = []
    for entry in entries:
        at = _Table(entry, "attitude", where, base)
        from_tf = at.get("from_tf", False)
        if not isinstance(from_tf, bool):
            raise at.error("from_tf", f"expected true or false, got {from_tf!r}")
        rpy = at.vec3("rpy_deg", None)
        if from_tf and rpy is not None:
            raise at.error("rpy_deg", "give either rpy_deg = [roll, pitch, yaw] or from_tf = true")
        earth = at.get("earth_referenced")
        if earth is not None and not isinstance(earth, bool):
            raise at.error("earth_referenced", f"expected true or false, got {earth!r}")
        mount = AttitudeMount(
            topic=at.str_("topic"),
            rpy=None if rpy is None else tuple(math.radians(a) for a in rpy),  # type: ignore[arg-type]
            from_tf=from_tf,
            base_frame=at.str_("base_frame", "base_link") or "base_link",
            earth_referenced=earth,
        )
        if len(entries) > 1 and mount.topic is None:
            raise at.error("topic", "each of several [[attitude]] tables names its topic")
        at.check_unknown()
        mounts.append(mount)
    return tuple(mounts)


def parse_checks(data: dict[str, Any], where: str, base: Path) -> Checks:
    """Validate the `[checks]` table."""
    ch = _table(data, "checks", where, base)
    d = Checks()
    flags = {}
    for key in ("accept_heading_offset", "accept_tilt"):
        flags[key] = ch.get(key, False)
        if not isinstance(flags[key], bool):
            raise ch.error(key, f"expected true or false, got {flags[key]!r}")
    checks = Checks(
        min_speed=ch.num("min_speed_m_s", d.min_speed, positive=True),
        max_heading_offset=math.radians(
            ch.num("max_heading_offset_deg", math.degrees(d.max_heading_offset), positive=True)
        ),
        max_tilt=math.radians(ch.num("max_tilt_deg", math.degrees(d.max_tilt), positive=True)),
        accept_heading_offset=flags["accept_heading_offset"],
        accept_tilt=flags["accept_tilt"],
    )
    ch.check_unknown()
    return checks


def parse_field(data: dict[str, Any], where: str = "rig") -> FieldDefaults:
    """Validate the `[field]` table of a parsed rig (a dataset keeps a copy of its rig)."""
    fd = _table(data, "field", where, Path.cwd())
    defaults = FieldDefaults()  # (a slots dataclass has no class-level default values)
    spacing = fd.num("lane_spacing_m", defaults.lane_spacing, positive=True)
    given = "crop_width_m" in fd.data
    width = fd.num("crop_width_m", spacing * 0.49, positive=True)
    rows = fd.get("rows_each_side", defaults.rows_each_side)
    if isinstance(rows, bool) or not isinstance(rows, int) or rows < 0:
        raise fd.error("rows_each_side", f"expected a whole number >= 0, got {rows!r}")
    if width >= spacing:
        raise fd.error("crop_width_m", f"must be less than lane_spacing_m ({spacing}), got {width}")
    extent = fd.num("extent_m", defaults.extent, positive=True)
    canopy = fd.num("canopy_height_m", defaults.canopy_height)
    if canopy < 0:
        raise fd.error("canopy_height_m", f"must be >= 0, got {canopy!r}")
    per_row = []
    table = fd.get("canopy_heights", {})
    if not isinstance(table, dict):
        raise fd.error("canopy_heights", f"expected a table of row id = height (m), got {table!r}")
    for key, value in table.items():
        if not key.lstrip("-").isdigit():
            raise fd.error("canopy_heights", f"row id {key!r} is not a whole number")
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not 0 <= value < math.inf:
            raise fd.error("canopy_heights", f"row {key}: expected a height >= 0 m, got {value!r}")
        per_row.append((int(key), float(value)))
    crop_fraction = None if given else 0.49
    field_defaults = FieldDefaults(
        spacing, width, rows, extent, crop_fraction, canopy, tuple(sorted(per_row))
    )
    fd.check_unknown()
    return field_defaults


def load_rig(path: str | Path, *, camera: bool = True) -> Rig:
    """Read and validate a rig TOML file (`camera` False: no `[camera]` needed, see parse_rig).

    Raises:
        RigError: naming the file and key, for a missing file, bad TOML or a bad value.
    """
    p = Path(path)
    if not p.is_file():
        raise RigError(f"{p}: rig file not found")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise RigError(f"{p}: not valid TOML: {err}") from err
    rig = parse_rig(data, where=p.name, base=p.resolve().parent, camera=camera)
    return replace(rig, path=p.resolve())
