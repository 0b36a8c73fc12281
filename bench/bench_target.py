"""Benchmark: target-simulator steps per second, both backends, single car and batched.

Times `TargetDynamics.step` (one 40 ms control period = 8 substeps of 5 ms) and
`telemetry` under random drivable controls. Prints ms per step, the real-time factor of a
single car and env-steps/s at batch 1, 64 and 1024, and the ratios to the issue-5 targets:
single car >= 200x real time, batch 1024 >= 20k env-steps/s.

    python bench/bench_target.py [--seconds 2.0]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from pia.dynamics.protocol import CONTROL_DT_S
from pia.dynamics.target import TargetDynamics

TARGET_REALTIME = 200.0
TARGET_BATCH_RATE = 20_000.0


def step_time(dyn: TargetDynamics, n: int, seconds: float, telemetry: bool) -> float:
    """Best seconds per step (and telemetry, if asked) over 15 blocks of ~seconds/15: the
    minimum filters out the time slices other processes take on a shared machine."""
    rng = np.random.default_rng(0)
    z = np.zeros(n)
    state = dyn.initial_state(z, z, z, rng.uniform(5.0, 60.0, n))
    u = np.stack([rng.uniform(-1, 1, n), rng.uniform(0, 1, n), np.zeros(n), np.full(n, 3.0)], 1)
    for _ in range(3):  # warm-up (jit compile for this batch shape)
        state = dyn.step(state, u, 1.0)
    best = np.inf
    for _ in range(15):
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / 15:
            state = dyn.step(state, u, 1.0)
            if telemetry:
                dyn.telemetry(state, u, 1.0)
            steps += 1
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="timing per configuration, s")
    args = ap.parse_args()
    print(f"# bench_target  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"# {platform.platform()}  python {platform.python_version()}  cpus {os.cpu_count()}")
    print(f"# load average {os.getloadavg()[0]:.1f} (timings are pessimistic when loaded)")
    print("| backend | batch | telemetry | ms/step | real-time x (per car) | env-steps/s |")
    print("|---|---|---|---|---|---|")
    results = {}
    for backend in ("numpy", "jax"):
        dyn = TargetDynamics(backend=backend)
        for n in (1, 64, 1024):
            for tel in (False, True):
                dt = step_time(dyn, n, args.seconds, tel)
                results[backend, n, tel] = dt
                print(
                    f"| {backend} | {n} | {'yes' if tel else 'no'} | {dt * 1e3:.3f} | "
                    f"{CONTROL_DT_S / dt:.0f} | {n / dt:,.0f} |"
                )
    single = CONTROL_DT_S / results["jax", 1, True]
    batch = 1024 / min(results["jax", 1024, True], results["numpy", 1024, True])
    print(
        f"\nsingle car (jax, with telemetry): {single:.0f}x real time; ratio to target "
        f"{single / TARGET_REALTIME:.2f} (target {TARGET_REALTIME:.0f}x)"
    )
    print(
        f"batch 1024 (best backend, with telemetry): {batch:,.0f} env-steps/s; ratio to "
        f"target {batch / TARGET_BATCH_RATE:.2f} (target {TARGET_BATCH_RATE:,.0f})"
    )
    jax_vs_np = results["numpy", 1, False] / results["jax", 1, False]
    print(f"jax / numpy speed-up at batch 1 (step only): {jax_vs_np:.1f}x")


if __name__ == "__main__":
    main()
