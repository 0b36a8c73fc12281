"""Benchmark of the per-step track queries the environment makes for N cars: projection
(with the previous s as hint), 11 border rays (-90..+90 deg, 200 m cap) and 12 look-ahead
curvatures (0..275 m), plus the build time of tracks. Prints figures and cars/s.

    python bench/bench_track.py [--cars 100000] [--track alder] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pia.track import load_track

RAY_ANGLES_RAD = np.deg2rad(np.linspace(-90.0, 90.0, 11))
LOOKAHEAD_M = np.arange(12) * 25.0


def cars_on_track(track, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random cars inside the borders: positions (N, 2), yaw (N,), centerline s (N,)."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.0, track.length_m, n)
    wl, wr = track.widths_at(s)
    d = rng.uniform(-wr + 1.0, wl - 1.0)
    h = track.heading_at(s)
    xy = track.centerline.point_at(s) + d[:, None] * np.stack([-np.sin(h), np.cos(h)], 1)
    yaw = h + rng.normal(0.0, 0.15, n)
    return xy, yaw, s


def step_queries(track, xy, yaw, s_hint):
    proj = track.project(xy, s_hint)
    rays = track.ray_distances(xy, yaw, RAY_ANGLES_RAD, 200.0, s_hint_m=proj.s_m)
    curv = track.raceline_curvature_ahead(proj.raceline_s_m, LOOKAHEAD_M)
    return proj, rays, curv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cars", type=int, default=100_000)
    parser.add_argument("--track", default="alder")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    t0 = time.perf_counter()
    track = load_track(args.track)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    _ = track.grid, track.corridor
    t_grid = time.perf_counter() - t0
    print(
        f"track {track.name}: {track.length_m:.0f} m, build {t_build:.2f} s "
        f"(centerline + racing line), clearance grid {t_grid:.2f} s "
        f"{track.grid.clearance_m.shape}"
    )

    xy, yaw, s = cars_on_track(track, args.cars)
    hint = s + 0.3  # previous step's s is close to, not equal to, the new s
    step_queries(track, xy, yaw, hint)  # compile at this batch size
    parts = {"project": [], "rays": [], "curvature": []}
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        proj = track.project(xy, hint)
        t1 = time.perf_counter()
        track.ray_distances(xy, yaw, RAY_ANGLES_RAD, 200.0, s_hint_m=proj.s_m)
        t2 = time.perf_counter()
        track.raceline_curvature_ahead(proj.raceline_s_m, LOOKAHEAD_M)
        t3 = time.perf_counter()
        parts["project"].append(t1 - t0)
        parts["rays"].append(t2 - t1)
        parts["curvature"].append(t3 - t2)
    best = {k: min(v) for k, v in parts.items()}
    total = sum(best.values())
    for k, v in best.items():
        print(f"  {k:10s} {v * 1e3:8.1f} ms  ({args.cars / v:,.0f} cars/s)")
    print(
        f"  total      {total * 1e3:8.1f} ms  -> {args.cars / total:,.0f} cars/s "
        f"(target 100,000; ratio {args.cars / total / 1e5:.2f})"
    )
    for n in (1, 16):
        t0 = time.perf_counter()
        reps = 200
        step_queries(track, xy[:n], yaw[:n], hint[:n])
        for _ in range(reps):
            step_queries(track, xy[:n], yaw[:n], hint[:n])
        dt = (time.perf_counter() - t0) / reps
        print(f"  N={n:<3d} one step {dt * 1e6:8.1f} us")


if __name__ == "__main__":
    main()
