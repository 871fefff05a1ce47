"""Image evidence of where the crop is: a per-pixel crop-vs-lane score in [0, 1].

Fixed colour indices (`exg`, `exgr`, `cive`, `straw`) are thresholded per frame by Otsu over
the labelled ground; `masks:DIR` reads a user's plant masks; `learned` (the default) fits one
colour histogram per class in CIE Lab on the confident interior of the projected crop and lane
labels and scores every pixel by the posterior of crop, smoothed at plant scale. Every cue
reports how well it separates the two classes: the Bhattacharyya distance between its values
over the confident crop and lane interiors.

Images are BGR uint8, as OpenCV reads them. Everything works on whole (coarse) images.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.errors import RefineError

F32 = NDArray[np.float32]
Image = NDArray[np.uint8]
Bools = NDArray[np.bool_]

INDICES = ("exg", "exgr", "cive", "straw")
"""Fixed colour indices, each larger where a pixel looks more like crop than lane."""
CUES = ("learned", *INDICES)
"""Cue names `Cue.parse` accepts, besides `masks:DIR`."""

_LAB_BINS = (8, 16, 16)
"""Histogram bins of OpenCV's 8-bit L, a, b."""
_PRIOR = 0.01
"""Pseudo-count added to every histogram bin (after smoothing it over its neighbours)."""
_INDEX_BINS = 32


@dataclass(frozen=True, slots=True)
class Cue:
    """Which evidence to use: a name of `CUES`, or `masks` with the folder of plant masks."""

    name: str = "learned"
    masks: Path | None = None

    @classmethod
    def parse(cls, text: str) -> Cue:
        """Parse `learned`, `exg`, `exgr`, `cive`, `straw` or `masks:DIR`."""
        if text.startswith("masks:"):
            folder = Path(text[len("masks:") :])
            if not folder.is_dir():
                raise RefineError(f"cue {text!r}: {folder} is not a folder of plant-mask PNGs")
            return cls("masks", folder)
        if text not in CUES:
            raise RefineError(f"unknown cue {text!r}: give one of {', '.join(CUES)} or masks:DIR")
        return cls(text)

    def __str__(self) -> str:
        return f"masks:{self.masks}" if self.masks is not None else self.name

    def mask_image(self, key: str, size: tuple[int, int]) -> F32:
        """Return the plant mask `DIR/<key>.png` as floats in [0, 1] (nonzero: plant).

        Args:
            key: File stem of the mask (the frame id, or the image's stem).
            size: (width, height) the mask must have.
        """
        assert self.masks is not None
        path = self.masks / f"{key}.png"
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise RefineError(f"{path}: no readable plant mask (cue masks:{self.masks})")
        if (mask.shape[1], mask.shape[0]) != size:
            raise RefineError(
                f"{path} is {mask.shape[1]}x{mask.shape[0]} px but the image is "
                f"{size[0]}x{size[1]}; give masks of the frames' size"
            )
        return (mask > 0).astype(np.float32)


def colour_index(image: Image, name: str) -> F32:
    """Return a fixed colour index of a BGR image, larger where it looks more like crop.

    `exg`: excess green 2g - r - b of the chromatic coordinates (r = R / (R + G + B), ...);
    `exgr`: ExG - ExR with ExR = 1.4 r - g; `cive`: minus Kataoka's colour index of vegetation
    extraction, -(0.441 R - 0.811 G + 0.385 B + 18.787); `straw`: HLS saturation minus
    lightness (dark saturated leaves over bright, unsaturated straw).
    """
    f = image.astype(np.float32)
    b, g, r = f[..., 0], f[..., 1], f[..., 2]
    if name in ("exg", "exgr"):
        total = b + g + r + np.float32(1e-6)
        rn, gn, bn = r / total, g / total, b / total
        exg = 2.0 * gn - rn - bn
        out = exg if name == "exg" else exg - (1.4 * rn - gn)
        return np.asarray(out, dtype=np.float32)
    if name == "cive":
        cive: F32 = -(0.441 * r - 0.811 * g + 0.385 * b + 18.787)
        return cive
    if name == "straw":
        hls = cv2.cvtColor(image, cv2.COLOR_BGR2HLS).astype(np.float32)
        return (hls[..., 2] - hls[..., 1]) / np.float32(255.0)
    raise RefineError(f"unknown colour index {name!r}: give one of {', '.join(INDICES)}")


def otsu_threshold(values: F32) -> float:
    """Return the threshold maximising the between-class variance of `values` (256 bins)."""
    lo, hi = float(values.min()), float(values.max())
    if not hi > lo:
        return lo
    hist, edges = np.histogram(values, 256, (lo, hi))
    p = hist.astype(np.float64) / hist.sum()
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    m0 = np.cumsum(p * centres)
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (m0[-1] * w0 - m0) ** 2 / (w0 * (1.0 - w0))
    between = np.nan_to_num(between[:-1], nan=-1.0)
    best = np.flatnonzero(between >= between.max() * (1 - 1e-9))
    # Empty bins between two modes tie: take the middle of the tied thresholds.
    return float(0.5 * (edges[best[0] + 1] + edges[best[-1] + 1]))


def bhattacharyya(p: NDArray[np.float64], q: NDArray[np.float64]) -> float:
    """Return the Bhattacharyya distance -ln sum sqrt(p q) of two histograms (normalised here)."""
    p, q = p / p.sum(), q / q.sum()
    bc = float(np.sqrt(p * q).sum())
    return float(-np.log(max(bc, 1e-12)))


