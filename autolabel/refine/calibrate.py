"""Camera-mount calibration: the mount correction that best fits many frames' crop evidence.

Each frame keeps its recorded pose; only the mount changes, and the same change applies to
every frame, so zero-mean pose noise averages out while a mount error does not. The search
is over roll, pitch, yaw and height (and, when asked, the lateral mount offset, which a
single frame cannot tell from a row offset). On raster grounds with the lane spacing known,
each round sums the rows' balances (`refine.balance`: a score the rows' apparent width
cannot move) at a central composite design around the current mount and steps to the zero
of their linear model (Gauss-Newton); otherwise it climbs the agreement: a quadratic model
of it over the same design, moving to the fitted maximum. The step halves every round. The
evidence is fitted on each frame's confident interior (pixels labelled alike over the core
of the search box) and fitted again around the corrected mount before the last rounds. The
uncertainty is a block jackknife over eight stretches of the drive plus a systematic part
(docs/refine.md).

Long because the scored problem (`_Problem`: supports, evidence, batched candidate labels,
the balances) and the searches over it (`calibrate_mount`, its flatness check) change
together.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.errors import RefineError
from autolabel.field.ground import CROP, LANE, GroundLabeller
from autolabel.field.maplabel import RasterLabeller
from autolabel.field.terrain import Terrain
from autolabel.refine.agreement import SampleGrid, agreement, core_labeller, fast_labeller
from autolabel.refine.balance import BalanceFrame, balance_frame, balance_sums, gauss_newton_step
from autolabel.refine.cues import F32, Cue, evidence
from autolabel.refine.quadratic import design, place, quadratic_max
from autolabel.refine.search import INTERIOR, MIN_PIXELS, MIN_SEPARATION
from autolabel.transform import Rigid, camera_mount

F64 = NDArray[np.float64]

CanopyModel = Callable[
    [int, Sequence[Rigid], NDArray[np.float32]], tuple[NDArray[np.uint8], NDArray[np.bool_]]
]
"""(frame index, M mounts `T_base_camera`, (N, 3) optical rays) -> (M, N) balance codes of the
rays' ground points over the rows' whole periods (`refine.balance.half_rows`' coding) and
whether each ray sees crop under a standing canopy (`refine.canopy_joint`): the balances the
mount search then zeroes are the image's less those the canopy itself shows."""

PARAMS = ("roll", "pitch", "yaw", "z", "y")
"""Mount corrections: REP 103 angles of the camera body (rad) and its base-frame z, y (m)."""
BOX = (math.radians(3.0), math.radians(3.0), math.radians(3.0), 0.10, 0.10)
"""Default half-widths of the search per parameter."""
PROBE = (math.radians(1.0), math.radians(1.0), math.radians(1.0), 0.05, 0.05)
"""Steps at which a usable optimum must lose agreement (else it is flat)."""
MIN_DROP = 0.001
"""Agreement a parameter must lose at +-PROBE from the optimum."""
MIN_BALANCE = 0.01
"""Rms change of the rows' balances a parameter must make at +-PROBE (`_check_balances`)."""
MIN_FRAMES = 5
BLOCKS = 8
"""Stretches of the drive the jackknife leaves out one at a time."""
SYSTEMATIC = (math.radians(0.15), math.radians(0.12), math.radians(0.06), 0.008, 0.01)
"""Error per `PARAMS` that no spread over frames shows: about the largest error left on the
demo (50-200 frames of the noise-free drive, mount perturbed), and roll and height as they
came out at the true mount of the ideal scene (80 frames, measured or true poses, learned or
true-mask cues; a 10-frame drive) once the balance's halves were placed to 1.25 mm
(docs/refine.md)."""


@dataclass(frozen=True, slots=True)
class CalibrationFrame:
    """One frame for calibration: its coarse image and its ground at the recorded pose."""

    image: NDArray[np.uint8]
    """(h, w, 3) coarse BGR image (`SampleGrid.coarse`)."""
    tilt: Rigid
    """The measured attitude (the level base frame from the base; identity if level)."""
    T_ground_level: Rigid
    """The planar base pose in the labeller's ground frame."""
    labeller: GroundLabeller
    plant_mask: F32 | None = None
    terrain: Terrain | None = None
    """The ground surface in the labeller's ground frame (None: the plane z = 0)."""


@dataclass(frozen=True, slots=True)
class Calibration:
    """A mount correction and how much the evidence supports it."""

    delta: tuple[float, ...]
    """Correction per `PARAMS` (rad, rad, rad, m, m); 0 for fixed ones."""
    uncertainty: tuple[float, ...]
    """Standard error per `PARAMS` (0 for fixed ones): the block jackknife's and `SYSTEMATIC`
    combined in quadrature."""
    jackknife: tuple[float, ...]
    """The block jackknife's part alone: the spread over stretches of the drive."""
    score_before: float
    score_after: float
    used: tuple[int, ...]
    """Indices of the frames whose evidence separated the classes."""
    method: str = "agreement"
    """What the last rounds fitted: `balance` (the rows' balances, `refine.balance`) or
    `agreement` (labellers other than a raster, or no lane spacing given)."""


def corrected_mount(
    xyz: Sequence[float], rpy: Sequence[float], delta: Sequence[float] | F64
) -> Rigid:
    """Return `T_base_camera` of a mount (m, rad) with a correction per `PARAMS`."""
    dr, dp, dy, dz, dl = delta
    return camera_mount([xyz[0], xyz[1] + dl, xyz[2] + dz], [rpy[0] + dr, rpy[1] + dp, rpy[2] + dy])


class _Problem:
    """The frames' rays, labelled pixels and evidence, scored for candidate mounts."""

    def __init__(
        self,
        grid: SampleGrid,
        frames: Sequence[CalibrationFrame],
        mount: Callable[[F64], Rigid],
        box: Sequence[float],
        free: Sequence[bool],
        cue: Cue,
        margin: float = 0.0,
        spacing: float | None = None,
        canopy: CanopyModel | None = None,
    ) -> None:
        self.grid, self.frames, self.mount, self.box, self.free = grid, frames, mount, box, free
        self.cue, self.canopy = cue, canopy
        self.margin = margin
        # Score only the cores of crop and lane: the labelled crop width is a convention the
        # plants need not fill, and scoring the edges biases height by centimetres.
        self.labellers = [core_labeller(f.labeller, margin) for f in frames]
        self.pixels: list[NDArray[np.intp]] = []
        self.rays: list[NDArray[np.float32]] = []
        # A fixed support: the pixels every mount of the box's core labels. Scored over
        # each candidate's own labelled pixels, a mount could gain by moving the look-ahead
        # or the near edge over pixels that happen to agree.
        corners = self._corners(INTERIOR, np.zeros(5))
        for k, f in enumerate(frames):
            full = fast_labeller(f.labeller)
            labels = self._labels(k, grid.rays, grid.index, corners, full)
            keep = (labels > 0).all(axis=0)
            self.pixels.append(grid.index[keep])
            self.rays.append(grid.rays[keep].astype(np.float32))
        self.evidence: list[F32 | None] = [None] * len(frames)
        self.full: list[F32 | None] = [None] * len(frames)
        self.separation = np.zeros(len(frames))
        self.balance: list[BalanceFrame] | None = None
        # The map's rasters whole (their fine drawing places the rows' midlines).
        rasters = [f.labeller for f in frames if isinstance(f.labeller, RasterLabeller)]
        if spacing and len(rasters) == len(frames):
            ref = mount(np.zeros(5))
            self.balance = [
                balance_frame(
                    lab,
                    spacing,
                    grid.rays,
                    grid.index,
                    grid.shape,
                    f.T_ground_level @ f.tilt @ ref,
                    f.T_ground_level,
                    f.terrain,
                )
                for f, lab in zip(frames, rasters, strict=True)
            ]

    def _corners(self, scale: float, centre: F64) -> list[F64]:
        out = [centre.copy()]
        for i, (b, f) in enumerate(zip(self.box, self.free, strict=True)):
            if f:
                for sign in (-1.0, 1.0):
                    d = centre.copy()
                    d[i] += sign * scale * b
                    out.append(d)
        return out

    def _labels(
        self,
        k: int,
        rays: F64 | NDArray[np.float32],
        _pixels: NDArray[np.intp],
        deltas: Sequence[F64],
        labeller: GroundLabeller | None = None,
        mounts: Sequence[Rigid] | None = None,
    ) -> NDArray[np.uint8]:
        """Return (M, N) labels of frame k's rays under M mount corrections (core labels).

        `mounts` are the corrections' mounts when the caller made them once for all frames.
        """
        f = self.frames[k]
        pre = f.T_ground_level @ f.tilt
        mounts = mounts if mounts is not None else [self.mount(d) for d in deltas]
        # All candidates at once: (M, 3, 3) rotations and (M, 3) origins in the ground frame.
        rot = np.stack([pre.rotation @ m.rotation for m in mounts])
        origin = np.stack([pre.apply(m.translation) for m in mounts])
        dirs = np.asarray(rays, np.float32)[None] @ rot.astype(np.float32).transpose(0, 2, 1)
        down = dirs[:, :, 2] < -1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            if f.terrain is None:
                z = origin[:, None, 2].astype(np.float32)
                lam = np.where(down, -z / dirs[:, :, 2], np.nan)
            else:  # one vectorised intersection per candidate mount (a few dozen)
                lam = np.stack(
                    [f.terrain.intersect(o, *d.T) for o, d in zip(origin, dirs, strict=True)]
                )
        labeller = labeller or self.labellers[k]
        if isinstance(labeller, RasterLabeller):
            # Offsets from the first candidate's origin: one float32 lookup for all of them.
            o0 = origin[0, :2]
            rel = (origin[:, None, :2] - o0).astype(np.float32) + lam[:, :, None] * dirs[:, :, :2]
            dx, dy = rel[..., 0].ravel(), rel[..., 1].ravel()
            labels = labeller.label_offsets((float(o0[0]), float(o0[1])), dx, dy)
        else:
            xy = origin[:, None, :2].astype(np.float32) + lam[:, :, None] * dirs[:, :, :2]
            labels = labeller.label(xy.reshape(-1, 2))
        return np.asarray(labels, dtype=np.uint8).reshape(len(mounts), len(rays))

    def fit_evidence(self, centre: F64) -> None:
        """Fit every frame's evidence on its interior around a mount correction."""
        corners = self._corners(INTERIOR, centre)
        shape = self.grid.shape
        for k, f in enumerate(self.frames):
            labels = self._labels(k, self.rays[k], self.pixels[k], corners)
            crop, lane = np.zeros(shape[0] * shape[1], bool), np.zeros(shape[0] * shape[1], bool)
            crop[self.pixels[k]] = (labels == CROP).all(axis=0)
            lane[self.pixels[k]] = (labels == LANE).all(axis=0)
            if min(crop.sum(), lane.sum()) < MIN_PIXELS:
                self.evidence[k], self.separation[k] = None, 0.0
                continue
            # No smoothing: blurring the image spreads far crop over more ground than near
            # crop and biases pitch and height (by 2 deg on the demo), while many frames
            # already smooth the agreement that one frame's search needs smoothed.
            crop_, lane_ = crop.reshape(shape), lane.reshape(shape)
            ev = evidence(f.image, self.cue, crop_, lane_, f.plant_mask, smooth=0.0)
            self.full[k] = ev.score.reshape(-1).astype(np.float32)
            self.evidence[k] = ev.score.reshape(-1)[self.pixels[k]]
            self.separation[k] = ev.separation

    def usable(self) -> list[int]:
        return [
            k
            for k, e in enumerate(self.evidence)
            if e is not None and self.separation[k] >= MIN_SEPARATION
        ]

    def frame_scores(self, deltas: Sequence[F64], frames: Sequence[int]) -> F64:
        """Return (F, M) agreements of each of `frames` under each mount correction."""
        out = np.zeros((len(frames), len(deltas)))
        mounts = [self.mount(d) for d in deltas]
        for row, k in enumerate(frames):
            e = self.evidence[k]
            assert e is not None
            labels = self._labels(k, self.rays[k], self.pixels[k], deltas, mounts=mounts)
            out[row] = agreement(labels, e)
        return out

    def scores(self, deltas: Sequence[F64], frames: Sequence[int]) -> F64:
        """Return the mean agreement over `frames` of each mount correction."""
        return np.asarray(self.frame_scores(deltas, frames).mean(axis=0), dtype=np.float64)

    def balance_sums(
        self, deltas: Sequence[F64], frames: Sequence[int]
    ) -> tuple[F64, F64, F64 | None, F64 | None]:
        """Return (F, M, G) signed and total evidence per frame, correction and group.

        With a canopy model, the groups are the rows' whole periods (a standing row's crop
        in the image reaches beyond its flat strip), and the signed and total of the evidence
        the canopy itself shows at each candidate (crop and not crop at the frame's mean
        evidence of each, at the first candidate) come too; else None for those.
        """
        assert self.balance is not None
        mounts = [self.mount(d) for d in deltas]
        signed, total, m_signed, m_total = [], [], [], []
        for k in frames:
            bf, e = self.balance[k], self.full[k]
            assert e is not None
            ev = np.clip(e[bf.pixels], np.float32(0.02), np.float32(0.98))
            if self.canopy is None:
                codes = self._labels(k, bf.rays, bf.pixels, deltas, bf.halves, mounts)
            else:
                codes, crop = self.canopy(k, mounts, bf.rays)
                s, t = balance_sums(codes, _seen(crop, codes, ev), bf)
                m_signed.append(s)
                m_total.append(t)
            s, t = balance_sums(codes, ev, bf)
            signed.append(s)
            total.append(t)
        if self.canopy is None:
            return np.stack(signed), np.stack(total), None, None
        return np.stack(signed), np.stack(total), np.stack(m_signed), np.stack(m_total)

    def settle(
        self, start: F64, frames: Sequence[int], scale: float, rounds: int
    ) -> tuple[F64, list[F64]]:
        """Return the correction Gauss-Newton on the rows' balances reaches from `start`.

        Each round sums the balances over `frames` at a central composite design of
        half-widths `scale * box` and steps to the zero of their linear model (at most two
        half-widths), halving the scale; the jackknife, as in `climb`, is of the last round.
        """
        x = start.copy()
        free = np.flatnonzero(self.free)
        unit = design(len(free))
        jack: list[F64] = []
        for r in range(rounds):
            h = scale * np.asarray(self.box)[free]
            sums = self.balance_sums([place(x, free, u * h) for u in unit], frames)
            if r == rounds - 1:
                for keep in _left_out(len(frames)):
                    jack.append(place(x, free, h * _solve(unit, sums, keep)))
            x = place(x, free, h * _solve(unit, sums, slice(None)))
            scale *= 0.5
        box = np.asarray(self.box)
        return np.clip(x, -box, box), jack

    def climb(
        self, start: F64, frames: Sequence[int], scale: float, rounds: int
    ) -> tuple[F64, list[F64]]:
        """Return the correction a trust-region quadratic climb from `start` reaches.

        Each round scores a central composite design of half-widths `scale * box` around
        the current correction, fits a quadratic to the mean agreement, moves to its
        maximum within the design (or to the best design point), and halves the scale.
        Also returns, for the block jackknife, the last round's quadratic maximum with each
        of `BLOCKS` consecutive stretches of the frames (drive order) left out: neighbouring
        frames see the same plants and share pose errors, so only whole stretches are
        independent. Those maxima may lie up to four design half-widths out.
        """
        x = start.copy()
        free = np.flatnonzero(self.free)
        jack: list[F64] = []
        for r in range(rounds):
            h = scale * np.asarray(self.box)[free]
            unit = design(len(free))
            cands = [place(x, free, u * h) for u in unit]
            per_frame = self.frame_scores(cands, frames)
            total = per_frame.mean(axis=0)
            if r == rounds - 1:
                for keep in _left_out(len(frames)):
                    best = quadratic_max(unit, per_frame[keep].mean(axis=0), limit=4.0)
                    jack.append(place(x, free, h * best))
            x = place(x, free, h * quadratic_max(unit, total))
            scale *= 0.5
        box = np.asarray(self.box)
        return np.clip(x, -box, box), jack


def _seen(crop: NDArray[np.bool_], codes: NDArray[np.uint8], ev: F32) -> F32:
    """Return (M, N) evidence a canopy's crop rays would give, at the image's own levels.

    The levels are the median evidence, over the first candidate's coded rays, of those it
    sees crop and of the others: the image's balances are diluted by its imperfect evidence
    (soil in the plants, leaves on the soil), and the canopy's must be diluted alike. Medians,
    so that where the canopy and the image disagree (a row wider than the canopy fitted) the
    levels stay those of crop and of soil.
    """
    band = codes[0] > 0
    levels = []
    for sel, default in ((band & crop[0], 0.98), (band & ~crop[0], 0.02)):
        levels.append(np.float32(np.median(ev[sel])) if sel.any() else np.float32(default))
    return np.where(crop, levels[0], levels[1]).astype(np.float32)


def _solve(
    unit: F64, sums: tuple[F64, F64, F64 | None, F64 | None], keep: Sequence[int] | slice
) -> F64:
    """Return the Gauss-Newton step of the balances of the frames `keep` (`balance_sums`)."""
    signed, total, m_signed, m_total = sums
    target = None
    if m_signed is not None and m_total is not None:
        target = _ratio(m_signed[keep].sum(0), m_total[keep].sum(0))
    return gauss_newton_step(unit, signed[keep].sum(0), total[keep].sum(0), target)


def _ratio(signed: F64, total: F64) -> F64:
    """Return (M, G) balances, 0 for groups without evidence."""
    return np.asarray(np.where(total > 0, signed / np.maximum(total, 1e-300), 0.0), np.float64)


def _left_out(n: int) -> list[list[int]]:
    """Return the frames (of `n`, drive order) kept as each of `BLOCKS` stretches is left out."""
    blocks = min(BLOCKS, n)
    kept = [[i for i in range(n) if i * blocks // n != g] for g in range(blocks)]
    return [k for k in kept if k]


def calibrate_mount(
    grid: SampleGrid,
    frames: Sequence[CalibrationFrame],
    xyz: Sequence[float],
    rpy: Sequence[float],
    cue: Cue,
    *,
    lateral: bool = False,
    margin: float = 0.15,
    box: Sequence[float] = BOX,
    min_frames: int = MIN_FRAMES,
    spacing: float | None = None,
    advance: Callable[[int], None] | None = None,
    canopy: CanopyModel | None = None,
    start: Sequence[float] | None = None,
    height: bool = True,
    check: bool = True,
) -> Calibration:
    """Return the mount correction that best fits the frames' evidence.

    Args:
        grid: The camera's sample grid.
        frames: The frames, at their recorded poses.
        xyz: The mount's position in the base frame, m.
        rpy: Its REP 103 roll, pitch, yaw, rad.
        cue: Which evidence.
        lateral: Also fit the lateral mount offset (else it stays fixed).
        margin: Score only crop and lane this far (m) from their edges.
        box: Half-widths of the search per `PARAMS`.
        min_frames: Frames whose evidence separates the classes that a calibration needs.
        spacing: The lane spacing (m): with it, and raster grounds, the last rounds zero the
            rows' balances (`refine.balance`) instead of climbing the agreement.
        advance: Progress callback: one unit per step of ten.
        canopy: A standing canopy (`refine.canopy_joint`): the balances zeroed are the
            image's less the canopy's own at each candidate (raster grounds with `spacing`
            only; the agreement's climb ignores it).
        start: A correction to start from (a previous search's), searched from a finer step.
        height: Fit the camera's height (else it stays the measured one, as a fixed lateral
            offset does: over a standing canopy the crop's outlines cannot tell the camera's
            height from the canopy's, docs/refine.md).
        check: Refuse an optimum the flat strips' agreement hardly prefers (`_check_flat`);
            over a standing canopy their agreement is not the one to judge by.

    Raises:
        RefineError: when too few frames show the crop, or the optimum is flat.
    """
    step = advance or (lambda n: None)
    free = (True, True, True, height, lateral)
    mount = lambda d: corrected_mount(xyz, rpy, d)  # noqa: E731
    problem = _Problem(grid, frames, mount, box, free, cue, margin, spacing, canopy)
    x = np.zeros(5) if start is None else np.asarray(start, dtype=np.float64)
    problem.fit_evidence(x)
    step(1)
    used = problem.usable()
    if len(used) < min_frames:
        raise RefineError(
            f"only {len(used)} of {len(frames)} frames show crop and lane apart with cue "
            f"{cue} (need {min_frames}); give more frames, frames with vegetation, or another "
            "--cue"
        )
    # From a previous search's correction, its last (finer) rounds are enough.
    coarse, rounds = (0.5, 5) if start is None else (1 / 8, 2)
    if problem.balance is None:
        x, _ = problem.climb(x, used, coarse, rounds)
    else:
        x, _ = problem.settle(x, used, coarse, rounds)
    step(4)
    problem.fit_evidence(x)
    used = [k for k in used if k in problem.usable()] or problem.usable()
    method = "agreement" if problem.balance is None else "balance"
    if problem.balance is None:
        x, jack = problem.climb(x, used, 1 / 16, 2)
    else:
        x, jack = problem.settle(x, used, 1 / 16, 3)
    step(4)
    before, after = problem.scores([np.zeros(5), x], used)
    if check:
        _check_flat(problem, x, used, free)
    step(2)
    e = np.array(jack)
    g = len(e)
    se = np.sqrt((g - 1) / g * ((e - e.mean(axis=0)) ** 2).sum(axis=0)) if g > 1 else 0 * x
    total = np.where(free, np.hypot(se, np.asarray(SYSTEMATIC)), 0.0)
    return Calibration(
        tuple(map(float, x)),
        tuple(map(float, total)),
        tuple(map(float, se)),
        float(before),
        float(after),
        tuple(used),
        method,
    )


def _with(x: F64, i: int, v: float) -> F64:
    y = x.copy()
    y[i] = v
    return y


def _check_flat(problem: _Problem, x: F64, used: Sequence[int], free: Sequence[bool]) -> None:
    """Refuse an optimum the score hardly prefers in some free parameter.

    With the balances (`method` balance), what counts is theirs: a parameter the balances
    hardly change with cannot be fixed by zeroing them (the agreement over the cores may be
    all but flat in roll then: 1 deg moves the rows by 2 cm, inside the cores' 15 cm margins).
    Else the agreement must drop by `MIN_DROP` either way.
    """
    if problem.balance is not None:
        _check_balances(problem, x, used, free)
        return
    at = float(problem.scores([x], used)[0])
    for i, (p, f) in enumerate(zip(PROBE, free, strict=True)):
        if not f:
            continue
        lo, hi = problem.scores([_with(x, i, x[i] - p), _with(x, i, x[i] + p)], used)
        drop = at - 0.5 * (lo + hi)
        if drop < MIN_DROP:
            raise _flat("the agreement changes", drop, i)


def _check_balances(problem: _Problem, x: F64, used: Sequence[int], free: Sequence[bool]) -> None:
    """Refuse an optimum whose balances hardly change at +-PROBE of some free parameter.

    The change is half the difference of the groups' balances between the two probes, their
    mass-weighted rms over the groups both probes see: 0.03-0.24 on the demo's drives (the
    smallest: roll on 12 frames of 320x240), under `MIN_BALANCE` when no row shows it.
    """
    for i, (p, f) in enumerate(zip(PROBE, free, strict=True)):
        if not f:
            continue
        sums = problem.balance_sums([_with(x, i, x[i] - p), _with(x, i, x[i] + p)], used)
        signed, total = sums[0].sum(axis=0), sums[1].sum(axis=0)
        seen = (total > 0).all(axis=0)
        b = signed[:, seen] / total[:, seen]
        w = total[:, seen].mean(axis=0)
        change = 0.5 * math.sqrt(float((w * (b[1] - b[0]) ** 2).sum() / max(w.sum(), 1e-300)))
        if change < MIN_BALANCE:
            raise _flat("the rows' balances change", change, i)


def _flat(score: str, change: float, i: int) -> RefineError:
    """Return the refusal of an optimum whose `score` (and its verb) moves by only `change`."""
    p = PROBE[i]
    unit = f"{math.degrees(p):g} deg" if i < 3 else f"{p * 100:g} cm"
    return RefineError(
        f"flat optimum: {score} by only {change:.4f} with {PARAMS[i]} +-{unit}; the "
        "frames cannot fix it (use frames with clear rows, or keep the measured mount)"
    )
