"""A video of the drive: every frame with its class outlines and pose line, in recording order.

`.mp4`, `.m4v` and `.mov` are H.264 (yuv420p) through PyAV's bundled FFmpeg, which browsers,
VS Code and GitHub play; `.avi` is Motion JPEG through OpenCV. The file is written beside its
target and renamed when complete, so an interrupted render leaves no partial video.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from autolabel.dataset import Dataset
from autolabel.errors import PreviewError
from autolabel.label.draw import Image
from autolabel.stages.preview import caption, frame_name, frame_rows, labelled, put_text

H264 = (".mp4", ".m4v", ".mov")
MJPEG = (".avi",)


def write_video(
    dataset: str | Path,
    out: str | Path,
    *,
    fps: float = 5.0,
    width: int | None = None,
    advance: Callable[[int], None] | None = None,
) -> int:
    """Render every frame of a dataset with its outlines into a video; return the frame count.

    Args:
        dataset: the dataset folder.
        out: the video file to write; its suffix chooses the codec (see the module).
        fps: frames per second of the video.
        width: video width in pixels (default: the frames' own width).
        advance: progress callback, called once per frame.

    Raises:
        PreviewError: for another suffix, or a dataset without frames.
    """
    ds = Dataset(dataset)
    ds.manifest()
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in H264 + MJPEG:
        raise PreviewError(f"{out}: unsupported video type; use .mp4 (H.264) or .avi (MJPEG)")
    rows = frame_rows(ds)
    if not rows:
        raise PreviewError(f"{ds.root}: the dataset holds no frames to show")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.part{out.suffix}")
    sink = _H264(tmp, fps) if suffix in H264 else _Mjpeg(tmp, fps)
    size = (0, 0)
    try:
        for row in rows:
            image = labelled(ds, row)
            if size == (0, 0):
                w = width or image.shape[1]
                h = round(image.shape[0] * w / image.shape[1])
                size = (w - w % 2, h - h % 2)  # yuv420p needs even sizes
            frame = np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA), np.uint8)
            put_text(frame, frame_name(row), (8, 20))
            put_text(frame, caption(row), (8, size[1] - 10))
            sink.write(frame)
            if advance:
                advance(1)
        sink.close()
        tmp.replace(out)
    finally:
        sink.abort()
        tmp.unlink(missing_ok=True)
    return len(rows)


class _H264:
    """Frames to an H.264 (yuv420p) stream in an MP4-family container."""

    def __init__(self, path: Path, fps: float) -> None:
        import av  # PyAV takes half a second to import: only when a video is written

        self.av = av
        self.container = av.open(str(path), mode="w")
        self.fps = fps
        self.stream: Any = None
        self.done = False

    def write(self, frame: Image) -> None:
        if self.stream is None:
            rate = Fraction(round(self.fps * 1000), 1000)
            stream: Any = self.container.add_stream("libx264", rate=rate)
            stream.width, stream.height = frame.shape[1], frame.shape[0]
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": "20", "preset": "veryfast"}
            self.stream = stream
        packet = self.av.VideoFrame.from_ndarray(frame, format="bgr24")
        self.container.mux(self.stream.encode(packet))

    def close(self) -> None:
        if self.stream is not None:
            self.container.mux(self.stream.encode(None))
        self.container.close()
        self.done = True

    def abort(self) -> None:
        if not self.done:  # after another error: close what can be closed, keep that error
            self.done = True
            with contextlib.suppress(Exception):
                self.container.close()


class _Mjpeg:
    """Frames to Motion JPEG in an AVI file, through OpenCV."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps = path, fps
        self.writer: cv2.VideoWriter | None = None

    def write(self, frame: Image) -> None:
        if self.writer is None:
            size = (frame.shape[1], frame.shape[0])
            self.writer = cv2.VideoWriter(
                str(self.path), cv2.VideoWriter.fourcc(*"MJPG"), self.fps, size
            )
            if not self.writer.isOpened():
                raise PreviewError(f"{self.path}: OpenCV cannot write MJPEG video here")
        self.writer.write(frame)

    def close(self) -> None:
        self.abort()

    def abort(self) -> None:
        if self.writer is not None:
            self.writer.release()
            self.writer = None
