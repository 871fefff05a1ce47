"""Ground-projection speed: ms per full-resolution 1920x1200 fisheye mask on one core.

Compares the `Projector` (level and tilted poses, the stage's own labeller fast path and a
generic labeller) with a plain vectorised float64 implementation and with a per-pixel Python
loop (timed on a random subsample of pixels and extrapolated), all measured in this run.
Then `--ground track`: tilted frames on a steep and a gentle terrain (and a canopy) against
the plane, by CPU time, interleaved. Then the curved map (`--geometry map`, what `run` does
with a survey): a frame's ground plus its mask through the map's shared windows, by CPU
time against the straight-row frame in the same run (one base, and a drive whose windows
are drawn as it goes), against the per-frame raster it replaced, and against exact shapely
for every point, checked label-for-label against the latter. Then a 0.3 m canopy over the
curved map and over straight rows, against the flat frame. Last, what `--boundary image`
adds to a frame.

    python benchmarks/bench_project.py
    python benchmarks/bench_project.py --canopy-only   # just the canopy cases (also on main)
    python benchmarks/bench_project.py --terrain       # the terrain cases (straight rows, then
                                                       # the curved map), and the terrain
                                                       # kernel's first call in a fresh process
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import timing  # noqa: E402
from bench_fieldmap import arc_map  # noqa: E402

from autolabel.camera import OcamCamera, pixel_grid  # noqa: E402
from autolabel.field import mapwindow  # noqa: E402
from autolabel.field.ground import StraightRows, planar_pose  # noqa: E402
from autolabel.field.terrain import Terrain  # noqa: E402
from autolabel.label.project import Projector, RayGrid  # noqa: E402
from autolabel.refine.boundary import Boundary, frame_band, work_grid  # noqa: E402
from autolabel.refine.redraw import redraw  # noqa: E402
from autolabel.transform import Rigid, camera_mount  # noqa: E402

cv2.setNumThreads(1)
W, H = 1920, 1200
ROWS = StraightRows(1.25, 0.6125, 1, 5.0)
MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.5, 0.0]))


class Generic:
    """The same rows behind the plain labeller protocol (no fast path)."""

    def label(self, xy):
        return ROWS.label(xy)


def best_ms(fn, repeat=5, number=10):
    return timing.best_ms(fn, repeat, number)


def poses(n, tilted):
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        lat, he = rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15)
        if tilted:
            roll, pitch = rng.uniform(-0.05, 0.05, 2)
            out.append(Rigid.from_xyz_rpy([0, lat, 0], [roll, pitch, he]) @ MOUNT)
        else:
            out.append(planar_pose(0.0, lat, he) @ MOUNT)
    return out


def vectorised_reference(rays, T):
    d = rays @ T.rotation.T
    c = T.translation
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(d[:, 2] < 0, -c[2] / d[:, 2], np.nan)
    xy = c[:2] + s[:, None] * d[:, :2]
    return ROWS.label(xy).reshape(H, W)


def naive_per_pixel(camera, T, pixels):
    out = []
    for u, v in pixels:
        ray = camera.pixel_to_ray(np.array([[u, v]], dtype=float))[0]
        if not np.isfinite(ray[0]):
            out.append(0)
            continue
        d = T.rotation @ ray
        if d[2] >= 0:
            out.append(0)
            continue
        s = -T.translation[2] / d[2]
        p = T.translation + s * d
        out.append(int(ROWS.label(np.array([[p[0], p[1]]]))[0]))
    return out


def main():
    camera = OcamCamera.fit_equidistant(W, H, 190.0)
    if "--terrain" in sys.argv[1:]:
        projector = Projector(RayGrid.of(camera), MOUNT)
        terrains(projector, poses(8, True))
        curved_terrains(projector)
        first_call()
        return
    if "--canopy-only" in sys.argv[1:]:
        projector = Projector(RayGrid.of(camera), MOUNT)
        terrains(projector, poses(8, True))
        canopies(projector)
        return
    t = time.perf_counter()
    grid = RayGrid.of(camera)
    t_grid = time.perf_counter() - t
    t = time.perf_counter()
    projector = Projector(grid, MOUNT)
    t_prep = time.perf_counter() - t
    level, tilted = poses(8, False), poses(8, True)
    it_l, it_t = iter(level * 1000), iter(tilted * 1000)
    ms_level = best_ms(lambda: projector.label(next(it_l), ROWS))
    ms_tilted = best_ms(lambda: projector.label(next(it_t), ROWS))
    ms_terrain, ms_canopy = terrains(projector, tilted)
    generic = Generic()
    ms_generic = best_ms(lambda: projector.label(level[0], generic), repeat=3, number=3)
    rays = camera.pixel_to_ray(pixel_grid(W, H))
    ms_ref = best_ms(lambda: vectorised_reference(rays, level[0]), repeat=3, number=2)
    agree = np.mean(projector.label(level[0], ROWS) == vectorised_reference(rays, level[0]))
    rng = np.random.default_rng(1)
    sample = np.column_stack([rng.integers(0, W, 3000), rng.integers(0, H, 3000)])
    t = time.perf_counter()
    naive_per_pixel(camera, level[0], sample)
    ms_naive = (time.perf_counter() - t) / len(sample) * W * H * 1e3

    mb = grid.rays.nbytes / 1e6
    print(f"fisheye {W}x{H}, {grid.valid_fraction:.0%} of pixels imaged, one core")
    print(f"  ray grid (once per camera):       {t_grid * 1e3:8.1f} ms, {mb:.1f} MB float32")
    print(f"  projector (once per mount):       {t_prep * 1e3:8.1f} ms")
    print(f"  mask, level pose:                 {ms_level:8.2f} ms/frame")
    print(f"  mask, tilted pose (--attitude):   {ms_tilted:8.2f} ms/frame")
    print(f"  mask, tilted on terrain (track):  {ms_terrain:8.2f} ms/frame (CPU, see below)")
    print(f"  ... and a 0.3 m canopy:           {ms_canopy:8.2f} ms/frame (CPU)")
    print(f"  mask, generic labeller:           {ms_generic:8.2f} ms/frame")
    print(f"  plain vectorised float64:         {ms_ref:8.2f} ms/frame  (agree {agree:.5%})")
    print(f"  per-pixel Python loop (extrap.):  {ms_naive:8.0f} ms/frame")
    print(
        f"  speed-up vs per-pixel loop:       {ms_naive / ms_level:8.0f}x level, "
        f"{ms_naive / ms_tilted:.0f}x tilted"
    )
    print(f"  speed-up vs plain vectorised:     {ms_ref / ms_level:8.1f}x level")
    curved(projector)
    canopies(projector)
    boundary(projector, camera, level)


HILL = Terrain((0.0, 0.0), 0.0, (0.0, 0.06, -0.008, 0.0004), (0.02, 0.002), (-1.0, 6.0))
"""--ground track on a steep hill: a 6 % grade easing over the look-ahead, a 2 % cross-slope
growing ahead."""
GENTLE = Terrain((0.1, -0.05), 0.1, (0.0, 0.01, -0.0008, 0.00005), (0.005, 0.0005), (-1.0, 6.0))
"""A gentle field's track: a 1 % grade, a 0.5 % cross-slope, the row turned 0.1 rad in the
ground frame (as after a heading error)."""


def terrains(projector, tilted):
    """Time tilted masks on the plane, on terrains and with a canopy: CPU ms, interleaved.

    Three rounds of best of 5 x 8 frames each, the plane first in each round, so the
    track/plane ratio of a round is measured at one machine load (and the hill with a
    canopy against the plane with it). Returns the best track and canopy times on the hill.
    """
    cpu = time.process_time
    it = iter(tilted * 10000)
    cases = {
        "plane": {},
        "hill": {"terrain": HILL},
        "gentle": {"terrain": GENTLE},
        "hill, 0.3 m canopy": {"terrain": HILL, "canopy": 0.3},
        "plane, 0.3 m canopy": {"canopy": 0.3},
    }
    ms = {name: [] for name in cases}
    for _ in range(3):
        for name, kw in cases.items():
            ms[name].append(
                timing.best_ms(lambda kw=kw: projector.label(next(it), ROWS, **kw), 5, 8, clock=cpu)
            )
    print("--ground track, tilted poses, one core, CPU ms, 3 interleaved rounds (target: <= 1.5x)")
    _against_plane(ms)
    return min(ms["hill"]), min(ms["hill, 0.3 m canopy"])


def _against_plane(ms):
    """Print each case's rounds and their ratios to the plane's, and hill to plane, canopied."""
    print(f"  plane (--attitude):                {_span(ms['plane'])} ms/frame")
    for name in list(ms)[1:]:
        ratio = [m / p for m, p in zip(ms[name], ms["plane"], strict=True)]
        print(f"  {name + ':':33s} {_span(ms[name])} ms/frame  ({_span(ratio)}x the plane)")
    # The ground's own cost under a canopy: the hill against the plane with the same canopy.
    pair = zip(ms["hill, 0.3 m canopy"], ms["plane, 0.3 m canopy"], strict=True)
    print(f"  hill, 0.3 m canopy / plane, same canopy:  {_span([m / p for m, p in pair])}x")


def curved_terrains(projector):
    """Time the curved map (what `run` with a survey labels) tilted, on the hill, with a canopy.

    One base on the arc, eight headings and eight small tilts (roll, pitch within 0.05 rad),
    frame = ground + mask, CPU ms, three interleaved rounds; ratios against the tilted flat
    frame of the same round, and the hill with a canopy against the plane with it.
    """
    cpu = time.process_time
    fmap, _, base, _, yaws = one_base()
    tilts = np.random.default_rng(3).uniform(-0.05, 0.05, (8, 2))
    it = iter(list(zip(yaws, tilts, strict=True)) * 10000)

    def frame(canopy, terrain):
        yaw, (roll, pitch) = next(it)
        ground = fmap.ground(*base, yaw, geometry="map", extent=5.0)
        T = ground.T_ground_base @ Rigid.from_xyz_rpy([0, 0, 0], [roll, pitch, 0.0]) @ MOUNT
        return projector.label(T, ground.labeller, canopy=canopy, terrain=terrain)

    cases = {
        "plane": (0.0, None),
        "hill": (0.0, HILL),
        "hill, 0.3 m canopy": (0.3, HILL),
        "plane, 0.3 m canopy": (0.3, None),
    }
    ms = {name: [] for name in cases}
    for _ in range(3):
        for name, (canopy, terrain) in cases.items():
            ms[name].append(best_ms_cpu(lambda c=canopy, t=terrain: frame(c, t), cpu))
    print("curved map, tilted poses, frame = ground + mask, one core, CPU ms, 3 rounds")
    _against_plane(ms)


FIRST = """
import time
t = time.process_time()
import numpy as np
from autolabel.field.terrain import Terrain
rays = np.random.default_rng(0).normal(size=(3, 1000)).astype(np.float32)
Terrain.plane(0.01).intersect(np.array([0.0, 0.0, 0.9]), *rays)
print(time.process_time() - t)
"""


def first_call():
    """CPU s of a fresh process's first terrain hit: compiling the kernel, then from the cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        run = [sys.executable, "-c", FIRST]
        cpu = [
            float(subprocess.run(run, env=env, capture_output=True, text=True, check=True).stdout)
            for _ in range(3)
        ]
    print("the terrain kernel's first call in a fresh process (import, compile or load), CPU s:")
    print(f"  empty cache (compiles, float32 rays): {cpu[0]:5.2f} s")
    print(f"  cached (loads):                        {cpu[1]:5.2f} s, {cpu[2]:.2f} s")


