import cv2
import numpy as np
import pyarrow as pa
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import FRAMES, VIEWS, Dataset, write_bytes, write_png
from autolabel.errors import PreviewError
from autolabel.field.ground import CROP, LANE
from autolabel.label.draw import PALETTE, outline, tint, to_bgr8
from autolabel.stages.preview import caption, contact_sheet, frame_sheet, write_contact_sheet
from autolabel.stages.video import write_video
from autolabel.sync.checks import describe_checks

W, H = 160, 120


def _mask():
    mask = np.zeros((H, W), np.uint8)
    mask[H // 2 :, : W // 2] = CROP
    mask[H // 2 :, W // 2 :] = LANE
    return mask


def _dataset(root, n_frames=5, masks=True, view_angles=(30.0, -30.0)):
    ds = Dataset(root)
    ds.update_manifest(tool="autolabel", stages={})
    rows = []
    for i in range(n_frames):
        image = np.full((H, W, 3), 100, np.uint8)
        ok, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 100])
        assert ok
        write_bytes(ds.path(f"frames/drive/{i:06d}.jpg"), jpg.tobytes())
        row = {"frame_id": i, "recording": "drive", "stamp_ns": 10**9 * (n_frames - i)}
        row["image_path"] = f"frames/drive/{i:06d}.jpg"
        if masks:
            write_png(ds.path(f"masks/drive/{i:06d}.png"), _mask())
            row["mask_path"] = f"masks/drive/{i:06d}.png"
        rows.append(row)
    ds.write(FRAMES, pa.Table.from_pylist(rows))
    if view_angles:
        vrows = []
        for j, angle in enumerate(view_angles):
            write_png(ds.path(f"views/images/{j}.png"), np.full((64, 80, 3), 90, np.uint8))
            write_png(ds.path(f"views/masks/{j}.png"), np.zeros((64, 80), np.uint8))
            vrows.append(
                {
                    "view_id": j,
                    "frame_id": 0,
                    "image_path": f"views/images/{j}.png",
                    "mask_path": f"views/masks/{j}.png",
                    "yaw_deg": 0.0,
                    "row_angle_deg": angle,
                    "class": "left" if angle > 0 else "right",
                }
            )
        ds.write(VIEWS, pa.Table.from_pylist(vrows))
    return ds


