"""Camera frames out of image messages: raw pixels to PNG, compressed bytes passed through.

Long because the raw encodings table, the compressed formats' header readers and the JPEG
checks (libjpeg's warnings, from the markers or captured from a decode) belong together.

`sensor_msgs/Image` is decoded in every encoding rosbags-image knows, honouring `step` (row
padding) and `is_bigendian`, into OpenCV order (grey, BGR; 16-bit stays 16-bit) and stored
losslessly as PNG. `sensor_msgs/CompressedImage` bytes are stored unchanged (no second JPEG
loss); their header gives the image size, and a JPEG's marker structure is checked for what
libjpeg would warn about ("Corrupt JPEG data: ..."), without decoding it. `jpeg_warnings`
decodes one and captures every warning libjpeg prints, for code that decodes frames anyway.
"""

from __future__ import annotations

import os
import struct
import sys
import tempfile
import threading
from typing import Any, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.errors import CorruptFrame, UnsupportedEncoding
from autolabel.png import encode_png

__all__ = [
    "RAW_ENCODINGS",
    "Frame",
    "compressed_frame",
    "decode_raw",
    "jpeg_structure_warnings",
    "jpeg_warnings",
    "raw_frame",
    "raw_stored_as",
]


class Frame(NamedTuple):
    """One frame ready to store."""

    data: bytes
    """File content: the recorded JPEG/PNG bytes, or PNG of the decoded pixels."""
    ext: str
    """File extension with the dot: '.jpg' or '.png'."""
    width: int
    height: int
    encoding: str
    """Recorded encoding: the Image `encoding` or the CompressedImage `format`."""
    stored_as: str
    """What the file holds: 'jpeg' or 'png' passthrough, or 'png:<mono8|mono16|bgr8|bgr16>'."""
    warnings: tuple[str, ...] = ()
    """What libjpeg would warn about a JPEG's markers ('Corrupt JPEG data: 3 extraneous ...')."""


# encoding -> (numpy dtype, channels in memory, OpenCV conversion to BGR or None)
RAW_ENCODINGS: dict[str, tuple[type[np.generic], int, int | None]] = {
    "mono8": (np.uint8, 1, None),
    "mono16": (np.uint16, 1, None),
    "8UC1": (np.uint8, 1, None),
    "16UC1": (np.uint16, 1, None),
    "bgr8": (np.uint8, 3, None),
    "bgr16": (np.uint16, 3, None),
    "8UC3": (np.uint8, 3, None),
    "16UC3": (np.uint16, 3, None),
    "rgb8": (np.uint8, 3, cv2.COLOR_RGB2BGR),
    "rgb16": (np.uint16, 3, cv2.COLOR_RGB2BGR),
    "bgra8": (np.uint8, 4, cv2.COLOR_BGRA2BGR),
    "bgra16": (np.uint16, 4, cv2.COLOR_BGRA2BGR),
    "8UC4": (np.uint8, 4, cv2.COLOR_BGRA2BGR),
    "16UC4": (np.uint16, 4, cv2.COLOR_BGRA2BGR),
    "rgba8": (np.uint8, 4, cv2.COLOR_RGBA2BGR),
    "rgba16": (np.uint16, 4, cv2.COLOR_RGBA2BGR),
    "bayer_rggb8": (np.uint8, 1, cv2.COLOR_BayerRGGB2BGR),
    "bayer_bggr8": (np.uint8, 1, cv2.COLOR_BayerBGGR2BGR),
    "bayer_gbrg8": (np.uint8, 1, cv2.COLOR_BayerGBRG2BGR),
    "bayer_grbg8": (np.uint8, 1, cv2.COLOR_BayerGRBG2BGR),
    "bayer_rggb16": (np.uint16, 1, cv2.COLOR_BayerRGGB2BGR),
    "bayer_bggr16": (np.uint16, 1, cv2.COLOR_BayerBGGR2BGR),
    "bayer_gbrg16": (np.uint16, 1, cv2.COLOR_BayerGBRG2BGR),
    "bayer_grbg16": (np.uint16, 1, cv2.COLOR_BayerGRBG2BGR),
    "uyvy": (np.uint8, 2, cv2.COLOR_YUV2BGR_UYVY),
    "yuv422": (np.uint8, 2, cv2.COLOR_YUV2BGR_UYVY),
    "yuyv": (np.uint8, 2, cv2.COLOR_YUV2BGR_YUY2),
    "yuv422_yuy2": (np.uint8, 2, cv2.COLOR_YUV2BGR_YUY2),
    "nv12": (np.uint8, 1, cv2.COLOR_YUV2BGR_NV12),
    "nv21": (np.uint8, 1, cv2.COLOR_YUV2BGR_NV21),
}

_PLANAR = {"nv12", "nv21"}
_SUBSAMPLED = {"uyvy", "yuv422", "yuyv", "yuv422_yuy2", "nv12", "nv21"}


