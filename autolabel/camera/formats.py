"""Calibration files: read any supported format by its content, write two of them.

Formats:

- OcamCalib `calib_results.txt` (Scaramuzza's toolbox): `#` comments, then lines of numbers:
  `N a0..a(N-1)` (pol), `M p0..p(M-1)` (invpol; the line may be missing), `xc yc` (row,
  column, 0-based), `c d e`, `height width`.
- The XML of the original autolabel research code: OpenCV FileStorage, root `cam_model`,
  `className` `RectilinearCameraModel` or `OcamCalibCameraModel`.
- ROS `camera_info` YAML, as `camera_calibration_parsers` writes it (`image_width`,
  `camera_matrix`, `distortion_model`, `distortion_coefficients`, ...), or a dumped
  `sensor_msgs/CameraInfo` message (`width`, `height`, `distortion_model`, `D`, `K`).

Every format gives its centre in pixel-centre coordinates (integers at pixel centres,
0-based), the convention autolabel uses, so no half-pixel shift is applied; see
docs/cameras.md.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml  # type: ignore[import-untyped, unused-ignore]

from autolabel.atomic import write_bytes
from autolabel.camera.base import ring_rays
from autolabel.camera.ocam import OcamCamera, fit_invpol
from autolabel.camera.pinhole import FULL_COEFFS, PinholeCamera
from autolabel.errors import CameraError

Camera = OcamCamera | PinholeCamera
DISTORTION_ALIASES = {"": "none", "fisheye": "equidistant"}
"""Names some drivers publish, mapped onto the ROS names."""


def load_camera(path: str | Path) -> Camera:
    """Read a calibration file of any supported format, recognised by its content.

    Raises:
        CameraError: naming the file, when it is missing, of no known format, or malformed.
    """
    p = Path(path)
    if not p.is_file():
        raise CameraError(f"{p}: calibration file not found")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise CameraError(f"{p}: cannot read the calibration as text: {err}") from err
    head = text.lstrip()
    try:
        if head.startswith(("<?xml", "<opencv_storage", "%YAML")):
            return _parse_autolabel_storage(text)
        if _numeric_lines(text):
            return _parse_ocam_calib(text)
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise CameraError(f"not valid YAML: {err}".replace("\n", " ")) from err
        if isinstance(data, dict) and ("camera_matrix" in data or "distortion_model" in data):
            return _parse_camera_info(data)
    except CameraError as err:
        raise CameraError(f"{p}: {err}") from err
    raise CameraError(
        f"{p}: unknown calibration format (expected an OcamCalib calib_results.txt, an "
        "autolabel cam_model XML or a ROS camera_info YAML)"
    )


# --- OcamCalib calib_results.txt --------------------------------------------------------


_VALID_TAG = "#autolabel valid region: max_incidence"
"""A comment after the OcamCalib data (other readers stop before it) carrying the valid region."""
_VALID_RE = re.compile(r"^#autolabel valid region: max_incidence (\S+) rad", re.MULTILINE)


def _numeric_lines(text: str) -> list[tuple[int, list[str]]] | None:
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


def _parse_ocam_calib(text: str) -> OcamCamera:
    lines = _numeric_lines(text) or []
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


# --- the original autolabel XML (OpenCV FileStorage) --------------------------------------


def _parse_autolabel_storage(text: str) -> Camera:
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as err:
        msg = str(err.__cause__ or err).strip().splitlines()[-1]
        raise CameraError(f"not a readable OpenCV storage file: {msg}") from err
    node = fs.getNode("cam_model")
    if node.empty():
        raise CameraError("no <cam_model> node (expected the autolabel camera XML)")
    if not node.isMap():
        raise CameraError("<cam_model> holds no parameters (expected className, width, ...)")

    def num(key: str, default: float | None = None) -> float:
        n = node.getNode(key)
        if n.empty():
            if default is not None:
                return default
            raise CameraError(f"cam_model: missing <{key}>")
        if not (n.isReal() or n.isInt()):
            raise CameraError(f"cam_model: <{key}> must be a number")
        return float(n.real())

    def size(key: str) -> int:
        v = num(key)
        if v != int(v) or v <= 0:
            raise CameraError(f"cam_model: <{key}> must be a positive whole number, got {v}")
        return int(v)

    cls = node.getNode("className").string() if not node.getNode("className").empty() else ""
    width, height = size("width"), size("height")
    # imageCircleFOV is the full angle of the image circle; <= 0 means unlimited (as there).
    circle = num("imageCircleFOV", 0.0)
    max_inc = circle / 2 if circle > 0 else math.inf
    if cls == "RectilinearCameraModel":
        vfov = num("verticalFOV")
        if not 0 < vfov < math.pi:
            raise CameraError(f"cam_model: <verticalFOV> must be in (0, pi) rad, got {vfov}")
        f = (height / 2) / math.tan(vfov / 2)
        cx, cy = num("centreX"), num("centreY")
        return PinholeCamera(f, f, cx, cy, width, height, max_incidence=max_inc)
    if cls == "OcamCalibCameraModel":
        pol = [num(f"ss{i}") for i in range(5)]
        while not node.getNode(f"ss{len(pol)}").empty():
            pol.append(num(f"ss{len(pol)}"))
        return OcamCamera(
            tuple(pol), num("xc"), num("yc"), num("c"), num("d"), num("e"), width, height,
            max_incidence=max_inc,
        )  # fmt: skip
    raise CameraError(
        f"cam_model: unknown <className> {cls!r} "
        "(expected RectilinearCameraModel or OcamCalibCameraModel)"
    )


# --- ROS camera_info ---------------------------------------------------------------------


def camera_from_camera_info(
    width: int,
    height: int,
    distortion_model: str,
    D: Sequence[float],
    K: Sequence[float],
    *,
    source: str = "CameraInfo",
) -> PinholeCamera:
    """Build the camera of a sensor_msgs/CameraInfo (or its YAML); `source` names it in errors.

    An empty `D` means no distortion; trailing zeros beyond the model's count are ignored.

    Raises:
        CameraError: for no image size, an uncalibrated (all-zero) K, skew, or wrong counts.
    """
    k = [float(x) for x in np.asarray(K, dtype=np.float64).ravel()]
    d = [float(x) for x in np.asarray(D, dtype=np.float64).ravel()]
    if len(k) != 9:
        raise CameraError(f"{source}: K must have 9 numbers (3x3), got {len(k)}")
    if int(width) <= 0 or int(height) <= 0:
        raise CameraError(f"{source}: image size is {width}x{height}; it must be positive")
    if not any(k):
        raise CameraError(f"{source}: K is all zeros: the camera is not calibrated")
    if k[0] == 0 or k[4] == 0:
        raise CameraError(f"{source}: zero focal length (K[0] = {k[0]}, K[4] = {k[4]})")
    if k[1] != 0:
        raise CameraError(f"{source}: skew K[1] = {k[1]} is not supported")
    if k[3] != 0 or k[6] != 0 or k[7] != 0 or k[8] != 1:
        raise CameraError(f"{source}: K must be [fx 0 cx; 0 fy cy; 0 0 1], got {k}")
    model = DISTORTION_ALIASES.get(distortion_model, distortion_model)
    if not d:
        model = "none"
    n = FULL_COEFFS.get(model)
    if n is not None and len(d) > n and not any(d[n:]):
        d = d[:n]
    try:
        return PinholeCamera(k[0], k[4], k[2], k[5], int(width), int(height), model, tuple(d))
    except CameraError as err:
        raise CameraError(f"{source}: {err}") from err


def _matrix(data: dict[str, Any], key: str, rows: int, cols: int | None) -> list[float]:
    """Return the numbers of a camera_calibration_parsers matrix {rows, cols, data}."""
    m = data.get(key)
    if m is None:
        raise CameraError(f"missing key {key!r}")
    if not isinstance(m, dict) or not isinstance(m.get("data"), list):
        raise CameraError(f"{key}: expected a table with rows, cols and data")
    values = m["data"]
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in values):
        raise CameraError(f"{key}: data must be numbers")
    r, c = m.get("rows"), m.get("cols")
    if any(x is not None and (isinstance(x, bool) or not isinstance(x, int)) for x in (r, c)):
        raise CameraError(f"{key}: rows and cols must be whole numbers, got {r!r} and {c!r}")
    if r is not None and c is not None and r * c != len(values):
        raise CameraError(f"{key}: size mismatch: rows {r} x cols {c} but {len(values)} numbers")
    if cols is not None and len(values) != rows * cols:
        raise CameraError(
            f"{key}: expected {rows}x{cols} = {rows * cols} numbers, got {len(values)}"
        )
    return [float(x) for x in values]


def _parse_camera_info(data: dict[str, Any]) -> PinholeCamera:
    k: Any
    d: Any
    if "camera_matrix" in data:  # camera_calibration_parsers layout
        width, height = data.get("image_width"), data.get("image_height")
        k = _matrix(data, "camera_matrix", 3, 3)
        d = _matrix(data, "distortion_coefficients", 1, None) if (
            "distortion_coefficients" in data
        ) else []  # fmt: skip
        wkey, hkey = "image_width", "image_height"
    else:  # a dumped sensor_msgs/CameraInfo (ROS 1 upper-case, ROS 2 lower-case fields)
        width, height = data.get("width"), data.get("height")
        k = data.get("K", data.get("k"))
        d = data.get("D", data.get("d")) or []
        wkey, hkey = "width", "height"
        if k is None:
            raise CameraError("missing key 'K'")
    for key, v in ((wkey, width), (hkey, height)):
        if isinstance(v, bool) or not isinstance(v, int):
            raise CameraError(f"{key}: expected the image size in pixels, got {v!r}")
    assert isinstance(width, int)
    assert isinstance(height, int)
    model = data.get("distortion_model", "plumb_bob")  # older files have none: plumb_bob
    model = "" if model is None else model
    if not isinstance(model, str):
        raise CameraError(f"distortion_model: expected a name, got {model!r}")
    try:
        return camera_from_camera_info(width, height, model, d, k, source="camera_info")
    except (TypeError, ValueError) as err:
        raise CameraError(f"camera_info: malformed numbers: {err}") from err


def write_camera_info_yaml(
    path: str | Path,
    width: int,
    height: int,
    distortion_model: str,
    D: Sequence[float],
    K: Sequence[float],
    R: Sequence[float] | None = None,
    P: Sequence[float] | None = None,
    name: str = "camera",
) -> None:
    """Write a camera_info YAML as `camera_calibration_parsers` does, atomically.

    The values are checked first (as `camera_from_camera_info` does), so `load_camera` reads
    the file back. R defaults to identity, P to [K | 0].
    """
    camera_from_camera_info(width, height, distortion_model, D, K)
    k = np.asarray(K, dtype=np.float64).ravel()
    r = np.eye(3).ravel() if R is None else np.asarray(R, dtype=np.float64).ravel()
    p = np.hstack([k.reshape(3, 3), np.zeros((3, 1))]).ravel() if P is None else (
        np.asarray(P, dtype=np.float64).ravel()
    )  # fmt: skip
    if r.size != 9 or p.size != 12:
        raise CameraError(f"camera_info: R needs 9 numbers and P 12, got {r.size} and {p.size}")
    d = np.asarray(D, dtype=np.float64).ravel()

    def mat(key: str, rows: int, cols: int, values: Any) -> str:
        data = ", ".join(repr(float(x)) for x in values)
        return f"{key}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"

    text = (
        f"image_width: {int(width)}\nimage_height: {int(height)}\n"
        f"camera_name: {_scalar(name)}\n"
        + mat("camera_matrix", 3, 3, k)
        + f"distortion_model: {_scalar(distortion_model)}\n"
        + mat("distortion_coefficients", 1, d.size, d)
        + mat("rectification_matrix", 3, 3, r)
        + mat("projection_matrix", 3, 4, p)
    )
    write_bytes(path, text.encode())


def _scalar(text: str) -> str:
    """Return `text` as one YAML scalar, quoted where YAML needs it."""
    return str(yaml.safe_dump(str(text), default_flow_style=True, width=10**6)).splitlines()[0]


# --- a summary for people -----------------------------------------------------------------


def describe(camera: Camera) -> dict[str, Any]:
    """Return the model's type, size, centre and fields of view (degrees), JSON-ready.

    `fov_horizontal_deg` / `fov_vertical_deg` span the valid pixels along the image row and
    column through the optical axis; `fov_circle_deg` is twice the largest incidence imaged
    anywhere in the valid region; `max_incidence_deg` is the valid region's limit.
    """
    w, h = camera.width, camera.height
    centre = camera.ray_to_pixel(np.array([[0.0, 0.0, 1.0]]))[0]
    u0, v0 = (float(x) for x in centre)
    info: dict[str, Any] = {}
    if isinstance(camera, OcamCamera):
        info["type"] = "OcamCalib fisheye"
        info["pol"] = list(camera.pol)
        info["invpol_terms"] = len(camera.invpol or ())
        info["affine_cde"] = [camera.c, camera.d, camera.e]
    else:
        info["type"] = f"pinhole ({camera.model})"
        info["focal_px"] = [camera.fx, camera.fy]
        info["distortion"] = list(camera.coeffs)
    info["width"], info["height"] = w, h
    info["centre_uv"] = [u0, v0]
    info["fov_horizontal_deg"] = _span_deg(camera, np.linspace(-0.5, w - 0.5, 8 * w + 1), centre, 0)
    info["fov_vertical_deg"] = _span_deg(camera, np.linspace(-0.5, h - 0.5, 8 * h + 1), centre, 1)
    info["fov_circle_deg"] = 2 * _largest_incidence_deg(camera)
    info["max_incidence_deg"] = math.degrees(camera.max_incidence)
    return info


def _incidence_deg(rays: Any) -> Any:
    return np.degrees(np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2]))


def _span_deg(camera: Camera, t: Any, centre: Any, axis: int) -> float:
    """Return the angle spanned by valid pixels along the line through the optical axis.

    `t` are positions along image axis `axis` (0: u, 1: v); `centre` is the optical axis' pixel.
    """
    if not np.isfinite(centre).all():
        return float("nan")
    uv = np.empty((len(t), 2))
    uv[:, axis], uv[:, 1 - axis] = t, centre[1 - axis]
    inc = _incidence_deg(camera.pixel_to_ray(uv))
    before = inc[(t <= centre[axis]) & np.isfinite(inc)]
    after = inc[(t >= centre[axis]) & np.isfinite(inc)]
    return float((before.max() if before.size else 0.0) + (after.max() if after.size else 0.0))


def _largest_incidence_deg(camera: Camera) -> float:
    """Return the largest incidence over the valid region: on its boundary, by monotonicity."""
    w, h = camera.width, camera.height
    tu, tv = np.linspace(-0.5, w - 0.5, 4 * w + 1), np.linspace(-0.5, h - 0.5, 4 * h + 1)
    border = np.concatenate(
        [
            np.stack([tu, np.full_like(tu, -0.5)], 1),
            np.stack([tu, np.full_like(tu, h - 0.5)], 1),
            np.stack([np.full_like(tv, -0.5), tv], 1),
            np.stack([np.full_like(tv, w - 0.5), tv], 1),
        ]
    )
    inc = _incidence_deg(camera.pixel_to_ray(border))
    best = float(np.nanmax(inc)) if np.isfinite(inc).any() else 0.0
    a = min(camera.max_incidence, math.pi - 1e-9)
    ring = ring_rays(np.array([a]), 3600)[0]
    if np.isfinite(camera.ray_to_pixel(ring)[:, 0]).any():
        best = max(best, math.degrees(camera.max_incidence))
    return best
