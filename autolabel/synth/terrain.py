"""The ground of a synthetic field: a smooth height over row coordinates, and wheel tracks.

The height is a function of arc length along the rows and lateral offset (`FieldScene`'s row
coordinates): a grade that swings along the rows (two sines, the steepest grade `grade_pct`),
a slope across them that rises to the left, and small bumps. It is 0 at the surveyed row's
start. The robot's wheels run in tracks sunk below that ground by depths that vary slowly and
apart on the left and right, so the body rolls and pitches against the terrain; its pose is
that of a rigid body resting on its four wheels (`rest_on`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.synth.outline import smooth_noise
from autolabel.synth.world import World

F64 = NDArray[np.float64]


_STEP = 0.02
"""Spacing of the height tables, metres."""
_LAT = 40.0
"""The tables span lateral offsets within this many metres of the surveyed row."""


def _wavenumbers(world: World) -> tuple[float, float, float]:
    """Return the wavenumbers (rad/m) of the two grade sines and of the cross-slope's swing."""
    length = world.grade_length_m
    return 2 * math.pi / length, 2 * math.pi / (0.43 * length), 2 * math.pi / (2.3 * length)


@dataclass(frozen=True)
class Terrain:
    """The ground height of a scene and the depth of its wheel tracks.

    The height's parts are tabulated every `_STEP` m (along the rows: the grade's profile,
    the cross-slope and the bumps' along-row factors; across them: the bumps' lateral
    factors) and read back by linear interpolation, micrometres from the sines they sample.
    """

    world: World
    phases: tuple[float, ...]
    """Phases of the grade, cross-slope and bump sines (radians), from the seed."""
    s0: float
    along: tuple[F64, ...]
    """Per arc length: the profile, the cross-slope, the bumps' factor, the ripple's cos, sin."""
    across: tuple[F64, ...]
    """Per lateral offset from -_LAT: the bumps' factor, the ripple's cos and sin."""
    ruts: F64
    """(2, n) smooth noise in [0, 1] of the left and right tracks' depth, every `RUT_STEP` m."""
    ruts_s0: float

    RUT_STEP = 0.05

    @classmethod
    def build(cls, world: World, row_length: float, seed: int) -> Terrain:
        """Draw the phases and the wheel tracks of a scene from its seed; tabulate the height."""
        rng = np.random.default_rng([seed, 0x7E44])
        p = tuple(float(v) for v in rng.uniform(0, 2 * math.pi, 7))
        s = np.arange(-10.0, row_length + 10.0 + cls.RUT_STEP, cls.RUT_STEP)
        ruts = 0.5 + 0.5 * np.clip(smooth_noise(rng, 2, s, 3.0) / 2.0, -1, 1)
        g = world.grade_pct / 100.0
        k1, k2, k3 = _wavenumbers(world)

        def profile(x: F64) -> F64:
            out: F64 = -g * (0.7 / k1 * np.cos(k1 * x + p[0]) + 0.3 / k2 * np.cos(k2 * x + p[1]))
            return out

        a = np.arange(-40.0, row_length + 40.0 + _STEP, _STEP)
        ripple = 2 * math.pi * 0.6 * a / 1.3 + p[5]
        along = tuple(
            np.ascontiguousarray(v)
            for v in (
                profile(a) - profile(np.zeros(1)),
                world.cross_slope_pct / 100.0 * (1.0 + 0.4 * np.sin(k3 * a + p[2])),
                np.sin(2 * math.pi * a / 2.1 + p[3]),
                np.cos(ripple),
                np.sin(ripple),
            )
        )
        c = np.arange(-_LAT, _LAT + _STEP, _STEP)
        b = 2 * math.pi * 0.8 * c / 1.3
        across = (np.sin(2 * math.pi * c / 1.7 + p[4]), np.cos(b), np.sin(b))
        return cls(world, p, float(a[0]), along, across, ruts, float(s[0]))

    @staticmethod
    def _lerp(tables: tuple[F64, ...], x0: float, x: F64) -> list[F64]:
        """Return 1-D tables sampled every `_STEP` m from `x0`, interpolated at `x` (clamped)."""
        u = np.clip((x - x0) / _STEP, 0.0, tables[0].size - 1.000001)
        i = u.astype(np.int64)
        t = u - i
        return [tab[i] * (1 - t) + tab[i + 1] * t for tab in tables]

    def bounds(self) -> tuple[float, float]:
        """Return (h, c): everywhere |height| <= h + c * |lat| (a bound for culling rays)."""
        if self.world.flat:
            return 0.0, 0.0
        h = float(np.abs(self.along[0]).max()) + 1.5 * self.world.bumps_m
        return h, float(np.abs(self.along[1]).max())

    def grade(self, s: F64) -> F64:
        """Return the grade along the rows (dh/ds) at arc lengths `s`."""
        w, p = self.world, self.phases
        g = w.grade_pct / 100.0
        k1, k2, _ = _wavenumbers(w)
        out: F64 = g * (0.7 * np.sin(k1 * s + p[0]) + 0.3 * np.sin(k2 * s + p[1]))
        return out

    def height(self, s: F64, lat: F64) -> F64:
        """Return the ground height (m) at row coordinates, arrays of one shape."""
        s, lat = np.asarray(s, dtype=np.float64), np.asarray(lat, dtype=np.float64)
        shape = np.broadcast(s, lat).shape
        if self.world.flat:
            return np.zeros(shape)
        s, lat = np.broadcast_to(s, shape).ravel(), np.broadcast_to(lat, shape).ravel()
        fin = np.isfinite(s) & np.isfinite(lat)
        s, lat = np.where(fin, s, 0.0), np.where(fin, lat, 0.0)
        bumps = self.world.bumps_m
        a = self._lerp(self.along if bumps else self.along[:2], self.s0, s)
        out = a[0] + a[1] * lat
        if bumps:
            c = self._lerp(self.across, -_LAT, lat)
            out = out + bumps * (a[2] * c[0] + 0.5 * (a[4] * c[1] + a[3] * c[2]))
        return np.where(fin, out, np.nan).reshape(shape)

    def rut_depths(self, s: F64) -> tuple[F64, F64]:
        """Return the depth (m) of the left and right wheel tracks at arc lengths `s`."""
        x = np.clip((np.asarray(s, dtype=np.float64) - self.ruts_s0) / self.RUT_STEP, 0, None)
        i = np.minimum(np.floor(x).astype(np.int64), self.ruts.shape[1] - 2)
        t = x - i
        v = self.ruts[:, i] * (1 - t) + self.ruts[:, i + 1] * t
        d = self.world.rut_depth_m
        return d * v[0], d * v[1]
