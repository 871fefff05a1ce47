"""The frames of a synthetic drive: rendered, noised and JPEG-encoded, in worker processes.

Rendering a realistic scene casts every ray against terrain and plants (about a second of
CPU for a 640x480 fisheye), so `render_frames` spreads the frames over `jobs` processes and
hands them back in order. Each frame's sensor noise comes from a generator seeded by the
configuration's seed and the frame's index, so the frames are the same however many
processes render them.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import TYPE_CHECKING, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.errors import SynthError
from autolabel.synth.render import Renderer
from autolabel.synth.scene import Poses
from autolabel.transform import Rigid, camera_mount

if TYPE_CHECKING:
    from autolabel.synth.record import SynthConfig


class Rendered(NamedTuple):
    """One frame as the recording and the truth store it."""

    jpeg: bytes
    truth: NDArray[np.uint8]
    """(H, W) true label ids."""
    edges: NDArray[np.uint8]
    """(H, W) distance to the nearest row edge in whole cm (`edge_png`)."""


def edge_png(distance: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Return edge distances (m) as whole centimetres, 0-254, and 255 where there is none."""
    cm = np.rint(np.nan_to_num(distance, nan=np.inf, posinf=np.inf) * 100.0)
    return np.where(np.isfinite(cm), np.minimum(cm, 254), 255).astype(np.uint8)


class _Job:
    """What a process needs to render any frame of one configuration."""

    def __init__(self, config: SynthConfig, poses: Poses) -> None:
        self.config, self.poses = config, poses
        self.renderer = Renderer(config.field_scene(), config.camera())
        self.mount: Rigid = camera_mount(config.camera_xyz, config.camera_rpy)

    def frame(self, i: int) -> Rendered:
        c, r = self.config, self.renderer
        T_field_base = self.poses.rigid(i)
        image, mask, edge = r.frame(
            T_field_base @ self.mount, T_field_base, c.rows_each_side, c.extent
        )
        if c.pixel_noise > 0:
            rng = np.random.default_rng([c.seed, 0x9E1, i])
            noise = rng.normal(0.0, c.pixel_noise, image.shape)
            image = np.clip(image + noise, 0, 255).astype(np.uint8)
            image[~r.valid.reshape(image.shape[:2])] = 0
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, c.jpeg_quality])
        if not ok:
            raise SynthError(f"frame {i}: OpenCV could not encode it as JPEG")
        return Rendered(jpeg.tobytes(), mask, edge_png(edge))


_JOB: list[_Job] = []


def _init(config: SynthConfig, poses: Poses) -> None:
    _JOB[:] = [_Job(config, poses)]


def _frame(i: int) -> Rendered:
    return _JOB[0].frame(i)


def render_frames(config: SynthConfig, poses: Poses, jobs: int = 1) -> Iterator[Rendered]:
    """Yield every frame of a drive at `poses` (one per frame), in order, on `jobs` processes."""
    n = len(poses.t)
    if jobs <= 1 or n < 4:
        job = _Job(config, poses)
        yield from (job.frame(i) for i in range(n))
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        jobs, mp_context=ctx, initializer=_init, initargs=(config, poses)
    ) as pool:
        yield from pool.map(_frame, range(n))
