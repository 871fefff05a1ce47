"""The row pose read from a label mask: the lateral offset and heading that best explain it.

Paper III reads the robot's heading and lateral offset from a network's predicted mask and
compares them with GNSS. Here the mask is fitted with the project stage's own geometry: for a
candidate shift `d` (m, along the ground's lateral axis) and turn `psi` (rad) of the base, the
field map's labeller is asked for the label of every sampled pixel's ground point, and the
candidate whose labels agree with the most mask pixels wins. The truth's pose therefore fits
its own mask exactly.

The ground point of a pixel in the *planar base frame* (origin under the base, x along its
heading, z up; roll and pitch applied) does not depend on the candidate: it is computed once per
camera, mount and attitude (every frame without measured roll and pitch shares it). A candidate
only moves and turns those points in the ground plane: each turn is applied once, each shift is
one addition, vectorised over all candidates and pixels. The search is coarse to fine: a grid of
candidates on a coarse pixel grid, then finer grids on finer pixel grids around the best (ties:
their mean). From the second level on a level moves a point less than a crop row or lane is
wide, so a pixel labelled alike at a 3x3 probe grid of the level's candidates (corners, edge
middles, centre) has that label at every candidate: it adds the same count to each, and only
the others (the pixels near a row's edge, a few percent) are labelled at every candidate.
On a terrain (`--ground track|survey`) the rays meet it once per frame, at the reference pose.

Long because the fitter's levels, its ground points, the pruning and the batched labelling
share one set of buffers and caches.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.camera.base import CameraModel
from autolabel.evaluate.edgemap import EdgeMap
from autolabel.evaluate.nearedge import Turned, near_edge_hits, turned
from autolabel.field.ground import (
    BACKGROUND,
    IGNORE,
    Ground,
    GroundLabeller,
    StraightRows,
    label_rows,
    level_terrain,
)
from autolabel.field.terrain import Terrain, ground_t
from autolabel.transform import Rigid, rot_z

F64 = NDArray[np.float64]
Mask = NDArray[np.uint8]
_CHUNK = 2_000_000
"""Ground points labelled per labeller call (bounds the temporaries)."""


@dataclass(frozen=True, slots=True)
class Search:
    """The coarse-to-fine search: half-ranges of the first grid, steps per axis, pixel budgets.

    Each level's grid spans one step of the level before on each side of its best candidate.
    """

    lateral: float = 0.5
    """Half-range of the first level's lateral shifts, m. Keep it under half the lane spacing:
    rows shifted by one spacing look alike, and the fit would snap to a neighbouring row."""
    heading: float = math.radians(10.0)
    """Half-range of the first level's turns, rad."""
    steps: tuple[int, ...] = (11, 11, 11, 11)
    """Candidates per axis at each level (odd, so the centre is tried)."""
    pixels: tuple[int, ...] = (2_000, 8_000, 32_000, 64_000)
    """Sampled pixels of each level (a regular grid of about that many)."""
    prune: bool = True
    """From the second level on, label at every candidate only the pixels whose label differs
    somewhere on a 3x3 probe grid of the level's candidates (False: all of them)."""


@dataclass(frozen=True, slots=True)
class PoseFit:
    """The fitted pose relative to the reference pose the ground was built for."""

    lateral: float
    """Fitted minus reference lateral offset, m (NaN when the mask shows no crop or lane where
    the field map could be seen)."""
    heading: float
    """Fitted minus reference heading, rad (NaN likewise)."""
    agreement: float
    """Fraction of the scored pixels whose fitted label equals the mask's."""


@dataclass(frozen=True, slots=True)
class _Level:
    stride: int
    index: NDArray[np.intp]
    """Flat image indices of the sampled pixels that have a ray."""
    rays: F64
    """(3, N) their rays in the base frame's orientation (the mount's rotation applied)."""


@dataclass(frozen=True, slots=True)
class _Hits:
    """Where a level's rays meet the ground, in the planar base frame."""

    x: F64
    y: F64
    """(N,) ground point of each ray, m (NaN where it misses the ground)."""
    hit: NDArray[np.bool_]
    """(N,) rays that meet the ground (in the look-ahead, when clipped)."""


@dataclass(frozen=True, slots=True)
class _Move:
    """How a candidate moves the planar base-frame points into the labeller's ground frame."""

    origin: F64
    """The reference base's ground-frame position (x, y), m."""
    axis: F64
    """The unit ground-frame direction of a positive shift."""
    yaw0: float
    """The reference base's ground-frame yaw, rad."""
    labeller: GroundLabeller

    @property
    def turned(self) -> Turned:
        """Return the move without its labeller, for `near_edge_hits`."""
        return Turned(self.origin, self.axis, self.yaw0)


