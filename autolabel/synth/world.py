"""How far a synthetic field departs from the labeller's model: outlines, canopy, terrain.

The field model autolabel labels with is a flat map of straight-edged strips. A `World` says
what the synthetic field has besides: plant rows with ragged, varying outlines (the outline a
person would trace is the truth for crop), a canopy standing on the ground, ground that rises,
falls and tilts across the rows, and wheel tracks of uneven depth that roll the robot against
the terrain. `World()` is the strip model itself (the `ideal` scene); `SCENES` holds the
presets `autolabel demo --scene` offers. Lengths in metres, grades and slopes in per cent.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

CANOPY_SHAPES = ("mound", "box")
"""Cross-sections of a canopy: a rounded mound (strawberries) or a flat-topped hedge."""


@dataclass(frozen=True, slots=True)
class World:
    """The departures of a synthetic field from flat straight-edged strips (all 0: none)."""

    ragged_m: float = 0.0
    """Standard deviation of the leaf edges' wander about the row's outline, m."""
    ragged_length_m: float = 0.08
    """Along-row correlation length of that wander, m."""
    leaf_reach_m: float = 0.0
    """Largest reach of single leaves beyond the outline into the lane, m."""
    leaf_spacing_m: float = 0.12
    """Mean along-row spacing of those leaves, m."""
    width_variation: float = 0.0
    """Relative swing of a row's width along it (0.15: +-15 %) over `width_length_m`."""
    width_length_m: float = 3.0
    """Along-row length over which the width swings, m."""
    row_width_spread: float = 0.0
    """Relative spread of the mean width between rows (0.06: each row within +-6 %)."""
    centre_wander_m: float = 0.0
    """Largest lateral wander of the plants' line about the row's centreline, m."""
    gap_rate_per_m: float = 0.0
    """Gaps in a row (missing plants) per metre of row."""
    gap_length_m: float = 0.35
    """Length of a gap, m."""
    dent_rate_per_m: float = 0.0
    """Dents (one side of the row pulled in) per metre of row."""
    dent_depth_m: float = 0.06
    """Depth of a dent, m."""
    canopy_height_m: float = 0.0
    """Height of the plants above the ground at the row's middle, m (0: flat plants)."""
    row_heights_m: tuple[tuple[int, float], ...] = ()
    """Rows of their own height, (k, m): k the row's index in the scene (0 the surveyed row,
    positive to its left: lat = k lane spacings); the others stand `canopy_height_m` tall."""
    canopy_shape: str = "mound"
    """`mound` (rounded, elliptic cross-section) or `box` (flat top, vertical sides)."""
    grade_pct: float = 0.0
    """Largest grade along the rows, %; the grade swings between -grade and +grade."""
    grade_length_m: float = 20.0
    """Along-row wavelength of the main grade swing, m (a second one is 0.43 of it)."""
    cross_slope_pct: float = 0.0
    """Mean slope across the rows, %, rising to the left; it swings by 40 % of itself."""
    bumps_m: float = 0.0
    """Amplitude of small bumps of the ground (a ~2 m pattern), m."""
    rut_depth_m: float = 0.0
    """Largest depth of a wheel track below the ground; left and right vary apart, m."""
    track_m: float = 1.25
    """Distance between the robot's left and right wheels, m (the wheels run in the lanes)."""
    wheelbase_m: float = 1.0
    """Distance between the robot's front and rear axles, m."""
    weed_cover: float = 0.0
    """Share of the lanes covered by weeds (green, labelled lane)."""

    def __post_init__(self) -> None:
        if self.canopy_shape not in CANOPY_SHAPES:
            raise ValueError(f"canopy shape {self.canopy_shape!r}: expected one of {CANOPY_SHAPES}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not v >= 0:
                raise ValueError(f"{f.name} must be >= 0, got {v}")
        for name in ("ragged_length_m", "leaf_spacing_m", "width_length_m", "gap_length_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        rows = tuple((int(k), float(h)) for k, h in self.row_heights_m)  # JSON gives lists
        object.__setattr__(self, "row_heights_m", rows)
        if any(not h >= 0 for _, h in rows):
            raise ValueError(f"row_heights_m must be >= 0, got {self.row_heights_m}")
        if self.grade_length_m <= 0 or self.track_m <= 0 or self.wheelbase_m <= 0:
            raise ValueError("grade_length_m, track_m and wheelbase_m must be > 0")
        if self.width_variation >= 0.5 or self.row_width_spread >= 0.5 or self.weed_cover > 0.5:
            raise ValueError("width_variation, row_width_spread and weed_cover must be < 0.5")

    @property
    def strips(self) -> bool:
        """Whether the rows are the model's exact strips (no outline departs from them)."""
        return not (
            self.ragged_m
            or self.leaf_reach_m
            or self.width_variation
            or self.row_width_spread
            or self.centre_wander_m
            or self.gap_rate_per_m
            or self.dent_rate_per_m
        )

    @property
    def flat(self) -> bool:
        """Whether the ground is the plane z = 0."""
        return not (self.grade_pct or self.cross_slope_pct or self.bumps_m)

    @property
    def standing(self) -> bool:
        """Whether any plants stand above the ground (a canopy height, or a row's own)."""
        return self.canopy_height_m > 0 or any(h > 0 for _, h in self.row_heights_m)

    @property
    def ideal(self) -> bool:
        """Whether this is the labeller's own model: strips on flat ground, flat plants."""
        return (
            self.strips
            and self.flat
            and not self.standing
            and not self.rut_depth_m
            and not self.weed_cover
        )

    def with_terrain_grade(self, pct: float) -> World:
        """Return this world with its grade set to `pct` and the rest of the terrain scaled.

        The cross-slope and the bumps scale with the grade, so 0 makes the ground flat; the
        wheel tracks keep their depths (they roll the robot against the ground either way).
        """
        if not pct >= 0:
            raise ValueError(f"terrain grade must be >= 0 %, got {pct}")
        if self.grade_pct == 0:
            return dataclasses.replace(self, grade_pct=pct)
        f = pct / self.grade_pct
        return dataclasses.replace(
            self,
            grade_pct=pct,
            cross_slope_pct=f * self.cross_slope_pct,
            bumps_m=f * self.bumps_m,
        )


_OUTLINES = World(
    ragged_m=0.02,
    leaf_reach_m=0.07,
    width_variation=0.15,
    row_width_spread=0.06,
    centre_wander_m=0.025,
    gap_rate_per_m=0.06,
    dent_rate_per_m=0.3,
    weed_cover=0.03,
)
"""Strawberry rows as a person traces them: the outlines of both non-ideal scenes."""

SCENES: dict[str, World] = {
    "ideal": World(),
    "realistic": dataclasses.replace(
        _OUTLINES,
        canopy_height_m=0.15,
        grade_pct=1.5,
        grade_length_m=25.0,
        cross_slope_pct=1.0,
        bumps_m=0.01,
        rut_depth_m=0.02,
    ),
    "hilly": dataclasses.replace(
        _OUTLINES,
        canopy_height_m=0.25,
        grade_pct=6.0,
        grade_length_m=14.0,
        cross_slope_pct=3.0,
        bumps_m=0.015,
        rut_depth_m=0.03,
    ),
}
"""The scenes of `autolabel demo --scene`: the model's own world, a strawberry field on gently
rolling ground, and the same on hills with a taller canopy."""
