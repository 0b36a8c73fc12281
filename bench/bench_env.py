"""Benchmark: racing-env steps per second with full 125-channel observations.

Single car (issue 17): one car through `gymnasium.make("pia/Racing-v0")`, on the default
fast layer and on the spec (`queries="reference"`), against gymnasium's `Pendulum-v1` in
the same run, blocks interleaved so all see the same machine load; only `env.step` is
timed (the reference driver's actions and Pendulum's constant action are chosen outside
the clock). Prints the rates and their ratios (target: within 20x of Pendulum-v1).

Batched: steps `RacingVectorEnv` (gymnasium API, autoreset on) driven by the reference
driver, so the cars stay on track and every step computes dynamics, gearbox, projection, 11
rays, 12 curvatures, 4 wheel containment tests, reward, laps and the observation. Prints
env-steps/s at batch 1, 64 and 1024, the share of one step spent in each part at batch
1024, and the ratio of the batch-1024 rate to the target (issue 4: >= 50k env-steps/s at
batch 1024).

    python bench/bench_env.py [--track stadium] [--tracks-dir DIR] [--dynamics ode]
                              [--seconds 2] [--single-only]
"""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium
import numpy as np

import pia  # noqa: F401  (registers pia/Racing-v0)
from pia.env.driver import ReferenceDriver
from pia.env.vector import RacingVectorEnv

TARGET_STEPS_PER_S = 50_000.0
SINGLE_TARGET_RATIO = 20.0
"""Issue 17: one car's gymnasium step within 20x of Pendulum-v1's, in the same run."""


def _timed_steps(env, action_fn, seconds: float) -> float:
    """Seconds per `env.step` over about `seconds` of stepping (the clock runs only inside
    step; `action_fn()` and resets after an episode end are outside it)."""
    spent, steps, t_end = 0.0, 0, time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        a = action_fn()
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        spent += time.perf_counter() - t0
        steps += 1
        if term or trunc:
            env.reset()
    return spent / steps


def single_env_rates(track, dynamics, tracks_dir, seconds: float) -> dict[str, float]:
    """Env-steps/s of gymnasium.make("pia/Racing-v0") with one car and full observations
    on the default fast layer ('fused': pia/env/fused_step.py for the ODE, else the fused
    track queries) and on the spec ('reference', queries="reference"), and of Pendulum-v1:
    best of 3 interleaved blocks each."""
    envs = {
        q: gymnasium.make(
            "pia/Racing-v0", track=track, dynamics=dynamics, tracks_dir=tracks_dir, queries=q
        )  # fmt: skip
        for q in ("auto", "reference")
    }
    pendulum = gymnasium.make("Pendulum-v1")
    pendulum.reset(seed=0)
    torque = np.zeros(1, dtype=np.float32)
    actors = {}
    for q, env in envs.items():
        core = env.unwrapped.core
        driver = ReferenceDriver(core.track)
        env.reset(seed=0)
        actors[q] = (lambda d, c: lambda: d.act(c)[0])(driver, core)
        for _ in range(5):  # warm-up: leave the start line, first calls of every kernel
            env.step(actors[q]())
    best = {"fused": np.inf, "reference": np.inf, "pendulum": np.inf}
    for _ in range(3):
        for q, env in envs.items():
            name = "fused" if q == "auto" else q
            best[name] = min(best[name], _timed_steps(env, actors[q], seconds / 9))
        best["pendulum"] = min(best["pendulum"], _timed_steps(pendulum, lambda: torque,
                                                              seconds / 9))  # fmt: skip
    return {k: 1.0 / v for k, v in best.items()}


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
    if getattr(core.dynamics, "jax_min_batch", None) is not None:  # OdeDynamics: JAX at 1024
        numpy_ode = type(core.dynamics)(core.dynamics.params)
        numpy_ode.jax_min_batch = None
        parts["dynamics.step, NumPy kernel"] = lambda: numpy_ode.step(st.dyn, ctrl, grip)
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
    ap.add_argument("--single-only", action="store_true", help="only the single-car figures")
    args = ap.parse_args()
    print(f"# bench_env: track {args.track}, dynamics {args.dynamics}, "
          f"{platform.processor() or platform.machine()}, numpy {np.__version__}")  # fmt: skip
    rate = single_env_rates(args.track, args.dynamics, args.tracks_dir, args.seconds)
    print(f"single car, gymnasium.make('pia/Racing-v0'):   {rate['fused']:10,.0f} env-steps/s")
    print(f"  the same on the spec (queries='reference'): {rate['reference']:10,.0f} env-steps/s"
          f"  (fast layer {rate['fused'] / rate['reference']:.1f}x)")  # fmt: skip
    print(f"Pendulum-v1, same run:                        {rate['pendulum']:10,.0f} env-steps/s")
    ratio = rate["pendulum"] / rate["fused"]
    print(f"Pendulum-v1 / racing: {ratio:.1f}x (target <= {SINGLE_TARGET_RATIO:.0f}x)")
    if args.single_only:
        return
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
