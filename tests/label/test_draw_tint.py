"""`tint` by lookup tables: byte for byte the per-pixel float32 blend it replaced."""

import numpy as np
import pytest

from autolabel.label.draw import PALETTE, tint


def blend(image, mask, alpha):
    lut = np.zeros((256, 3), dtype=np.float32)
    for label, colour in PALETTE.items():
        lut[label] = colour
    mixed = image.astype(np.float32) * (1 - alpha) + lut[mask] * alpha
    return np.where((mask > 0)[..., None], mixed, image).astype(np.uint8)


@pytest.mark.parametrize("alpha", [0.45, 0.5, 0.9])
def test_tint_is_the_float32_blend(alpha):
    rng = np.random.default_rng(4)
    image = rng.integers(0, 256, (61, 83, 3), dtype=np.uint8)
    mask = rng.integers(0, 3, (61, 83)).astype(np.uint8)
    mask[:2, :5] = 7  # an id without a colour blends with black
    np.testing.assert_array_equal(tint(image, mask, alpha), blend(image, mask, alpha))
    view, part = image[::2, 1::3], mask[::2, 1::3]  # strided views too
    np.testing.assert_array_equal(tint(view, part, alpha), blend(view, part, alpha))