def painted(mask, seed=0):
    """A frame whose rows are 0.80 m wide where the map says 0.6125 m: leaves and straw."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1.0, (*mask.shape, 3)).astype(np.float32)
    colours = np.array([[70, 120, 90], [45, 140, 60], [120, 175, 200]], np.float32)
    image = colours[mask] + 20 * noise
    return np.clip(image, 0, 255).astype(np.uint8)


def boundary(projector, camera, level):
    """Time what `--boundary image` adds to a frame: band, block means, redraw (CPU ms).

    The frame is decoded anyway when views or overlays are made; a project stage that makes
    neither decodes it for the image mode (a JPEG decode, timed alone below).
    """
    cpu = time.process_time
    grid = work_grid(camera)
    opts = Boundary("image")
    wide = StraightRows(1.25, 0.80, 1, 5.0)
    frames = []
    for T in level:
        T_base = T @ MOUNT.inverse()
        image = painted(projector.label(T, wide))
        frames.append((T, T_base, image, projector.label(T, ROWS)))
    it = iter(frames * 1000)

    def one():
        T, T_base, image, strips = next(it)
        band = frame_band(grid, T, T_base, ROWS, opts.fitted(0.6125, 0.6375))
        return redraw(strips, grid.coarse(image), band, opts, 0.6125)

    rounds = [timing.best_ms(one, 5, 8, clock=cpu) for _ in range(3)]
    ms_strips = timing.best_ms(lambda: projector.label(level[0], ROWS), 5, 8, clock=cpu)
    jpeg = cv2.imencode(".jpg", frames[0][2], [cv2.IMWRITE_JPEG_QUALITY, 90])[1]
    ms_jpeg = timing.best_ms(lambda: cv2.imdecode(jpeg, cv2.IMREAD_COLOR), 5, 4, clock=cpu)
    out = one()
    print(f"--boundary image, {W}x{H}, level poses, one core, CPU ms (target: <= 20 added)")
    print(f"  grid {grid.shape[1]}x{grid.shape[0]} nodes ({grid.stride} px blocks)")
    print(f"  strips mask (for scale):          {ms_strips:8.2f} ms/frame")
    print(f"  added by the image mode:          {_span(rounds)} ms/frame, 3 rounds")
    print(f"  JPEG decode (q90), if not shared: {ms_jpeg:8.2f} ms/frame")
    print(f"  moved {out.moved:.1%} of crop and lane, separation {out.separation:.2f}")


def one_base():
    """The arc's map, a base on it (its angle and position), the rng and eight headings."""
    fmap = arc_map()
    phi = -np.pi / 2 + 0.9
    base = 15.0 * np.array([np.cos(phi), np.sin(phi)])
    rng = np.random.default_rng(2)
    yaws = [phi + np.pi / 2 + rng.uniform(-0.15, 0.15) for _ in range(8)]
    return fmap, phi, base, rng, yaws


