"""The fast PNG writer: files OpenCV and Pillow both decode to the very same pixels."""

import io

import cv2
import numpy as np
import pytest
from PIL import Image

from autolabel.png import BACKENDS, current_level, encode_png, set_level


def decoded(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Return the pixels as OpenCV and as Pillow read them (Pillow's turned to BGR order)."""
    ocv = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    pil = np.asarray(Image.open(io.BytesIO(data)))
    if pil.ndim == 3:
        pil = pil[..., [2, 1, 0, 3][: pil.shape[2]]]
    return ocv, pil


def images():
    rng = np.random.default_rng(0)
    mask = np.zeros((120, 160), np.uint8)
    mask[40:, 30:60] = 1
    mask[60:, 90:] = 2
    yield "mask", mask
    yield "noise grey", rng.integers(0, 256, (37, 53), dtype=np.uint8)
    yield "bgr", rng.integers(0, 256, (31, 47, 3), dtype=np.uint8)
    yield "bgra", rng.integers(0, 256, (9, 11, 4), dtype=np.uint8)
    yield "16-bit grey", rng.integers(0, 65536, (13, 17), dtype=np.uint16)
    yield "16-bit bgr", rng.integers(0, 65536, (5, 7, 3), dtype=np.uint16)
    yield "one pixel", np.array([[7]], np.uint8)
    yield "one row", rng.integers(0, 256, (1, 64, 3), dtype=np.uint8)
    yield "strided view", rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)[::2, 5:45:3]


@pytest.mark.parametrize("backend", sorted(BACKENDS))
@pytest.mark.parametrize("level", [0, 1, 4, 9])
def test_opencv_and_pillow_decode_the_same_pixels(backend, level):
    for name, image in images():
        data = encode_png(image, level, backend)
        ocv, pil = decoded(data)
        assert ocv.dtype == image.dtype, name
        np.testing.assert_array_equal(ocv, image, err_msg=name)
        if name != "16-bit bgr":  # Pillow has no 16-bit RGB mode: it reads 8 bits a channel
            np.testing.assert_array_equal(pil, image, err_msg=name)


def test_a_higher_level_is_not_larger_and_level_0_stores():
    mask = np.zeros((600, 800), np.uint8)
    mask[200:, 100:300] = 1
    mask[300:, 500:] = 2
    sizes = [len(encode_png(mask, level)) for level in (0, 1, 9)]
    assert sizes[0] > mask.size  # stored: every byte, plus the filter bytes
    assert sizes[2] <= sizes[1] < sizes[0] / 50


@pytest.mark.parametrize(
    "image",
    [np.zeros((4, 4), np.float32), np.zeros((4, 4, 2), np.uint8), np.zeros((0, 4), np.uint8)],
)
def test_bad_images_are_refused(image):
    with pytest.raises(ValueError, match="cannot encode an image of shape"):
        encode_png(image)


def test_bad_level_is_refused():
    with pytest.raises(ValueError, match=r"PNG level 10: give 0 \(fastest, largest\) to 9"):
        encode_png(np.zeros((2, 2), np.uint8), 10)


def test_set_level_changes_the_default():
    mask = np.zeros((300, 400), np.uint8)
    mask[100:, 50:150] = 1
    before = current_level()
    try:
        set_level(0)
        assert encode_png(mask) == encode_png(mask, 0)
        set_level(9)
        assert encode_png(mask) == encode_png(mask, 9)
        with pytest.raises(ValueError, match="PNG level -1"):
            set_level(-1)
    finally:
        set_level(before)