def test_tint_tints_only_labelled_pixels():
    image = np.full((H, W, 3), 100, np.uint8)
    out = tint(image, _mask(), alpha=0.5)
    np.testing.assert_array_equal(out[: H // 2], image[: H // 2])
    np.testing.assert_allclose(out[-1, 0], 0.5 * 100 + 0.5 * np.array(PALETTE[CROP]), atol=1)
    np.testing.assert_allclose(out[-1, -1], 0.5 * 100 + 0.5 * np.array(PALETTE[LANE]), atol=1)
    with pytest.raises(PreviewError, match="does not fit image"):
        tint(image, np.zeros((H, W + 1), np.uint8))


def test_outline_draws_only_the_class_edges_over_the_unaltered_image():
    image = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    mask = np.zeros((H, W), np.uint8)
    mask[40:80, 30:70] = CROP
    mask[40:80, 70:110] = LANE
    out = outline(image, mask, thickness=2)
    changed = (out != image).any(axis=2)
    inside = np.zeros((H, W), bool)
    inside[42:78, 32:68] = inside[42:78, 72:108] = True
    assert not changed[inside].any()  # region interiors keep the image itself
    assert not changed[mask == 0].any()  # so does the background
    assert (out[40, 30:70] == PALETTE[CROP]).all()  # the crop's top edge, 2 px
    assert (out[41, 30:70] == PALETTE[CROP]).all()
    assert (out[79, 70:110] == PALETTE[LANE]).all()
    whole = outline(image, np.full((H, W), CROP, np.uint8))
    assert np.array_equal(whole, image)  # the image border is not a class boundary
    with pytest.raises(PreviewError, match="does not fit image"):
        outline(image, np.zeros((H, W + 1), np.uint8))


def test_caption_says_pose_fix_and_time():
    row = {"x_m": 1.0, "lateral_offset_m": 0.031, "heading_error_deg": -1.25, "fix_status": 2}
    row["stamp_ns"] = 1_700_000_000_123_456_789
    assert caption(row) == "offset +0.03 m  heading -1.2 deg  RTK fix  22:13:20.123"
    assert caption({"x_m": float("nan"), "stamp_ns": 0}) == "no pose  00:00:00.000"


def test_to_bgr8():
    assert to_bgr8(np.zeros((4, 5), np.uint8)).shape == (4, 5, 3)
    assert to_bgr8(np.zeros((4, 5, 4), np.uint8)).shape == (4, 5, 3)
    sixteen = np.full((4, 5), 0xABCD, np.uint16)
    assert to_bgr8(sixteen)[0, 0, 0] == 0xAB


def test_contact_sheet_shows_overlays_and_arrows(tmp_path):
    _dataset(tmp_path / "ds")
    sheet = contact_sheet(tmp_path / "ds", frames=4, views=2, columns=4, width=640)
    assert sheet.shape[1] == 640
    assert sheet.dtype == np.uint8
    # The first frame tile starts below the 28-pixel banner; it is 160 px wide (no scaling).
    tile = sheet[28 : 28 + H, :W].astype(int)
    want = outline(np.full((H, W, 3), 100, np.uint8), _mask()).astype(int)
    # Inside the regions the image is unaltered (JPEG-grey 100); their edges are outlined.
    np.testing.assert_allclose(tile[H // 2 + 10 : H - 20, 10:60], 100, atol=3)
    np.testing.assert_allclose(
        tile[H // 2 : H // 2 + 2, 10:60], want[H // 2 : H // 2 + 2, 10:60], atol=3
    )
    np.testing.assert_allclose(
        tile[H // 2 : H // 2 + 2, 100:150], want[H // 2 : H // 2 + 2, 100:150], atol=3
    )
    # Views: 8 columns of 80 px below the frames and a second banner; the arrow (yellow) leans
    # to the left for a positive row angle and to the right for a negative one.
    top = 28 + H + 28
    for j, side in ((0, -1), (1, 1)):
        view = sheet[top : top + 64, j * 80 : (j + 1) * 80]
        yellow = (view[..., 0] < 60) & (view[..., 1] > 180) & (view[..., 2] > 200)
        _, us = np.nonzero(yellow[: 64 // 2])
        assert us.size > 0
        assert np.sign(us.mean() - 40) == side


def test_contact_sheet_without_masks_or_views(tmp_path):
    _dataset(tmp_path / "ds", n_frames=3, masks=False, view_angles=())
    sheet = contact_sheet(tmp_path / "ds", frames=8, columns=4, width=640)
    assert sheet.shape == (28 + H, 640, 3)
    out = write_contact_sheet(tmp_path / "ds", tmp_path / "sheet.png", width=640)
    assert cv2.imread(str(out)).shape == sheet.shape


def test_contact_sheet_shows_each_recordings_pose_checks(tmp_path):
    ds = _dataset(tmp_path / "ds", n_frames=3, masks=False, view_angles=())
    plain = contact_sheet(ds.root, frames=8, columns=4, width=640)
    checks = {
        "heading": {"samples": 12, "median_offset_deg": 4.2, "spread_deg": 0.8, "reverse": 0},
        "tilt": {"median_abs_roll_deg": 0.4, "median_abs_pitch_deg": 1.1},
    }
    ds.update_manifest(recordings=[{"name": "drive", "checks": checks}])
    assert describe_checks(checks).startswith("heading +4.2 deg off the course over ground")
    sheet = contact_sheet(ds.root, frames=8, columns=4, width=640)
    assert sheet.shape == (plain.shape[0] + 22, 640, 3)  # one line under the title banner
    line = sheet[28:50]
    assert (line > 200).all(axis=2).sum() > 200  # white text drawn on it
    np.testing.assert_array_equal(sheet[50:], plain[28:])  # the tiles are unchanged


def test_empty_and_missing_datasets(tmp_path):
    ds = Dataset(tmp_path / "empty")
    ds.update_manifest(stages={})
    ds.write(
        FRAMES,
        pa.table({"frame_id": pa.array([], pa.int64()), "image_path": pa.array([], pa.string())}),
    )
    with pytest.raises(PreviewError, match="no frames to show"):
        contact_sheet(ds.root)
    with pytest.raises(Exception, match="not a dataset"):
        contact_sheet(tmp_path / "nowhere")


def test_video_is_h264_that_decodes_back(tmp_path):
    import av

    _dataset(tmp_path / "ds", n_frames=6)
    seen = []
    n = write_video(tmp_path / "ds", tmp_path / "drive.mp4", fps=5, advance=seen.append)
    assert n == 6
    assert sum(seen) == 6
    with av.open(str(tmp_path / "drive.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_context.pix_fmt == "yuv420p"  # what browsers and GitHub play
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(stream)]
    assert len(frames) == 6
    assert frames[0].shape == (H, W, 3)
    # The crop's top edge (row H / 2, left half) is outlined green; its inside stays grey.
    b, g, r = frames[0][H // 2, 40].astype(int)
    assert g > b + 30
    assert g > r + 30
    assert np.abs(frames[0][H - 30, 40].astype(int) - 100).max() < 12
    assert not list(tmp_path.glob(".drive*"))


def test_video_bad_suffix(tmp_path):
    _dataset(tmp_path / "ds", n_frames=1)
    with pytest.raises(
        PreviewError, match=r"unsupported video type; use \.mp4 \(H\.264\) or \.avi"
    ):
        write_video(tmp_path / "ds", tmp_path / "drive.gif")


def test_cli_preview(tmp_path):
    _dataset(tmp_path / "ds", n_frames=3)
    runner = CliRunner()
    args = ["preview", str(tmp_path / "ds"), "--width", "640", "--video", str(tmp_path / "d.avi")]
    result = runner.invoke(main, args)
    assert result.exit_code == 0, result.output
    assert cv2.imread(str(tmp_path / "ds" / "contact_sheet.png")).shape[1] == 640
    assert cv2.VideoCapture(str(tmp_path / "d.avi")).get(cv2.CAP_PROP_FRAME_COUNT) == 3
    result = runner.invoke(main, ["preview", str(tmp_path / "nothing")])
    assert result.exit_code == 1
    assert "not a dataset" in result.output


def test_fewer_bits_make_a_smaller_sheet(tmp_path):
    ds = _dataset(tmp_path / "ds", n_frames=2)
    noisy = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    write_png(ds.path("frames/drive/000000.jpg"), noisy)  # PNG bytes: decoded by content
    full = write_contact_sheet(ds.root, tmp_path / "full.png", width=640)
    small = write_contact_sheet(ds.root, tmp_path / "small.png", width=640, bits=5)
    assert small.stat().st_size < 0.8 * full.stat().st_size
    assert np.all(cv2.imread(str(small)) % 8 == 4)
    with pytest.raises(PreviewError, match=r"bits per channel must be in 1\.\.8"):
        write_contact_sheet(ds.root, tmp_path / "x.png", bits=0)


def test_one_frame_large_with_its_views(tmp_path):
    _dataset(tmp_path / "ds", n_frames=3)
    sheet = frame_sheet(tmp_path / "ds", "0", width=640)
    # banner, the frame scaled to 640 wide, a banner and its two views (320 px each)
    assert sheet.shape == (28 + 480 + 28 + 256, 640, 3)
    with pytest.raises(PreviewError, match=r"no frame '7' in frames.parquet"):
        frame_sheet(tmp_path / "ds", "7")
    result = CliRunner().invoke(main, ["preview", str(tmp_path / "ds"), "--frame", "1", "-q"])
    assert result.exit_code == 0, result.output
    assert cv2.imread(str(tmp_path / "ds" / "frame_1.png")).shape[1] == 1280


def test_a_preview_is_a_png(tmp_path):
    _dataset(tmp_path / "ds", n_frames=1)
    result = CliRunner().invoke(
        main, ["preview", str(tmp_path / "ds"), "-o", str(tmp_path / "x.jpg")]
    )
    assert result.exit_code == 1
    assert "x.jpg: a preview is a PNG; give a file name ending in .png" in result.output
