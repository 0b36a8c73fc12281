"""Benchmark: ODE car-steps per second (one step = one 25 Hz period, two RK4 substeps).

Prints, for the full and the simplified ODE, car-steps/s at batch 1, 64 and 4096, and the
ratio of the batch-4096 rate to a per-car Python loop (the same `step` called car by car);
then the env's dynamics (`OdeDynamics.step`: NumPy below JAX_MIN_BATCH cars, the jitted JAX
transcription from there) at the same batches, and its ratio to the NumPy step in this run.
Target (issue 2, issue 17): >= 1M car-steps/s at batch 4096 on a 2-core machine.

    python bench/bench_ode.py [--seconds 1.0] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from pia.dynamics import ode, ode_simplified
from pia.dynamics.ode import OdeDynamics


def random_batch(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """States near racing conditions and random controls, (n, 6) and (n, 4)."""
    x = np.zeros((n, 6))
    x[:, 0:2] = rng.uniform(-100.0, 100.0, (n, 2))
    x[:, 2] = rng.uniform(-np.pi, np.pi, n)
    x[:, 3] = rng.uniform(0.0, 70.0, n)
    x[:, 4] = rng.normal(0.0, 1.0, n)
    x[:, 5] = rng.normal(0.0, 0.3, n)
    u = np.stack(
        [
            rng.uniform(-4.0, 4.0, n),
            rng.uniform(0.0, 1.0, n),
            rng.uniform(0.0, 1.0, n) * (rng.uniform(size=n) < 0.3),
            rng.integers(1, 7, n).astype(np.float64),
        ],
        axis=-1,
    )
    return x, u


def rate(fn, x: np.ndarray, u: np.ndarray, seconds: float) -> tuple[float, float]:
    """Car-steps per second of repeated fn(x, u): (wall-clock, process CPU time), best of 3
    blocks of about seconds / 3. On a shared, loaded machine the CPU-time rate is the fairer
    figure (it excludes time spent waiting for a core); both are printed."""
    fn(x, u)
    reps = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(reps):
            fn(x, u)
        if time.perf_counter() - t0 > seconds / 3:
            break
        reps *= 2
    best_wall = best_cpu = float("inf")
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(reps):
            fn(x, u)
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    n = reps * x.shape[0]
    return n / best_wall, n / max(best_cpu, 1e-9)


def per_car_loop(step):
    def loop(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.stack([step(x[i], u[i]) for i in range(x.shape[0])])

    return loop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement, s")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"# numpy {np.__version__}, python {platform.python_version()}, {platform.machine()}")
    print(f"# os.getloadavg() = {os.getloadavg()}, cores = {os.cpu_count()}")
    rates_of = {}
    for name, module in (("ode", ode), ("ode_simplified", ode_simplified)):
        rates = {}
        for n in (1, 64, 4096):
            x, u = random_batch(rng, n)
            rates[n] = rate(module.step, x, u, args.seconds)
            print(f"{name:15s} batch {n:5d}: {rates[n][0]:12,.0f} car-steps/s wall, "
                  f"{rates[n][1]:12,.0f} per CPU-second")  # fmt: skip
        x, u = random_batch(rng, 256)
        loop = rate(per_car_loop(module.step), x, u, args.seconds)
        print(f"{name:15s} per-car loop: {loop[0]:12,.0f} car-steps/s wall, "
              f"{loop[1]:12,.0f} per CPU-second")  # fmt: skip
        print(f"{name:15s} batch 4096 / per-car loop: {rates[4096][0] / loop[0]:8.1f}x wall, "
              f"{rates[4096][1] / loop[1]:8.1f}x CPU")  # fmt: skip
        verdict = "meets" if max(rates[4096]) >= 1e6 else "MISSES"
        print(f"{name:15s} batch 4096 {verdict} the 1M car-steps/s target (best of wall/CPU)")
        rates_of[name] = rates
    dyn, dyn_rates = OdeDynamics(), {}
    for n in (1, 64, 4096):
        x, u = random_batch(rng, n)
        grip = np.ones(n)
        r = dyn_rates[n] = rate(lambda x, u, g=grip: dyn.step(x, u, g), x, u, args.seconds)
        print(f"{'OdeDynamics':15s} batch {n:5d}: {r[0]:12,.0f} car-steps/s wall, "
              f"{r[1]:12,.0f} per CPU-second; {r[0] / rates_of['ode'][n][0]:.2f}x the NumPy step "
              f"(wall){' [JAX]' if n >= ode.JAX_MIN_BATCH else ''}")  # fmt: skip
    verdict = "meets" if dyn_rates[4096][0] >= 1e6 else "MISSES"
    print(f"{'OdeDynamics':15s} batch 4096 {verdict} the 1M car-steps/s target (wall)")


if __name__ == "__main__":
    main()