def check_encoding(encoding: str, topic: str) -> None:
    """Raise UnsupportedEncoding naming the topic when `encoding` is not a camera image."""
    if encoding not in RAW_ENCODINGS:
        raise UnsupportedEncoding(
            f"{topic}: image encoding {encoding!r} is not a camera image autolabel can store "
            f"(supported: {', '.join(sorted(RAW_ENCODINGS))}); choose another --image-topic"
        )


def decode_raw(
    width: int, height: int, encoding: str, step: int, data: Any, is_bigendian: bool = False
) -> NDArray[Any]:
    """Return the pixels of a raw image as (H, W) grey or (H, W, 3) BGR, 8- or 16-bit.

    Args:
        width: Image width (pixels).
        height: Image height (pixels; nv12/nv21 hold 1.5 times as many rows of data).
        encoding: A key of `RAW_ENCODINGS`.
        step: Bytes per row of `data`, at least width * channels * bytes per channel.
        data: The message's data buffer (bytes, memoryview or uint8 array).
        is_bigendian: Byte order of 16-bit samples.

    Raises:
        UnsupportedEncoding: for an encoding that is not a camera image.
        CorruptFrame: when the sizes do not fit the data, or the pixels cannot be converted.
    """
    check_encoding(encoding, "image")
    dtype, channels, conversion = RAW_ENCODINGS[encoding]
    item = np.dtype(dtype).itemsize
    rows = height * 3 // 2 if encoding in _PLANAR else height
    row_bytes = width * channels * item
    buf = np.frombuffer(data, dtype=np.uint8)
    if width <= 0 or height <= 0:
        raise CorruptFrame(f"image of size {width}x{height}")
    if encoding in _SUBSAMPLED and (width % 2 or (encoding in _PLANAR and height % 2)):
        raise CorruptFrame(f"{encoding} image of odd size {width}x{height}")
    if step < row_bytes or buf.size < step * (rows - 1) + row_bytes:
        raise CorruptFrame(
            f"{encoding} image {width}x{height} needs rows of {row_bytes} bytes; got step "
            f"{step} and {buf.size} bytes of data"
        )
    padded = np.lib.stride_tricks.as_strided(buf, shape=(rows, row_bytes), strides=(step, 1))
    pixels = np.ascontiguousarray(padded).view(
        np.dtype(dtype).newbyteorder(">" if is_bigendian else "<")
    )
    pixels = pixels.astype(dtype, copy=False)
    shape = (rows, width) if channels == 1 else (rows, width, channels)
    pixels = pixels.reshape(shape)
    if conversion is None:
        return pixels
    try:
        return cv2.cvtColor(pixels, conversion)
    except cv2.error as err:
        raise CorruptFrame(f"cannot convert {encoding} pixels: {err}") from err


def raw_stored_as(encoding: str) -> str:
    """Return `Frame.stored_as` of a raw encoding: 'png:mono8', 'png:bgr16', ..."""
    dtype, channels, conversion = RAW_ENCODINGS[encoding]
    depth = 16 if dtype is np.uint16 else 8
    grey = channels == 1 and conversion is None
    return f"png:{'mono' if grey else 'bgr'}{depth}"


def raw_frame(
    width: int, height: int, encoding: str, step: int, data: Any, is_bigendian: bool = False
) -> Frame:
    """Decode a raw image message into a PNG `Frame` (see `decode_raw`)."""
    pixels = decode_raw(width, height, encoding, step, data, is_bigendian)
    return Frame(encode_png(pixels), ".png", width, height, encoding, raw_stored_as(encoding))


_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Return (width, height) from a JPEG's frame header, or None when it is not there."""
    pos, n = 2, len(data)
    while pos + 4 <= n:
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in {0xD8, 0x01} or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        (length,) = struct.unpack_from(">H", data, pos + 2)
        if marker in _SOF:
            if pos + 9 > n:
                return None
            height, width = struct.unpack_from(">HH", data, pos + 5)
            return width, height
        if marker == 0xDA:  # start of scan before any frame header
            return None
        pos += 2 + length
    return None


def jpeg_structure_warnings(data: bytes) -> tuple[str, ...]:
    """Return what libjpeg warns about a JPEG's markers, worded as it does, without decoding.

    Found: bytes where a marker should be ("N extraneous bytes before marker 0xXX", as
    libjpeg's marker reader counts them) and restart markers out of sequence ("found marker
    0xXX instead of RSTn"); the entropy-coded data is searched for its end with numpy, not
    decoded. Not found: what only decoding shows (the data ending before the last block,
    "premature end of data segment", or left over after it, "extraneous bytes before marker
    0xd9"); `jpeg_warnings` decodes for those.
    """
    out: list[str] = []
    arr = np.frombuffer(data, dtype=np.uint8)
    pos, n = 2, len(data)
    while pos + 1 < n:
        discarded = 0
        while pos + 1 < n:  # libjpeg's next_marker(): skip to 0xFF, fill bytes, FF00 pairs
            if data[pos] != 0xFF:
                nxt = data.find(b"\xff", pos)
                discarded += (n if nxt < 0 else nxt) - pos
                pos = n if nxt < 0 else nxt
                continue
            while pos + 1 < n and data[pos + 1] == 0xFF:
                pos += 1
            if pos + 1 < n and data[pos + 1] == 0x00:
                discarded, pos = discarded + 2, pos + 2
                continue
            break
        if pos + 1 >= n:
            break
        marker = data[pos + 1]
        if discarded:
            out.append(
                f"Corrupt JPEG data: {discarded} extraneous bytes before marker 0x{marker:02x}"
            )
        if marker == 0xD9:
            break
        if marker in {0xD8, 0x01} or 0xD0 <= marker <= 0xD7 or pos + 4 > n:
            pos += 2
            continue
        (length,) = struct.unpack_from(">H", data, pos + 2)
        pos += 2 + length
        if marker == 0xDA:
            pos = _scan_end(arr, pos, out)
    return tuple(out)


