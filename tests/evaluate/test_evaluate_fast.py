"""The fast paths give the reference values: frame scores and boundary F1 against formulas
written out pixel by pixel, the fast PNG decoders against OpenCV, on random masks; the pose
fit of straight rows against the generic labeller path."""

import io
import struct
import zlib
from dataclasses import replace

import cv2
import numpy as np
import pytest
from PIL import Image

from autolabel.camera import OcamCamera
from autolabel.errors import EvaluateError
from autolabel.evaluate import decode
from autolabel.evaluate.formats.png import read_index_mask
from autolabel.evaluate.metrics import TOLERANCES, boundary, boundary_counts, boundary_f1
from autolabel.evaluate.pose import PoseFitter, Search
from autolabel.evaluate.tally import FrameScore
from autolabel.field.ground import Ground, StraightRows, planar_pose
from autolabel.label.project import label_image
from autolabel.png import encode_png
from autolabel.transform import camera_mount

IGNORE = 255


def reference_boundary(mask):
    """Scored pixels with a scored 4-neighbour of another id, by explicit neighbour pairs."""
    h, w = mask.shape
    out = np.zeros((h, w), bool)
    for dy, dx in ((0, 1), (1, 0), (0, -1), (-1, 0)):
        for y in range(h):
            for x in range(w):
                v, u = y + dy, x + dx
                if 0 <= v < h and 0 <= u < w:
                    a, b = int(mask[y, x]), int(mask[v, u])
                    out[y, x] |= a != IGNORE and b != IGNORE and a != b
    return out


def reference_counts(ref, got):
    """Boundary match counts from the squared distance of every boundary pixel pair."""
    got = np.where(ref == IGNORE, IGNORE, got)
    rb, gb = np.argwhere(reference_boundary(ref)), np.argwhere(reference_boundary(got))
    if len(rb) and len(gb):
        d2 = ((gb[:, None, :] - rb[None, :, :]) ** 2).sum(axis=2)  # (got, ref)
        near_got, near_ref = d2.min(axis=1), d2.min(axis=0)
    else:
        near_got = np.full(len(gb), np.inf)
        near_ref = np.full(len(rb), np.inf)
    return np.array(
        [
            [(near_got <= t * t).sum(), len(gb), (near_ref <= t * t).sum(), len(rb)]
            for t in TOLERANCES
        ]
    )


