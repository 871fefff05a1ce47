"""How far the curved map's canopy edges lie from a 4,000-step ray march, per image size.

The measure of `tests/label/test_label_accuracy.py` (whose helpers it runs) at the sizes
docs/project.md reports: pixels that differ from the march, and of those the ones no point
within 0.5 px of the pixel's centre gives the mask's label (farther than 0.5 px from the
true edge). 1920x1200 takes a few minutes (the march labels 2.3 M rays 400 times).

    python benchmarks/canopy_edges.py [WxH ...]   # default 320x240 640x480 1920x1200
"""

import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"
sys.path[:0] = [str(TESTS), str(TESTS / "label")]

from test_label_accuracy import MOUNT, canopy_misses, on_the_arc  # noqa: E402

from autolabel.camera.ocam import OcamCamera  # noqa: E402


def main():
    sizes = sys.argv[1:] or ["320x240", "640x480", "1920x1200"]
    _, ground = on_the_arc()
    for size in sizes:
        w, h = (int(v) for v in size.split("x"))
        camera = OcamCamera.fit_equidistant(w, h, 190.0)
        t = time.perf_counter()
        wrong, far = canopy_misses(camera, ground.T_ground_base @ MOUNT, ground.labeller, 0.3)
        print(
            f"{size}: {len(wrong)} pixels differ from the march, {int(far.sum())} of them "
            f"farther than 0.5 px from its edge ({time.perf_counter() - t:.0f} s)"
        )


if __name__ == "__main__":
    main()