def _lab_bins(image: Image) -> NDArray[np.intp]:
    """Return the flat Lab histogram bin of every pixel of a BGR image, (H, W)."""
    lab = cv2.cvtColor(image, cv2.COLOR_BGR2LAB)
    nl, na, nb = _LAB_BINS
    il = lab[..., 0].astype(np.intp) * nl // 256
    ia = lab[..., 1].astype(np.intp) * na // 256
    ib = lab[..., 2].astype(np.intp) * nb // 256
    return (il * na + ia) * nb + ib


@dataclass(frozen=True, slots=True)
class Evidence:
    """A frame's evidence on its coarse grid, and how well the cue separates the classes."""

    score: F32
    """(h, w) crop-vs-lane score in [0, 1]: 1 looks like crop, 0 like lane."""
    separation: float
    """Bhattacharyya distance of the cue's values over the crop and lane interiors."""


def evidence(
    image: Image,
    cue: Cue,
    crop: Bools,
    lane: Bools,
    plant_mask: F32 | None = None,
    smooth: float = 1.0,
) -> Evidence:
    """Return the crop-vs-lane evidence of a coarse BGR image.

    Args:
        image: (h, w, 3) BGR uint8, each pixel the mean colour of a block of the frame.
        cue: Which evidence.
        crop: (h, w) confident crop interior of the projected labels (fit and separation).
        lane: (h, w) confident lane interior.
        plant_mask: (h, w) the user's plant mask, for `masks`.
        smooth: Gaussian sigma (coarse pixels) of the learned posterior: plant scale.
    """
    if cue.name == "masks":
        if plant_mask is None:
            raise RefineError("cue masks:DIR needs the frame's plant mask")
        score, separation = plant_mask.astype(np.float32), _separation(plant_mask, crop, lane)
    elif cue.name == "learned":
        score, separation = _learned(image, crop, lane)
    else:
        index = colour_index(image, cue.name)
        ground = crop | lane
        if not ground.any():
            return Evidence(np.zeros(index.shape, np.float32), 0.0)
        t = otsu_threshold(index[ground])
        score, separation = (index > t).astype(np.float32), _separation(index, crop, lane)
    if smooth > 0:
        # Plant scale: a label edge then sees the vegetation fade, not a cliff, so the
        # agreement peaks with the crop centred rather than on a plateau.
        score = np.asarray(cv2.GaussianBlur(score, (0, 0), smooth), dtype=np.float32)
    return Evidence(score, separation)


def _separation(values: F32, crop: Bools, lane: Bools) -> float:
    """Return the Bhattacharyya distance of the histograms of `values` in crop and lane."""
    if crop.sum() < 8 or lane.sum() < 8:
        return 0.0
    lo, hi = float(values.min()), float(values.max())
    if not hi > lo:
        return 0.0
    hc, _ = np.histogram(values[crop], _INDEX_BINS, (lo, hi))
    hl, _ = np.histogram(values[lane], _INDEX_BINS, (lo, hi))
    return bhattacharyya(hc + _PRIOR, hl + _PRIOR)


def _learned(image: Image, crop: Bools, lane: Bools) -> tuple[F32, float]:
    """Fit Lab histograms on the interiors; return the posterior of crop and the separation."""
    bins = _lab_bins(image)
    if crop.sum() < 8 or lane.sum() < 8:
        return np.full(bins.shape, 0.5, np.float32), 0.0
    hc, hl = _histogram(bins[crop]), _histogram(bins[lane])
    return _posterior(bins, hc, hl), bhattacharyya(hc, hl)


def _posterior(bins: NDArray[np.intp], hc: NDArray[np.float64], hl: NDArray[np.float64]) -> F32:
    pc, pl = hc / hc.sum(), hl / hl.sum()
    return np.asarray((pc / (pc + pl)).astype(np.float32)[bins], dtype=np.float32)


def lab_counts(image: Image, crop: Bools, lane: Bools) -> NDArray[np.float64]:
    """Return the raw Lab bin counts (2, bins) of the crop and lane pixels of a BGR image.

    Summed over frames they are a drive's appearance model (`learned_evidence`).
    """
    bins = _lab_bins(image)
    size = int(np.prod(_LAB_BINS))
    return np.stack([np.bincount(bins[m], minlength=size).astype(np.float64) for m in (crop, lane)])


def learned_evidence(image: Image, counts: NDArray[np.float64]) -> Evidence:
    """Return the unsmoothed `learned` cue of an image under a drive's Lab bin counts.

    `counts`: (2, bins) of crop and lane (`lab_counts` summed over frames).
    """
    hc, hl = (_smoothed(c) for c in counts)
    return Evidence(_posterior(_lab_bins(image), hc, hl), bhattacharyya(hc, hl))


def _histogram(bins: NDArray[np.intp]) -> NDArray[np.float64]:
    """Return the Lab histogram of flat bins, smoothed by [1, 2, 1] / 4 along each axis."""
    return _smoothed(np.bincount(bins, minlength=int(np.prod(_LAB_BINS))).astype(np.float64))


def _smoothed(counts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return Lab bin counts smoothed by [1, 2, 1] / 4 along each axis, plus the prior."""
    h = counts.reshape(_LAB_BINS)
    for axis in range(3):
        pad = np.pad(h, [(1, 1) if a == axis else (0, 0) for a in range(3)], mode="edge")
        lo = np.take(pad, range(h.shape[axis]), axis=axis)
        hi = np.take(pad, range(2, h.shape[axis] + 2), axis=axis)
        h = 0.5 * h + 0.25 * (lo + hi)
    return h.reshape(-1) + _PRIOR