def curved(projector):
    """Time a curved-map frame (ground + mask) against the straight-row frame.

    Both by CPU time (`time.process_time`: a busy machine inflates it less than wall time),
    interleaved: one base with eight headings (the map's window is drawn once and reused;
    also with the per-frame raster the labeller drew before map windows), and a drive along
    the row (a new base 0.1 m on per frame, so a window is drawn whenever the look-ahead
    leaves the last one; that cost is in the figure).
    """
    cpu = time.process_time
    fmap, phi, base, rng, yaws = one_base()

    def frame(geometry, yaw, resolution=0.01, at=base, field=fmap):
        ground = field.ground(*at, yaw, geometry=geometry, extent=5.0, resolution=resolution)
        return projector.label(ground.T_ground_base @ MOUNT, ground.labeller)

    # A drive: 40 frames 0.1 m apart along the arc, heading within 0.1 rad of the row's.
    steps = phi + np.arange(40) * 0.1 / 15.0
    drive = [
        (15.0 * np.array([np.cos(a), np.sin(a)]), a + np.pi / 2 + rng.uniform(-0.1, 0.1))
        for a in steps
    ]

    def run_drive(geometry):
        field = arc_map()  # a new map: no window drawn yet
        for at, yaw in drive:
            frame(geometry, yaw, at=at, field=field)
        return field

    plain = arc_map()  # never given a window: the cap below is 0 whenever it is used

    def per_frame_raster(yaw):
        # The labeller before map windows: each frame draws its own raster (the fallback).
        cap, mapwindow.MAX_FINE_CELLS = mapwindow.MAX_FINE_CELLS, 0
        try:
            return frame("map", yaw, field=plain)
        finally:
            mapwindow.MAX_FINE_CELLS = cap

    it_l, it_m, it_r = iter(yaws * 1000), iter(yaws * 1000), iter(yaws * 1000)
    ms_local, ms_map, ms_dl, ms_dm, ms_raster = [], [], [], [], []
    for _ in range(3):
        ms_local.append(best_ms_cpu(lambda: frame("local", next(it_l)), cpu))
        ms_map.append(best_ms_cpu(lambda: frame("map", next(it_m)), cpu))
        ms_raster.append(best_ms_cpu(lambda: per_frame_raster(next(it_r)), cpu))
        ms_dl.append(timing.best_ms(lambda: run_drive("local"), 2, clock=cpu) / len(drive))
        ms_dm.append(timing.best_ms(lambda: run_drive("map"), 2, clock=cpu) / len(drive))
    windows = sum(w.built for w in windows_of(run_drive("map")))
    paired = [paired_drive(frame, drive, cpu) for _ in range(7)]
    ms_shapely = best_ms(lambda: frame("map", yaws[0], None), repeat=2, number=1)
    same = all(np.array_equal(frame("map", y), frame("map", y, None).copy()) for y in yaws[:3])
    same &= all(
        np.array_equal(frame("map", y, at=at), frame("map", y, None, at=at)) for at, y in drive[::8]
    )
    ratio = [m / lo for m, lo in zip(ms_map, ms_local, strict=True)]
    ratio_r = [m / lo for m, lo in zip(ms_raster, ms_local, strict=True)]
    ratio_d = [m / lo for m, lo in zip(ms_dm, ms_dl, strict=True)]
    print("curved surveyed row (r = 15 m), level pose, frame = ground + mask, one core, CPU ms")
    print("  one base, 8 headings, 3 interleaved rounds (best of 5 x 8 frames each):")
    print(f"    straight rows (--geometry local): {_span(ms_local)} ms/frame")
    print(f"    curved map, window + exact edges: {_span(ms_map)} ms/frame  ({_span(ratio)}x)")
    print(f"    curved map, a raster per frame:   {_span(ms_raster)} ms/frame  ({_span(ratio_r)}x)")
    print("  a drive, 40 frames 0.1 m apart, 3 rounds (best of 2 drives each):")
    print(f"    straight rows (--geometry local): {_span(ms_dl)} ms/frame")
    print(
        f"    curved map, window + exact edges: {_span(ms_dm)} ms/frame  ({_span(ratio_d)}x; "
        f"{windows} windows drawn per drive)"
    )
    print(
        "  the drive again, frames paired (each pose straight then curved, CPU), 7 drives: "
        f"{_span(paired)}x, median {np.median(paired):.2f}x"
    )
    print(
        f"  curved map, shapely every point:    {ms_shapely:8.2f} ms/frame (wall)  "
        f"(identical labels: {same})"
    )


