"""`autolabel project IMAGE --boundary image` on the real strawberry frame (skips without it)."""

import json

import cv2
import numpy as np
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.field.ground import CROP, LANE


def fw_iou(mask, hand):
    ok = hand != 255
    ious, counts = [], []
    for k in (CROP, LANE):
        a, b = (mask == k) & ok, (hand == k) & ok
        ious.append((a & b).sum() / (a | b).sum())
        counts.append(b.sum())
    return float(np.dot(ious, counts) / np.sum(counts)), ious[0]


def test_one_image_image_mode_follows_the_hand_traced_rows(shared_data, tmp_path):
    folder = shared_data / "sintef"
    hand = cv2.imread(str(folder / "straight_hand.png"), cv2.IMREAD_GRAYSCALE)
    args = [
        "project", str(folder / "straight.png"), "--camera", str(folder / "realsense_model.xml"),
        "--camera-xyz", "0", "0.033", "0.9", "--camera-rpy", "0", "22.15", "0",
    ]  # fmt: skip
    runner = CliRunner()
    strips = runner.invoke(main, [*args, "-o", str(tmp_path / "strips.png")])
    image = runner.invoke(main, [*args, "-o", str(tmp_path / "image.png"), "--boundary", "image"])
    assert strips.exit_code == 0, strips.output
    assert image.exit_code == 0, image.output
    assert "boundary: redrawn by the image" in image.output
    a = cv2.imread(str(tmp_path / "strips.png"), cv2.IMREAD_GRAYSCALE)
    b = cv2.imread(str(tmp_path / "image.png"), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(a == 0, b == 0)  # background as projected
    (fw_a, crop_a), (fw_b, crop_b) = fw_iou(a, hand), fw_iou(b, hand)
    assert fw_b > fw_a + 0.03
    assert crop_b > crop_a + 0.03
    record = json.loads((tmp_path / "image.json").read_text())["boundary"]
    assert record["boundary_fallback"] is False
    assert record["boundary_separation"] > 0.15
    assert len(record["crop_width_fit_m"]) == 3
    ignore = runner.invoke(
        main,
        [*args, "-o", str(tmp_path / "u.png"), "--boundary", "image",
         "--boundary-uncertain", "ignore", "--far-field", "ignore"],
    )  # fmt: skip
    assert ignore.exit_code == 0, ignore.output
    u = cv2.imread(str(tmp_path / "u.png"), cv2.IMREAD_GRAYSCALE)
    assert np.any(u == 255)
    bad = runner.invoke(main, [*args, "-o", str(tmp_path / "x.png"), "--boundary-band", "0.1"])
    assert bad.exit_code == 1
    assert "--boundary-band needs --boundary image" in bad.output
