"""Which virtual views each frame gets: a `Sampling` of yaw, pitch and roll, and presets.

Fixed lists, uniform draws from ranges, or both, drawn from a numpy Generator seeded by the
sampling seed and the frame's key, so a frame's views are the same whatever the order, the
number of workers or an interruption.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from autolabel.errors import ViewError
from autolabel.label.views import RELATIVE_TO, View


@dataclass(frozen=True)
class Sampling:
    """Which views each frame gets, in degrees. Lists combine: yaws x pitches x rolls."""

    fov_deg: float = 60.0
    width: int = 640
    height: int = 480
    yaw_deg: tuple[float, ...] = ()
    yaw_ranges: tuple[tuple[float, float], ...] = ()
    per_range: int = 1
    """Uniform draws from each yaw range, per frame."""
    pitch_deg: tuple[float, ...] = (0.0,)
    pitch_range: tuple[float, float] | None = None
    """When given, each view draws its pitch from it (instead of the list)."""
    roll_deg: tuple[float, ...] = (0.0,)
    roll_range: tuple[float, float] | None = None
    relative_to: str = "base"
    seed: int = 0
    class_bins: tuple[float, float] = (-5.0, 5.0)
    """Row angle (deg) below the first edge: 'right'; above the second: 'left'."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ViewError(f"view size {self.width}x{self.height}: give --size WxH with W, H > 0")
        if not 0 < self.fov_deg < 180:
            raise ViewError(
                f"--fov {self.fov_deg:g}: a pinhole view needs a field of view in (0, 180) deg"
            )
        ranges: list[tuple[str, tuple[float, float] | None]] = [
            ("--yaw-range", r) for r in self.yaw_ranges
        ]
        ranges += [("--pitch-range", self.pitch_range), ("--roll-range", self.roll_range)]
        for flag, r in ranges:
            if r is not None and not r[0] < r[1]:
                raise ViewError(f"{flag} {r[0]:g}:{r[1]:g} is empty: give LOW:HIGH with LOW < HIGH")
        if self.per_range < 1:
            raise ViewError(f"--per-range {self.per_range}: give 1 or more draws per range")
        if not self.pitch_deg or not self.roll_deg:
            raise ViewError("--pitch and --roll need at least one value")
        if self.relative_to not in RELATIVE_TO:
            raise ViewError(f"--relative-to {self.relative_to!r}: give 'base' or 'camera'")
        if not self.class_bins[0] <= self.class_bins[1]:
            raise ViewError(f"--class-bins {self.class_bins}: give LOW,HIGH with LOW <= HIGH")

    def draw(self, key: str) -> list[View]:
        """Return the views of the frame named `key` (e.g. 'recording/frame_id')."""
        rng = np.random.default_rng([self.seed, zlib.crc32(key.encode())])
        yaws = list(self.yaw_deg) or ([] if self.yaw_ranges else [0.0])
        for lo, hi in self.yaw_ranges:
            yaws += rng.uniform(lo, hi, self.per_range).tolist()
        out = []
        for yaw in yaws:
            for pitch in self.pitch_deg if self.pitch_range is None else [None]:
                for roll in self.roll_deg if self.roll_range is None else [None]:
                    p = rng.uniform(*self.pitch_range) if pitch is None else pitch  # type: ignore[misc]
                    r = rng.uniform(*self.roll_range) if roll is None else roll  # type: ignore[misc]
                    a, b, c = np.radians([yaw, p, r]).tolist()
                    out.append(View(a, b, c, self.relative_to))
        return out

    def to_dict(self) -> dict[str, Any]:
        """Return the sampling as JSON-able values (recorded in the manifest)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Sampling:
        """Return the sampling `to_dict` recorded (lists become tuples again)."""

        def tupled(v: Any) -> Any:
            return tuple(tupled(x) for x in v) if isinstance(v, list) else v

        names = {f.name for f in fields(cls)}
        return cls(**{k: tupled(v) for k, v in values.items() if k in names})


PRESETS: dict[str, dict[str, Any]] = {
    # Three classes from fixed yaws on a wide view (the first paper's left/straight/right).
    "classes-140": {"fov_deg": 140.0, "yaw_deg": (-27.0, 0.0, 27.0), "class_bins": (-13.5, 13.5)},
    # One random yaw in [-27, 27] per frame on the same wide view (its regression variant).
    "regression-140": {"fov_deg": 140.0, "yaw_ranges": ((-27.0, 27.0),)},
    # The later setting: 60 deg views, one yaw from each range, pitched 10 deg down.
    "ranges-60": {
        "fov_deg": 60.0,
        "yaw_ranges": ((-15.0, -5.0), (-5.0, 5.0), (5.0, 15.0)),
        "pitch_deg": (10.0,),
        "class_bins": (-5.0, 5.0),
    },
}


def preset(name: str, **overrides: Any) -> Sampling:
    """Return a preset sampling with `overrides` (None values are ignored).

    Yaws given in either form (a list or ranges) replace both of the preset's.
    """
    if name not in PRESETS:
        raise ViewError(f"unknown preset {name!r}: choose one of {', '.join(PRESETS)}")
    given = {k: v for k, v in overrides.items() if v is not None}
    base = dict(PRESETS[name])
    if "yaw_deg" in given or "yaw_ranges" in given:
        base.pop("yaw_deg", None)
        base.pop("yaw_ranges", None)
    return replace(Sampling(**base), **given)
