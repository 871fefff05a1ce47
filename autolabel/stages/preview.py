"""Look at a dataset: a contact sheet of frames and views with their labels, or a video.

The contact sheet is a grid of frames, each unaltered but for its mask's class outlines (crop
green, lane magenta) and a line with its row offset, heading error, fix status and time, then
a grid of virtual views, each with an arrow along the row direction its `row_angle_deg` gives
and its class. `frame_sheet` shows one frame large with its views. The video is `video.py`.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa

from autolabel.dataset import FRAMES, VIEWS, Dataset, encode_png, read_png, write_bytes
from autolabel.dataset.freshness import require_current
from autolabel.errors import PreviewError
from autolabel.field.ground import CROP, LANE
from autolabel.label.draw import PALETTE, Image, outline, to_bgr8
from autolabel.sync.checks import describe_checks

_FONT = cv2.FONT_HERSHEY_SIMPLEX
FIX_STATUS = {-1: "no fix", 0: "GNSS fix", 1: "SBAS fix", 2: "RTK fix"}
"""NavSatStatus as people read it (2, GBAS, is what RTK receivers report)."""


def put_text(image: Image, text: str, org: tuple[int, int], scale: float = 0.45) -> None:
    """Draw legible text: white over a dark shadow (an outline would widen the glyphs).

    Text wider than the image from `org` on is drawn smaller, down to half size, to fit.
    """
    x, y = org
    room = image.shape[1] - x - 4
    width = cv2.getTextSize(text, _FONT, scale, 1)[0][0]
    if width > room > 0:
        scale = max(scale / 2, scale * room / width)
    for dx, dy in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
        cv2.putText(image, text, (x + dx, y + dy), _FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, text, org, _FONT, scale, (255, 255, 255), 1, cv2.LINE_AA)


def frame_name(row: dict[str, Any]) -> str:
    """Return a frame's caption: its id, prefixed by its recording unless the id holds it."""
    rec, fid = str(row.get("recording") or ""), str(row.get("frame_id", ""))
    return fid if not rec or fid.startswith(rec) else f"{rec} {fid}"


def _fit(image: Image, width: int) -> Image:
    h, w = image.shape[:2]
    height = max(1, round(h * width / w))
    return np.asarray(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA), np.uint8)


def labelled(ds: Dataset, row: dict[str, Any]) -> Image:
    """Return the row's image, unaltered but for its mask's class outlines (when it has one)."""
    image = to_bgr8(read_png(ds.path(row["image_path"])))
    mask_path = row.get("mask_path")
    if mask_path:
        image = outline(image, read_png(ds.path(mask_path)))
    return image


def _finite(value: Any) -> bool:
    return value is not None and not (isinstance(value, float) and math.isnan(value))


def caption(row: dict[str, Any]) -> str:
    """Return a frame's pose line: offset and heading to its row, fix status, UTC time."""
    parts = []
    off, err = row.get("lateral_offset_m"), row.get("heading_error_deg")
    if _finite(off) and _finite(err):
        parts.append(f"offset {off:+.2f} m  heading {err:+.1f} deg")
    elif not _finite(row.get("x_m")):
        parts.append("no pose")
    status = row.get("fix_status")
    if _finite(status) and _finite(row.get("x_m")):
        parts.append(FIX_STATUS.get(int(status or 0), f"status {status}"))
    if _finite(row.get("stamp_ns")):
        when = datetime.fromtimestamp(int(row["stamp_ns"]) / 1e9, tz=UTC)
        parts.append(when.strftime("%H:%M:%S.%f")[:-3])
    return "  ".join(parts)


def _pick(n_rows: int, n: int) -> list[int]:
    """Return up to `n` indices spread evenly over `n_rows` rows."""
    if n_rows <= n:
        return list(range(n_rows))
    return [round(i) for i in np.linspace(0, n_rows - 1, n)]


def _frame_tile(ds: Dataset, row: dict[str, Any], width: int) -> Image:
    tile = _fit(labelled(ds, row), width)
    put_text(tile, frame_name(row), (6, 18))
    put_text(tile, caption(row), (6, tile.shape[0] - 8), 0.4)
    return tile


