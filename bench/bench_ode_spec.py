"""Benchmark: the Appendix C ODE's spec (pia/dynamics/ode_spec.py) against its fast layer
(pia/dynamics/ode.py), car-steps per second at batch 1 and 4096 (issue 17).

One car-step is one 25 Hz period (two RK4 substeps, eight evaluations of f). Both layers step
the same random batch (bench_ode.random_batch); they alternate block by block, so their ratio
is comparable on a loaded machine even where the absolute rates are not. Prints wall-clock
and per-CPU-second rates (best of 3 blocks each, bench_ode.rate) and fast / spec.

    taskset -c 0 python bench/bench_ode_spec.py [--seconds 1.0] [--rounds 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ode import random_batch, rate  # noqa: E402

from pia.dynamics import ode, ode_spec  # noqa: E402

BATCHES = (1, 4096)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement, s")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds per batch size")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"# numpy {np.__version__}, python {platform.python_version()}, {platform.machine()}")
    print(f"# os.getloadavg() = {os.getloadavg()}, cores = {os.cpu_count()}")
    for n in BATCHES:
        x, u = random_batch(rng, n)
        best = {"fast": (0.0, 0.0), "spec": (0.0, 0.0)}
        for _ in range(args.rounds):
            for name, module in (("fast", ode), ("spec", ode_spec)):
                wall, cpu = rate(module.step, x, u, args.seconds)
                best[name] = (max(best[name][0], wall), max(best[name][1], cpu))
        for name in ("fast", "spec"):
            print(f"ode {name} batch {n:5d}: {best[name][0]:12,.0f} car-steps/s wall, "
                  f"{best[name][1]:12,.0f} per CPU-second")  # fmt: skip
        print(f"ode batch {n:5d}: fast / spec = {best['fast'][0] / best['spec'][0]:.2f}x wall, "
              f"{best['fast'][1] / best['spec'][1]:.2f}x CPU")  # fmt: skip


if __name__ == "__main__":
    main()
