"""Benchmark: racing-env steps per second with full 125-channel observations.

Steps `RacingVectorEnv` (gymnasium API, autoreset on) driven by the reference driver, so the
cars stay on track and every step computes dynamics, gearbox, projection, 11 rays, 12
curvatures, 4 wheel containment tests, reward, laps and the observation. Prints env-steps/s
at batch 1, 64 and 1024, the share of one step spent in each part at batch 1024, and the
ratio of the batch-1024 rate to the target (issue 4: >= 50k env-steps/s at batch 1024).

    python bench/bench_env.py [--track stadium] [--tracks-dir DIR] [--dynamics ode]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from pia.env.driver import ReferenceDriver
from pia.env.vector import RacingVectorEnv

TARGET_STEPS_PER_S = 50_000.0


def env_rate(env: RacingVectorEnv, driver: ReferenceDriver, seconds: float) -> float:
    """Env-steps/s (cars x steps) over about `seconds` of driving, best of 3 blocks."""
    env.reset(seed=0)
    for _ in range(5):  # warm-up: leave the start line
        env.step(driver.act(env.core))
    best = np.inf
    for _ in range(3):
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / 3:
            env.step(driver.act(env.core))
            steps += 1
        best = min(best, (time.perf_counter() - t0) / steps)
    return env.num_envs / best


def breakdown(env: RacingVectorEnv, reps: int = 10) -> dict[str, float]:
    """Milliseconds per call of each part of a core step, at the env's batch size."""
    from pia.env import actions as act
    from pia.env import observation as ob

    core, st = env.core, env.core.state
    ctrl = act.to_control(st.held, st.gear)
    grip = core.grip()
    tel = st.tel
    xy = np.stack([tel.x_m, tel.y_m], -1)
    parts = {
        "dynamics.step": lambda: core.dynamics.step(st.dyn, ctrl, grip),
        "dynamics.telemetry": lambda: core.dynamics.telemetry(st.dyn, ctrl, grip),
        "track.project": lambda: core.track.project(xy, st.s_m),
        "track.ray_distances": lambda: core.track.ray_distances(
            xy, tel.yaw_rad, ob.RAY_ANGLES_RAD, ob.MAX_RAY_M
        ),
        "track.raceline_curvature_ahead": lambda: core.track.raceline_curvature_ahead(
            st.raceline_s_m, ob.CURVATURE_AHEAD_M
        ),
        "track.contains (4 wheels)": lambda: core.track.contains(
            np.repeat(xy[:, None], 4, axis=1), st.s_m
        ),
    }
    out = {}
    for name, fn in parts.items():
        fn()
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        out[name] = (time.perf_counter() - t0) / reps * 1e3
    a = np.zeros((core.n, 3))
    t0 = time.perf_counter()
    for _ in range(reps):
        env.step(a)
    out["whole env.step"] = (time.perf_counter() - t0) / reps * 1e3
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="oval")
    ap.add_argument("--tracks-dir", default=None)
    ap.add_argument("--dynamics", default="ode")
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    print(f"# bench_env: track {args.track}, dynamics {args.dynamics}, "
          f"{platform.processor() or platform.machine()}, numpy {np.__version__}")  # fmt: skip
    rates = {}
    for n in (1, 64, 1024):
        env = RacingVectorEnv(n, track=args.track, dynamics=args.dynamics,
                              tracks_dir=args.tracks_dir)  # fmt: skip
        driver = ReferenceDriver(env.core.track)
        rates[n] = env_rate(env, driver, args.seconds)
        print(f"batch {n:5d}: {rates[n]:12,.0f} env-steps/s")
    print(f"batch 1024 / batch 1: {rates[1024] / rates[1]:.1f}x")
    print(f"batch 1024 / target {TARGET_STEPS_PER_S:,.0f}: {rates[1024] / TARGET_STEPS_PER_S:.2f}")
    print("# ms per call at batch 1024")
    for name, ms in breakdown(env).items():
        print(f"  {name:32s} {ms:7.2f} ms")


if __name__ == "__main__":
    main()