def _view_tile(ds: Dataset, row: dict[str, Any], width: int) -> Image:
    tile = _fit(labelled(ds, row), width)
    h, w = tile.shape[:2]
    angle = row.get("row_angle_deg")
    if angle is not None and not math.isnan(angle):
        a = math.radians(angle)
        length = 0.55 * h
        start = (w // 2, h - 6)
        end = (round(w / 2 - length * math.sin(a)), round(h - 6 - length * math.cos(a)))
        cv2.arrowedLine(tile, start, end, (0, 0, 0), 5, cv2.LINE_AA, tipLength=0.2)
        cv2.arrowedLine(tile, start, end, (0, 230, 255), 2, cv2.LINE_AA, tipLength=0.2)
        put_text(tile, f"{row.get('class') or '-'} {angle:+.1f}", (4, 16), 0.42)
    else:
        put_text(tile, "no row angle", (4, 16), 0.42)
    put_text(tile, f"yaw {row.get('yaw_deg', 0.0):+.0f}", (4, h - 8), 0.38)
    return tile


def _grid(tiles: list[Image], columns: int, width: int) -> Image:
    """Return the tiles (equal width) in rows of `columns`, padded to a common row height."""
    rows = []
    for i in range(0, len(tiles), columns):
        chunk = tiles[i : i + columns]
        height = max(t.shape[0] for t in chunk)
        row = np.zeros((height, columns * width, 3), dtype=np.uint8)
        for j, t in enumerate(chunk):
            row[: t.shape[0], j * width : j * width + t.shape[1]] = t
        rows.append(row)
    return np.vstack(rows)


def _banner(title: str, width: int, height: int = 28) -> Image:
    bar = np.full((height, width, 3), 40, dtype=np.uint8)
    put_text(bar, title, (8, height - 9), 0.5)
    x = width - 180
    for label, name in ((CROP, "crop"), (LANE, "lane")):
        cv2.rectangle(bar, (x, 8), (x + 14, height - 8), PALETTE[label], -1)
        put_text(bar, name, (x + 20, height - 9), 0.5)
        x += 85
    return bar


def _rows(table: pa.Table) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = table.to_pylist()
    return rows


def frame_rows(ds: Dataset) -> list[dict[str, Any]]:
    """Return a dataset's frames as dicts, in recording and time order."""
    table = ds.read(FRAMES)
    keys = [k for k in ("recording", "stamp_ns") if k in table.column_names]
    if keys:
        table = table.sort_by([(k, "ascending") for k in keys])
    return _rows(table)


def contact_sheet(
    dataset: str | Path, *, frames: int = 8, views: int = 12, columns: int = 4, width: int = 1280
) -> Image:
    """Return a contact sheet (BGR) of a dataset: frames with overlays, then views with arrows.

    Args:
        dataset: the dataset folder.
        frames: frames to show, spread evenly over the drive (those with masks when any).
        views: virtual views to show, spread evenly (none when the views stage has not run).
        columns: frames per row; views use twice as many columns.
        width: sheet width in pixels.
    """
    ds = Dataset(dataset)
    ds.manifest()
    require_current(ds, ("project", "views"), PreviewError, "the contact sheet")
    rows = frame_rows(ds)
    masked = [r for r in rows if r.get("mask_path")]
    chosen = [(masked or rows)[i] for i in _pick(len(masked or rows), frames)]
    if not chosen:
        raise PreviewError(f"{ds.root}: the dataset holds no frames to show")
    tile_w = width // columns
    parts = [
        _banner(f"{ds.root.name}: {len(rows)} frames, {len(masked)} with masks", width),
        *_checks_banners(ds, width),
        _grid([_frame_tile(ds, r, tile_w) for r in chosen], columns, tile_w),
    ]
    if ds.path(VIEWS).is_file() and views > 0:
        vrows = _rows(ds.read(VIEWS))
        picked = [vrows[i] for i in _pick(len(vrows), views)]
        if picked:
            view_w = width // (2 * columns)
            parts.append(_banner(f"{len(vrows)} views: row angle (arrow) and class", width))
            parts.append(_grid([_view_tile(ds, r, view_w) for r in picked], 2 * columns, view_w))
    return np.vstack([_pad(p, width) for p in parts])


def _checks_banners(ds: Dataset, width: int, most: int = 4) -> list[Image]:
    """Return a line per recording with the figures of its pose checks.

    Heading against the course over ground, tilt, clocks (`sync.checks.describe_checks`):
    a wrong mount or clock shows beside the labels it spoils.
    """
    recordings = [r for r in ds.manifest().get("recordings") or [] if isinstance(r, dict)]
    lines = []
    for r in recordings:
        text = describe_checks(r.get("checks") or {})
        if text:
            lines.append(f"{r.get('name', '?')}: {text}")
    if len(lines) > most:
        lines = [*lines[: most - 1], f"... and {len(lines) - most + 1} more recordings"]
    out = []
    for line in lines:
        bar = np.full((22, width, 3), 28, dtype=np.uint8)
        put_text(bar, line, (8, 15), 0.42)
        out.append(bar)
    return out


def _pad(image: Image, width: int) -> Image:
    if image.shape[1] == width:
        return image
    out = np.zeros((image.shape[0], width, 3), dtype=np.uint8)
    out[:, : image.shape[1]] = image
    return out


def write_contact_sheet(
    dataset: str | Path, out: str | Path, *, bits: int = 8, **options: Any
) -> Path:
    """Write `contact_sheet(dataset, **options)` as a PNG atomically and return its path.

    `bits` < 8 keeps that many bits of each colour channel (rounded to the middle of its
    step), which makes the PNG of noisy field images several times smaller, e.g. for a web
    page.
    """
    _check_png(out)
    if not 1 <= bits <= 8:
        raise PreviewError(f"bits per channel must be in 1..8, got {bits}")
    sheet = contact_sheet(dataset, **options)
    if bits < 8:
        drop = 8 - bits
        sheet = (((sheet >> drop) << drop) | (1 << (drop - 1))).astype(np.uint8)
    write_bytes(out, encode_png(sheet))
    return Path(out)


def frame_sheet(dataset: str | Path, frame_id: str, *, width: int = 1280) -> Image:
    """Return one frame large with its mask outlines and pose line, then its views below.

    For checking a single case: `frame_id` as in frames.parquet (`<recording>-<index>`).

    Raises:
        PreviewError: naming the frame when the dataset has no frame of that id.
    """
    ds = Dataset(dataset)
    ds.manifest()
    require_current(ds, ("project", "views"), PreviewError, "the frame sheet")
    rows = [r for r in frame_rows(ds) if str(r.get("frame_id")) == frame_id]
    if not rows:
        raise PreviewError(
            f"{ds.root}: no frame {frame_id!r} in {FRAMES}; frame ids look like "
            f"'<recording>-<index>' (see its frame_id column)"
        )
    row = rows[0]
    big = _fit(labelled(ds, row), width)
    put_text(big, frame_name(row), (10, 26), 0.7)
    put_text(big, caption(row), (10, big.shape[0] - 12), 0.6)
    parts = [_banner(f"{ds.root.name}: frame {frame_id}", width), big]
    if ds.path(VIEWS).is_file():
        views = [v for v in _rows(ds.read(VIEWS)) if str(v.get("frame_id")) == frame_id]
        if views:
            columns = min(4, len(views))
            view_w = width // columns
            parts.append(_banner(f"{len(views)} views of this frame", width))
            parts.append(_grid([_view_tile(ds, v, view_w) for v in views], columns, view_w))
    return np.vstack([_pad(p, width) for p in parts])


def write_frame_sheet(dataset: str | Path, frame_id: str, out: str | Path, **options: Any) -> Path:
    """Write `frame_sheet` as a PNG atomically and return its path."""
    _check_png(out)
    write_bytes(out, encode_png(frame_sheet(dataset, frame_id, **options)))
    return Path(out)


def _check_png(out: str | Path) -> None:
    """Refuse an output whose name promises another format than the PNG written."""
    if Path(out).suffix.lower() != ".png":
        raise PreviewError(f"{out}: a preview is a PNG; give a file name ending in .png")