def canopies(projector):
    """Time a 0.3 m canopy over the curved map and over straight rows (level, CPU ms).

    One base on the arc, eight headings (the map's window drawn once), frame = ground + mask,
    three interleaved rounds; each ratio is against the flat frame of the same geometry.
    """
    cpu = time.process_time
    fmap, _, base, _, yaws = one_base()
    it = iter(yaws * 10000)

    def frame(geometry, canopy):
        ground = fmap.ground(*base, next(it), geometry=geometry, extent=5.0)
        return projector.label(ground.T_ground_base @ MOUNT, ground.labeller, canopy=canopy)

    cases = {
        "curved map, flat": ("map", 0.0),
        "curved map, 0.3 m canopy": ("map", 0.3),
        "straight rows, flat": ("local", 0.0),
        "straight rows, 0.3 m canopy": ("local", 0.3),
    }
    ms = {name: [] for name in cases}
    for _ in range(3):
        for name, (geometry, canopy) in cases.items():
            ms[name].append(best_ms_cpu(lambda g=geometry, c=canopy: frame(g, c), cpu))
    print("a 0.3 m canopy, level pose, one base, 8 headings, frame = ground + mask, CPU ms")
    for name in cases:
        flat = ms[name.split(",")[0] + ", flat"]
        ratio = [m / f for m, f in zip(ms[name], flat, strict=True)]
        print(f"  {name + ':':33s} {_span(ms[name])} ms/frame  ({_span(ratio)}x flat)")


def paired_drive(frame, drive, clock):
    """Return one drive's curved-map CPU time over its straight-row time, pose by pose.

    Each pose is labelled with straight rows and then with the curved map (a new map: its
    windows are drawn as the drive goes, in the figure), so a change of the machine's speed
    during the drive weighs on both alike.
    """
    field = arc_map()
    straight = curved = 0.0
    for at, yaw in drive:
        t = clock()
        frame("local", yaw, at=at, field=field)
        t1 = clock()
        frame("map", yaw, at=at, field=field)
        straight, curved = straight + t1 - t, curved + clock() - t1
    return curved / straight


def best_ms_cpu(fn, clock):
    return timing.best_ms(fn, 5, 8, clock=clock)


def windows_of(field):
    return list(mapwindow._CACHE.get(field, {}).values())


def _span(values):
    lo, hi = min(values), max(values)
    return f"{lo:5.2f}-{hi:5.2f}" if hi - lo >= 0.005 else f"{lo:5.2f}"


if __name__ == "__main__":
    main()
