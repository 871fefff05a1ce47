"""OcamCalib `calib_results.txt` (Scaramuzza's toolbox): read and write.

`#` comments, then lines of numbers: `N a0..a(N-1)` (pol), `M p0..p(M-1)` (invpol; the line
may be missing), `xc yc` (row, column, 0-based), `c d e`, `height width`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

from autolabel.atomic import write_bytes
from autolabel.camera.ocam import OcamCamera, fit_invpol
from autolabel.errors import CameraError

_VALID_TAG = "#autolabel valid region: max_incidence"
"""A comment after the OcamCalib data (other readers stop before it) carrying the valid region."""
_VALID_RE = re.compile(r"^#autolabel valid region: max_incidence (\S+) rad", re.MULTILINE)


def numeric_lines(text: str) -> list[tuple[int, list[str]]] | None:
    """Return (line number, tokens) of the data lines if every one is numbers, else None."""
    lines = []
    for n, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tokens = s.split()
        try:
            [float(t) for t in tokens]
        except ValueError:
            return None
        lines.append((n, tokens))
    return lines or None


def parse_ocam_calib(text: str) -> OcamCamera:
    """Return the camera of a calib_results.txt text."""
    lines = numeric_lines(text) or []
    names = ["pol", "invpol", "centre", "affine", "size"]
    if len(lines) == 4:  # no invpol line: we do not need it
        names.remove("invpol")
    elif len(lines) != 5:
        raise CameraError(
            f"expected 5 lines of numbers (pol, invpol, centre xc yc, affine c d e, "
            f"height width), found {len(lines)}"
        )
    blocks = dict(zip(names, lines, strict=True))

    def counted(name: str) -> tuple[float, ...]:
        n, tokens = blocks[name]
        count = float(tokens[0])
        if count != int(count) or count < 0:
            raise CameraError(f"line {n} ({name}): the count {tokens[0]} is not a whole number")
        if len(tokens) - 1 != int(count):
            raise CameraError(
                f"line {n} ({name}): the count says {int(count)} coefficients, "
                f"{len(tokens) - 1} follow"
            )
        return tuple(float(t) for t in tokens[1:])

    def fixed(name: str, k: int, what: str) -> list[float]:
        n, tokens = blocks[name]
        if len(tokens) != k:
            raise CameraError(
                f"line {n} ({name}): expected {k} numbers ({what}), got {len(tokens)}"
            )
        return [float(t) for t in tokens]

    pol = counted("pol")
    if len(pol) < 2:
        raise CameraError(f"line {blocks['pol'][0]} (pol): needs at least 2 coefficients")
    invpol = counted("invpol") if "invpol" in blocks else ()
    xc, yc = fixed("centre", 2, "xc yc")
    c, d, e = fixed("affine", 3, "c d e")
    height, width = fixed("size", 2, "height width")
    if height != int(height) or width != int(width) or height <= 0 or width <= 0:
        raise CameraError(
            f"line {blocks['size'][0]} (size): height and width must be positive whole numbers"
        )
    found = _VALID_RE.search(text)
    max_inc = float(found.group(1)) if found else math.inf
    return OcamCamera(pol, xc, yc, c, d, e, int(width), int(height), invpol or None, max_inc)


def write_ocam_calib(camera: OcamCamera, path: str | Path) -> None:
    """Write `camera` as an OcamCalib calib_results.txt, full precision, atomically.

    Without an `invpol` one is fitted over the valid region (to 0.01 px, like the toolbox),
    so the C and MATLAB world2cam work on the file.
    """
    invpol = camera.invpol or fit_invpol(camera)

    def nums(xs: Sequence[float]) -> str:
        return " ".join(repr(float(x)) for x in xs)

    text = (
        "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). "
        "These are used by cam2world\n\n"
        f"{len(camera.pol)} {nums(camera.pol)}\n\n"
        "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in "
        "MATLAB). These are used by world2cam\n\n"
        f"{len(invpol)} {nums(invpol)}\n\n"
        '#center: "row" and "column", starting from 0 (C convention)\n\n'
        f"{nums([camera.xc, camera.yc])}\n\n"
        '#affine parameters "c", "d", "e"\n\n'
        f"{nums([camera.c, camera.d, camera.e])}\n\n"
        '#image size: "height" and "width"\n\n'
        f"{camera.height} {camera.width}\n\n"
    )
    if camera.max_incidence < camera.incidence_limit:  # narrower than the calibration allows
        text += (
            f"{_VALID_TAG} {camera.max_incidence!r} rad "
            f"({math.degrees(camera.max_incidence):.6g} deg from the optical axis)\n"
        )
    write_bytes(path, text.encode())