def random_pair(rng, h, w):
    """A blobby reference (ids 0..2, ignored patches) and a noisy, shifted scored mask."""
    coarse = rng.integers(0, 3, (max(1, h // 5), max(1, w // 5))).astype(np.uint8)
    ref = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_NEAREST)
    got = np.roll(ref, tuple(rng.integers(-3, 4, 2)), axis=(0, 1))
    got = np.where(rng.random((h, w)) < 0.05, rng.integers(0, 3, (h, w)), got).astype(np.uint8)
    ref[rng.random((h, w)) < 0.08] = IGNORE
    ref[:, 0] = rng.integers(0, 3, h)  # labels on the image border
    return ref, got


@pytest.mark.parametrize("seed", range(12))
def test_fast_boundary_f1_equals_the_reference(seed):
    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(2, 30, 2))
    ref, got = random_pair(rng, h, w)
    if seed % 3 == 0:
        ref[ref == IGNORE] = 0  # also without ignored pixels (the other branch)
    assert np.array_equal(boundary(ref), reference_boundary(ref))
    want = reference_counts(ref, got)
    counts = boundary_counts(ref, got)
    assert counts.tolist() == want.tolist()
    assert boundary_f1(counts) == boundary_f1(want)
    # The frame score looks at a box around the labels only: the same counts.
    assert FrameScore.of(ref, got, band_px=2.0).edges.tolist() == want.tolist()


@pytest.mark.parametrize("seed", range(6))
def test_frame_score_equals_pixel_formulas_with_the_band(seed):
    rng = np.random.default_rng(100 + seed)
    h, w = 40, 50
    ref, got = random_pair(rng, h, w)
    ref[:8] = 0  # a background margin, outside the labelled box
    got[:8] = 0
    band_px = (0.0, 1.0, 2.5)[seed % 3]
    score = FrameScore.of(ref, got, band_px)
    scored = ref != IGNORE
    rb = np.argwhere(reference_boundary(ref))
    yy, xx = np.mgrid[0:h, 0:w]
    d2 = ((yy[..., None] - rb[:, 0]) ** 2 + (xx[..., None] - rb[:, 1]) ** 2).min(axis=2)
    kept = scored & (d2 > band_px * band_px)
    for i in range(3):
        for j in range(3):
            assert score.cm[i, j] == np.count_nonzero(scored & (ref == i) & (got == j))
            assert score.band[i, j] == np.count_nonzero(kept & (ref == i) & (got == j))


def test_no_labels_and_one_sided_boundaries():
    empty = np.zeros((20, 30), np.uint8)
    assert FrameScore.of(empty, empty).edges.sum() == 0
    one = empty.copy()
    one[5:9, 0:4] = 1  # touches the border
    counts = FrameScore.of(empty, one, 1.0).edges
    assert counts.tolist() == reference_counts(empty, one).tolist()
    assert boundary_f1(counts) == {"2px": 0.0, "5px": 0.0}


def _png(mask, filters):
    """A grey 8-bit PNG whose rows use the given filter types (0 None, 1 Sub, 2 Up)."""
    rows = []
    above = np.zeros(mask.shape[1], np.int16)
    for row, kind in zip(mask.astype(np.int16), filters, strict=True):
        left = np.concatenate([[0], row[:-1]])
        data = {0: row, 1: row - left, 2: row - above}[kind]
        rows.append(bytes([kind]) + (data % 256).astype(np.uint8).tobytes())
        above = row

    def chunk(kind, body):
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    h, w = mask.shape
    head = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    body = zlib.compress(b"".join(rows))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", body) + chunk(b"IEND", b"")


def _encodings(mask, rng):
    yield "autolabel", encode_png(mask)
    yield "mixed filters", _png(mask, rng.integers(0, 3, mask.shape[0]).tolist())
    yield "opencv", cv2.imencode(".png", mask)[1].tobytes()
    buf = io.BytesIO()
    Image.fromarray(mask).save(buf, "PNG", optimize=True)
    yield "pillow", buf.getvalue()
    yield "colour", cv2.imencode(".png", np.dstack([mask] * 3))[1].tobytes()
    yield "16-bit", cv2.imencode(".png", mask.astype(np.uint16) * 200)[1].tobytes()


@pytest.mark.parametrize("backend", ["spng"])
def test_fast_decoders_read_what_opencv_reads(backend):
    if backend not in decode.BACKENDS:
        pytest.skip(f"{backend} is not installed (pip install pyspng)")
    rng = np.random.default_rng(7)
    for h, w in ((1, 1), (3, 17), (40, 33)):
        for mask in (rng.integers(0, 256, (h, w)), rng.integers(0, 3, (h, w))):
            mask = mask.astype(np.uint8)
            for name, data in _encodings(mask, rng):
                want = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
                got = decode.decode_png(data, (backend,))
                assert got.dtype == want.dtype, name
                assert np.array_equal(got, want), name
    # The fast path is taken for what autolabel writes, not left to OpenCV.
    mask = rng.integers(0, 3, (30, 40)).astype(np.uint8)
    assert np.array_equal(decode.BACKENDS[backend](encode_png(mask), 40, 30), mask)
    assert np.array_equal(decode.BACKENDS[backend](_png(mask, [0, 1, 2] * 10), 40, 30), mask)


@pytest.mark.parametrize("backends", [None, ()])
def test_a_damaged_mask_is_a_one_line_error(tmp_path, backends):
    data = bytearray(encode_png(np.ones((30, 40), np.uint8)))
    data[60] ^= 0xFF  # inside the IDAT chunk: its CRC fails
    assert decode.decode_png(bytes(data), backends) is None
    path = tmp_path / "bad.png"
    path.write_bytes(bytes(data[:50]))
    with pytest.raises(EvaluateError, match=r"bad\.png: not a readable PNG"):
        read_index_mask(path)


class _AnyLabeller:
    """Straight rows behind the generic labeller protocol (no in-place fast path)."""

    def __init__(self, rows):
        self.rows = rows

    def label(self, xy):
        return self.rows.label(xy)


def test_pose_fit_of_straight_rows_equals_the_generic_labeller():
    camera = OcamCamera.fit_equidistant(320, 200, 190.0)
    mount = camera_mount([0.3, 0.0, 1.0], np.radians([0.0, 22.5, 0.0]))
    rows = StraightRows(1.25, 0.6125, 1, 5.0)
    fitter = PoseFitter(camera, mount, Search(pixels=(1_000, 2_000, 4_000, 8_000)))
    base = planar_pose(0.0, 0.05, np.radians(2.0))
    mask = label_image(camera, planar_pose(0.0, 0.11, np.radians(3.3)) @ mount, rows)
    mask[::7, ::5] = IGNORE
    fast = fitter.fit(mask, Ground(base, rows))
    assert fast == fitter.fit(mask, Ground(base, _AnyLabeller(rows)))
    assert abs(fast.lateral - 0.06) < 0.01


def noisy(mask, seed):
    """A mask with blobs of wrong ids and scattered ignored pixels, like a network's errors."""
    rng = np.random.default_rng(seed)
    h, w = mask.shape
    field = cv2.resize(rng.standard_normal((h // 8, w // 8)).astype(np.float32), (w, h))
    out = mask.copy()
    wrong = field > np.quantile(field, 0.85)
    out[wrong] = rng.integers(0, 3, size=int(wrong.sum()), dtype=np.uint8)
    out[rng.random((h, w)) < 0.01] = IGNORE
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pruned_pose_search_equals_the_exhaustive_one(seed):
    """Skipping the pixels labelled alike across a level's grid changes no count: same fit."""
    rng = np.random.default_rng(seed)
    camera = OcamCamera.fit_equidistant(320, 200, 190.0)
    mount = camera_mount([0.3, 0.0, 1.0], np.radians([0.0, 22.5, 0.0]))
    rows = StraightRows(1.25, 0.6125, 1, 5.0)
    base = planar_pose(0.0, 0.05, np.radians(2.0))
    shift, turn = rng.uniform(-0.3, 0.3), np.radians(rng.uniform(-6.0, 6.0))
    mask = noisy(
        label_image(camera, planar_pose(0.0, 0.05 + shift, 0.035 + turn) @ mount, rows), seed
    )
    search = Search(pixels=(1_000, 4_000, 16_000, 32_000))
    pruned = PoseFitter(camera, mount, search).fit(mask, Ground(base, rows))
    full = PoseFitter(camera, mount, replace(search, prune=False)).fit(mask, Ground(base, rows))
    assert pruned == full
    assert abs(pruned.lateral - shift) < 0.01
    assert abs(np.degrees(pruned.heading - turn)) < 0.1