def _scan_end(arr: NDArray[np.uint8], pos: int, out: list[str]) -> int:
    """Return where a scan's entropy-coded data ends; note restart markers out of order."""
    seg = arr[pos:]
    ff = np.flatnonzero(seg[:-1] == 0xFF)
    after = seg[ff + 1]
    marker = (after != 0x00) & (after != 0xFF)
    rst = marker & (after >= 0xD0) & (after <= 0xD7)
    ends = np.flatnonzero(marker & ~rst)
    end = int(ff[ends[0]]) if ends.size else seg.size
    found = after[rst & (ff < end)].astype(np.int64) - 0xD0
    expected = np.arange(found.size) % 8
    wrong = np.flatnonzero(found != expected)
    if wrong.size:
        i = int(wrong[0])
        out.append(
            f"Corrupt JPEG data: found marker 0x{int(found[i]) + 0xD0:02x} instead of "
            f"RST{int(expected[i])}"
        )
    return pos + end


_CAPTURE = threading.Lock()


def jpeg_warnings(data: bytes) -> tuple[bool, tuple[str, ...]]:
    """Decode a JPEG with OpenCV's libjpeg; return (decodable, the warnings it printed).

    libjpeg writes its warnings straight to file descriptor 2; they are captured around the
    decode (never reaching the terminal) and returned one per line. libjpeg prints only the
    first warning of an image, so one line means "at least one". The decode runs at 1/8
    scale in grey: every marker and entropy-coded byte is still read, where the warnings
    arise, at a fraction of the full decode's time. Output other threads write to fd 2
    meanwhile is captured too and returned with them (the lock only orders our own decodes).
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    with _CAPTURE, tempfile.TemporaryFile() as sink:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError):  # no fd 2 (a daemon): decode without capturing
            return _imdecode(buf) is not None, ()
        try:
            os.dup2(sink.fileno(), 2)
            image = _imdecode(buf)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        sink.seek(0)
        text = sink.read().decode("utf-8", "replace")
    lines = tuple(line.strip() for line in text.splitlines() if line.strip())
    return image is not None, lines


def _imdecode(buf: NDArray[np.uint8]) -> NDArray[Any] | None:
    try:
        image: NDArray[Any] | None = cv2.imdecode(buf, cv2.IMREAD_REDUCED_GRAYSCALE_8)
    except cv2.error:
        return None
    return image


def compressed_frame(fmt: str, data: bytes) -> Frame:
    """Return a `Frame` holding the recorded bytes unchanged, with their size read.

    JPEG and PNG sizes come from their headers (a JPEG must also end with its end-of-image
    marker, a PNG with its IEND chunk, which a cut-off message lacks); what libjpeg would warn
    about a JPEG's markers is in `Frame.warnings` (see `jpeg_structure_warnings`; the JPEG is
    not decoded). Any other format OpenCV reads (BMP, TIFF, WebP, ...) is decoded and stored
    losslessly as PNG.

    Raises:
        CorruptFrame: when the bytes are not a complete image.
    """
    if data[:3] == b"\xff\xd8\xff":
        size = _jpeg_size(data)
        if size is None or b"\xff\xd9" not in data[-16:]:
            raise CorruptFrame(f"truncated or corrupt JPEG ({len(data)} bytes)")
        warnings = jpeg_structure_warnings(data)
        return Frame(data, ".jpg", size[0], size[1], fmt, "jpeg", warnings)
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24 and data[12:16] == b"IHDR":
        width, height = struct.unpack_from(">II", data, 16)
        if not data.endswith(b"IEND\xaeB`\x82"):
            raise CorruptFrame(f"truncated or corrupt PNG ({len(data)} bytes)")
        return Frame(data, ".png", width, height, fmt, "png")
    try:
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:  # OpenCV asserts on an empty buffer instead of returning None
        image = None
    if image is None:
        raise CorruptFrame(f"format {fmt!r}: {len(data)} bytes OpenCV cannot decode")
    if image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    depth = 16 if image.dtype == np.uint16 else 8
    kind = "mono" if image.ndim == 2 else "bgr"
    height, width = image.shape[:2]
    return Frame(encode_png(image), ".png", width, height, fmt, f"png:{kind}{depth}")
