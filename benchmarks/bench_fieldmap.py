"""Labelling ground points against the field map: throughput on one core, against a naive baseline.

    python benchmarks/bench_fieldmap.py [--points N]     (taskset -c 0 ... pins one core)

Targets (issue 4): >= 20 M points/s for the local model (StraightRows) and >= 5 M points/s for
the curved map. The curved map's labeller is built once per frame (clip and rasterise); its
build time is reported, and the per-frame rate including it for a frame of `--points` points.
The naive baseline is shapely point-in-polygon, one Point at a time, on a subsample.
"""

from __future__ import annotations

import argparse

import numpy as np
import shapely
import timing

from autolabel.field.fieldmap import FieldMap
from autolabel.field.survey import Centreline
from autolabel.field.windowed import WindowedRaster
from autolabel.geo import LocalFrame

FRAME = LocalFrame.enu(59.66, 10.77, 95.0)


def arc_map(radius: float = 15.0, angle: float = 2.0) -> FieldMap:
    phi = -np.pi / 2 + np.linspace(0.0, angle, round(radius * angle / 0.25) + 1)
    xy = radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    lla = FRAME.to_wgs84(np.column_stack([xy, np.zeros(len(xy))]))
    row = Centreline.from_points(1, lla[:, 0], lla[:, 1], lla[:, 2])
    return FieldMap.build([row], FRAME, lane_spacing=1.25, crop_width=0.6125, rows_each_side=1)


def best(fn, repeat: int = 5) -> float:
    """Return the fastest of `repeat` runs, seconds."""
    return timing.best_ms(fn, repeat, warm_up=False) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=2_000_000, help="points per frame")
    parser.add_argument("--naive", type=int, default=20_000, help="points for the naive baseline")
    args = parser.parse_args()
    n = args.points
    rng = np.random.default_rng(0)
    # Ground hits of a forward camera: mostly ahead of the base, some behind and beside.
    pts = np.column_stack([rng.uniform(-2.0, 8.0, n), rng.uniform(-4.0, 4.0, n)])

    fmap = arc_map()
    phi = -np.pi / 2 + 0.9
    base = 15.0 * np.array([np.cos(phi), np.sin(phi)])
    yaw = phi + np.pi / 2 + 0.05
    local = fmap.ground(*base, yaw, geometry="local", extent=5.0)
    t_local = best(lambda: local.labeller.label(pts))

    def build():
        # A frame's ground, and the raster its float64 `label` draws (on first use: the
        # projector's float32 path looks points up in the map's shared window instead).
        ground = fmap.ground(*base, yaw, geometry="map", extent=5.0, resolution=0.01)
        if isinstance(ground.labeller, WindowedRaster):
            ground.labeller.frame_raster  # noqa: B018
        return ground

    t_build = best(build)
    t_window = best(lambda: fmap.ground(*base, yaw, geometry="map", extent=5.0))
    raster = build()
    t_raster = best(lambda: raster.labeller.label(pts))
    exact = fmap.ground(*base, yaw, geometry="map", extent=5.0, resolution=None)
    sub = pts[: n // 10]
    t_exact = best(lambda: exact.labeller.label(sub), repeat=3) * 10

    # Naive: one shapely Point and one contains() per point and polygon, on a subsample.
    naive_pts = pts[: args.naive] + base
    polys = [(g.label, g.polygon) for g in fmap.regions]

    def naive() -> None:
        for x, y in naive_pts:
            p = shapely.Point(x, y)
            for _label, poly in polys:
                if poly.contains(p):
                    break

    t_naive = best(naive, repeat=1) * n / args.naive

    agree = raster.labeller.label(sub) == exact.labeller.label(sub)
    rows = [
        ("local model (StraightRows)", t_local, 20.0),
        ("curved map, raster 1 cm (label)", t_raster, 5.0),
        ("curved map, raster 1 cm (build + label)", t_raster + t_build, 5.0),
        ("curved map, exact prepared shapely", t_exact, None),
        ("naive shapely per point", t_naive, None),
    ]
    print(f"{n / 1e6:g} M ground points per frame, one core (best of runs)")
    print(f"{'labeller':42s} {'M points/s':>11s} {'x naive':>9s}  target")
    for name, t, target in rows:
        rate = n / t / 1e6
        verdict = "" if target is None else f">= {target:g}  {'ok' if rate >= target else 'MISSED'}"
        print(f"{name:42s} {rate:11.1f} {t_naive / t:9.0f}  {verdict}")
    print(f"raster build (clip + fillPoly) per frame: {t_build * 1e3:.1f} ms")
    print(f"ground of a frame through the map's window (drawn once): {t_window * 1e3:.2f} ms")
    share = 100 * agree.mean()
    print(f"raster vs exact: {share:.3f} % of points agree (edge cells are labelled exactly)")


if __name__ == "__main__":
    main()
