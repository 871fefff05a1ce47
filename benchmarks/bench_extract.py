"""Extract throughput and peak memory on generated recordings (deleted afterwards).

Writes, in a temporary folder, a ROS 1 bag of 1920x1200 JPEG frames (about --size-mb MB, with
10 Hz fixes and 20 Hz HEADING2) and a smaller one of raw 1920x1200 bgr8 frames, then times
`autolabel.stages.extract.stage.extract` on each in a child process pinned to one core,
reading its peak RSS. Baselines measured in the same run on the same files:

- floor: rosbags AnyReader reading and deserialising the image topic, nothing else;
- naive: the same, plus decoding every JPEG and re-encoding it (what a tool that treats
  compressed frames as pixels does: slower, and a second JPEG loss).

    python benchmarks/bench_extract.py                 # > 1 GB recording (a few minutes)
    python benchmarks/bench_extract.py --size-mb 60    # quick run
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

T0 = 1_700_000_000 * 10**9
W, H = 1920, 1200


def _frames_jpeg(n_distinct: int = 8) -> list[bytes]:
    rng = np.random.default_rng(0)
    x = np.linspace(0, 1, W)[None, :]
    y = np.linspace(0, 1, H)[:, None]
    out = []
    for i in range(n_distinct):
        base = 80 + 60 * np.sin(12 * x + 7 * y + i) + 40 * np.cos(30 * x * y)
        img = np.dstack([base, base * 0.8 + 30, base * 0.6 + 50]).astype(np.float64)
        img += rng.normal(0, 5, img.shape)  # sensor noise: about 400 kB at quality 90
        ok, buf = cv2.imencode(
            ".jpg", np.clip(img, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90]
        )
        assert ok
        out.append(buf.tobytes())
    return out


def _raw_frame() -> np.ndarray:
    x = np.linspace(0, 255, W, dtype=np.float64)[None, :]
    y = np.linspace(0, 255, H, dtype=np.float64)[:, None]
    g = (x + y) / 2
    return np.dstack([g, x * np.ones_like(y), y * np.ones_like(x)]).astype(np.uint8)


def write_recording(path: Path, frames: int, raw: bool) -> None:
    """A straight 1 m/s drive: fixes 10 Hz, HEADING2 20 Hz, frames 10 Hz (JPEG or raw bgr8)."""
    from autolabel.bagwriter import RecordingWriter
    from autolabel.geo import LocalFrame

    frame = LocalFrame.enu(59.66, 10.77, 90.0)
    duration = frames / 10.0 + 1.0
    jpegs = None if raw else _frames_jpeg()
    pixels = _raw_frame() if raw else None
    with RecordingWriter(path, "ros1", chunk_size=4 << 20) as w:
        tf = np.arange(0.0, duration, 0.1)
        llh = frame.to_wgs84(np.column_stack([tf, np.zeros_like(tf), np.zeros_like(tf)]))
        for t, (lat, lon, alt) in zip(tf, llh, strict=True):
            w.write_fix("/gnss/fix", T0 + round(t * 1e9), lat, lon, alt, 2, [1e-4, 1e-4, 4e-4])
        for t in np.arange(0.0, duration, 0.05):
            w.write_heading("/gnss/heading", T0 + round(t * 1e9), "heading2", 0.0)
        for i in range(frames):
            t = T0 + round((0.5 + i * 0.1) * 1e9)
            if raw:
                w.write_image("/camera/image_raw", t, pixels, "bgr8")
            else:
                w.write_compressed("/camera/image_raw/compressed", t, jpegs[i % len(jpegs)])


def _pin() -> None:
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cv2.setNumThreads(1)


def child(mode: str, recording: str, out: str) -> None:
    """Run one measurement in this (fresh, one-core) process; print JSON."""
    _pin()
    from rosbags.highlevel import AnyReader

    from autolabel.stages.extract.stage import ExtractOptions, extract

    start = time.perf_counter()
    frames = 0
    if mode == "extract":
        result = extract([recording], out, None, ExtractOptions(heading_topic="/gnss/heading"))
        frames = result.frames
    else:
        with AnyReader([Path(recording)]) as reader:
            conns = [c for c in reader.connections if "image" in c.topic]
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                if mode == "naive":
                    img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
                    cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
                frames += 1
    seconds = time.perf_counter() - start
    print(json.dumps({"frames": frames, "seconds": seconds, "peak_mb": _peak_mb()}))


def _peak_mb() -> float:
    """Peak RSS of this process (VmHWM: unlike ru_maxrss it is not inherited across exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _measure(mode: str, recording: Path, out: Path) -> dict[str, float]:
    cmd = [sys.executable, __file__, "--child", mode, str(recording), str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size-mb", type=float, default=1100.0, help="JPEG recording size")
    parser.add_argument("--raw-frames", type=int, default=40, help="raw 1920x1200 frames")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    tmp = Path(tempfile.mkdtemp(prefix="bench_extract_"))
    try:
        jpeg_size = len(_frames_jpeg(1)[0])
        n = max(10, int(args.size_mb * 1e6 / jpeg_size))
        bag = tmp / "jpeg.bag"
        t = time.perf_counter()
        write_recording(bag, n, raw=False)
        size_mb = bag.stat().st_size / 1e6
        print(
            f"JPEG recording: {n} frames of {jpeg_size / 1e3:.0f} kB, {size_mb:.0f} MB, "
            f"written in {time.perf_counter() - t:.0f} s"
        )
        floor = _measure("floor", bag, tmp / "x")
        naive = _measure("naive", bag, tmp / "x")
        ours = _measure("extract", bag, tmp / "ds_jpeg")
        fps = {
            k: v["frames"] / v["seconds"]
            for k, v in (("floor", floor), ("naive", naive), ("ours", ours))
        }
        print(f"  read+deserialise only (floor): {fps['floor']:7.0f} frames/s")
        print(f"  naive decode + re-encode:      {fps['naive']:7.0f} frames/s")
        print(
            f"  autolabel extract (passthrough): {fps['ours']:5.0f} frames/s "
            f"({fps['ours'] / fps['naive']:.1f}x naive, {fps['ours'] / fps['floor']:.2f}x floor; "
            "target >= 200)"
        )
        print(
            f"  peak RSS: extract {ours['peak_mb']:.0f} MB on a {size_mb:.0f} MB recording "
            f"(floor reader {floor['peak_mb']:.0f} MB)"
        )
        shutil.rmtree(tmp / "ds_jpeg")
        bag.unlink()

        raw_bag = tmp / "raw.bag"
        write_recording(raw_bag, args.raw_frames, raw=True)
        raw_mb = raw_bag.stat().st_size / 1e6
        floor = _measure("floor", raw_bag, tmp / "x")
        ours = _measure("extract", raw_bag, tmp / "ds_raw")
        fr, fo = floor["frames"] / floor["seconds"], ours["frames"] / ours["seconds"]
        print(f"raw 1920x1200 bgr8: {args.raw_frames} frames, {raw_mb:.0f} MB")
        print(f"  read+deserialise only (floor): {fr:7.1f} frames/s")
        print(
            f"  autolabel extract (decode + PNG): {fo:4.1f} frames/s ({fo / fr:.2f}x floor); "
            f"peak RSS {ours['peak_mb']:.0f} MB"
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