class PoseFitter:
    """Fit row poses to masks of one camera on one mount; sampled rays are computed once.

    Args:
        camera: The frames' camera.
        T_base_camera: The camera mount (optical frame in the base frame).
        search: The search grids.
    """

    def __init__(self, camera: CameraModel, T_base_camera: Rigid, search: Search | None = None):
        self.search = search or Search()
        if len(self.search.steps) != len(self.search.pixels) or not self.search.steps:
            raise ValueError("give one pixel budget per search level")
        self.width, self.height = int(camera.width), int(camera.height)
        self.mount = T_base_camera
        self._levels = [self._level(camera, n) for n in self.search.pixels]
        self._cache: tuple[tuple[bytes, bytes, float | None], list[_Hits]] | None = None

    def _level(self, camera: CameraModel, budget: int) -> _Level:
        stride = max(1, math.ceil(math.sqrt(self.width * self.height / budget)))
        u, v = np.meshgrid(
            np.arange(0, self.width, stride, dtype=np.float64),
            np.arange(0, self.height, stride, dtype=np.float64),
        )
        rays = camera.pixel_to_ray(np.stack([u.ravel(), v.ravel()], axis=1))
        ok = np.isfinite(rays).all(axis=1)
        index = (v.ravel()[ok] * self.width + u.ravel()[ok]).astype(np.intp)
        return _Level(stride, index, np.ascontiguousarray(self.mount.rotation @ rays[ok].T))

    def fit(
        self,
        mask: Mask,
        ground: Ground,
        lateral_axis: tuple[float, float] = (0.0, 1.0),
        clip_extent: float | None = None,
    ) -> PoseFit:
        """Return the shift and turn of the base that best explain a mask.

        Args:
            mask: (H, W) uint8 ids of the camera's image (255: not scored).
            ground: The reference pose's ground (`T_ground_base`, labeller and terrain), as
                the project stage builds it. On a terrain the rays meet it at the reference
                pose and the candidates move those points (a shift of centimetres moves the
                terrain under them by far less than a pixel); a canopy is not modelled.
            lateral_axis: Unit ground-frame direction a positive lateral shift moves the base
                (the row frame's y: (0, 1) for the `local` geometry).
            clip_extent: Label only ground points whose planar base-frame x is in
                [0, clip_extent] (the `map` geometry's look-ahead, which moves with the base);
                None when the labeller clips itself.
        """
        if mask.shape != (self.height, self.width):
            raise ValueError(f"mask {mask.shape} is not the camera's {(self.height, self.width)}")
        T = ground.T_ground_base
        R = T.rotation
        yaw0 = math.atan2(R[1, 0], R[0, 0])
        # The base's roll and pitch (planar base frame: x along its heading, z up), and the
        # optical centre there, at the base's height.
        tilt = rot_z(-yaw0) @ R
        centre = tilt @ self.mount.translation + np.array([0.0, 0.0, T.translation[2]])
        origin = np.asarray(T.translation[:2], dtype=np.float64)
        move = _Move(origin, np.asarray(lateral_axis, dtype=np.float64), yaw0, ground.labeller)
        flat = mask.reshape(-1)
        best = (0.0, 0.0)
        lat, head = self.search.lateral, self.search.heading
        agreement = math.nan
        ground_hits = self._ground(tilt, centre, clip_extent, level_terrain(ground.terrain, T))
        for i, (level, steps) in enumerate(zip(self._levels, self.search.steps, strict=True)):
            points, want, const, total = self._footprint(level, ground_hits[i], flat)
            d = best[0] + np.linspace(-lat, lat, steps)
            psi = best[1] + np.linspace(-head, head, steps)
            if i == 0 or not self.search.prune:
                hits = self._agreement(points, want, move, d, psi)
            elif isinstance(move.labeller, EdgeMap):
                hits = near_edge_hits(points, want, move.turned, d, psi, move.labeller)
            else:
                hits = self._pruned(points, want, move, d, psi)
            top = hits == hits.max()
            if i == 0 and (top.all() or not (want != BACKGROUND).any()):
                return PoseFit(math.nan, math.nan, math.nan)  # no crop or lane to fit
            dd, pp = np.meshgrid(d, psi, indexing="ij")
            best = (float(dd[top].mean()), float(pp[top].mean()))
            agreement = (int(hits.max()) + const) / total if total else math.nan
            lat, head = 2 * lat / (steps - 1), 2 * head / (steps - 1)
        return PoseFit(best[0], best[1], agreement)

    def _ground(
        self, tilt: F64, centre: F64, clip: float | None, terrain: Terrain | None = None
    ) -> list[_Hits]:
        """Return every level's rays' ground points for a tilt (the last one's are kept).

        On the plane they depend on the camera, its mount and the base's roll, pitch and
        height only, so frames without measured attitude all share them; a terrain is the
        frame's own.
        """
        key = (tilt.tobytes(), centre.tobytes(), clip)
        cached = self._cache
        if terrain is None and cached is not None and cached[0] == key:
            return cached[1]
        out = []
        for level in self._levels:
            d = tilt @ level.rays
            lam = ground_t(terrain, centre, d[0], d[1], d[2])  # NaN: misses it
            with np.errstate(invalid="ignore"):
                x = centre[0] + lam * d[0]
                y = centre[1] + lam * d[1]
                hit = np.isfinite(lam)
                if clip is not None:
                    hit &= (x >= 0.0) & (x <= clip)
            out.append(_Hits(x, y, hit))
        if terrain is None:
            self._cache = (key, out)  # one assignment: threads sharing the fitter see either
        return out

    @staticmethod
    def _footprint(level: _Level, hits: _Hits, flat: Mask) -> tuple[F64, Mask, int, int]:
        """Return the scored pixels' ground points that can be labelled, and their mask ids.

        The points are (2, N) planar base-frame x, y. Also how many of the level's other
        pixels the mask scores as background (they agree with every candidate), and how
        many it scores at all.
        """
        got = flat[level.index]
        scored = got != IGNORE
        pick = np.flatnonzero(scored & hits.hit)
        want = got[pick]
        const = int(np.count_nonzero(got == BACKGROUND)) - int(np.count_nonzero(want == BACKGROUND))
        return np.stack([hits.x[pick], hits.y[pick]]), want, const, int(np.count_nonzero(scored))

    def _pruned(
        self, points: F64, want: Mask, move: _Move, shifts: F64, turns: F64
    ) -> NDArray[np.int64]:
        """Return `_agreement`, labelling at every candidate only points whose label can vary.

        The points are labelled at a 3x3 probe grid of the candidates (the corners, edge
        middles and centre); one labelled alike by all nine keeps that label at every
        candidate in between (the field's rows and lanes are wider than the grid moves a
        point), so it adds the same count to each and is counted once.
        """
        probe = np.array([0, len(shifts) // 2, len(shifts) - 1])
        turn = np.array([0, len(turns) // 2, len(turns) - 1])
        labels = np.concatenate(
            [lab for _, lab in self._labels(points, move, shifts[probe], turns[turn])]
        ).reshape(9, -1)
        varies = (labels != labels[0]).any(axis=0)
        fixed = int(np.count_nonzero(labels[0][~varies] == want[~varies]))
        return self._agreement(points[:, varies], want[varies], move, shifts, turns) + fixed

    def _agreement(
        self, points: F64, want: Mask, move: _Move, shifts: F64, turns: F64
    ) -> NDArray[np.int64]:
        """Return (shifts, turns): how many points the labeller labels as `want`."""
        out = np.zeros((len(shifts), len(turns)), dtype=np.int64)
        for start, labels in self._labels(points, move, shifts, turns):
            same = np.equal(labels, want).view(np.uint8)
            out[start : start + len(labels)] = same.sum(axis=2, dtype=np.int64)
        return out

    def _labels(
        self, points: F64, move: _Move, shifts: F64, turns: F64
    ) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """Yield (first shift, (shifts, turns, points) labels) in chunks of the shifts.

        The points are turned once per turn; a shift then only adds its offset.
        """
        n, k = points.shape[1], len(turns)
        per = max(1, _CHUNK // max(1, k * n))
        xr, yr = turned(points, move.turned, turns)  # (turns, points)
        labeller = move.labeller
        rows = labeller if isinstance(labeller, StraightRows) else None
        size = min(per, len(shifts)) * k * n
        # Work buffers reused by every chunk (fresh temporaries this large cost page faults);
        # straight rows label the coordinates in place (as their `label` does on copies).
        bx, by, bt = (np.empty(size, dtype=np.float64) for _ in range(3))
        work = [np.empty(size, dtype=np.bool_) for _ in range(5)] if rows else []
        for start in range(0, len(shifts), per):
            s = shifts[start : start + per]
            m = len(s) * k * n
            x, y = (b[:m].reshape(len(s), k, n) for b in (bx, by))
            np.add(xr, (s * move.axis[0])[:, None, None], out=x)
            np.add(yr, (s * move.axis[1])[:, None, None], out=y)
            if rows is not None:
                labels = label_rows(rows, x.reshape(-1), y.reshape(-1), bt[:m], work)
            else:
                labels = labeller.label(np.stack([x.reshape(-1), y.reshape(-1)], axis=1))
            yield start, labels.reshape(len(s), k, n)
