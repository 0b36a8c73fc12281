"""Throughput of the JAX SAC (Table 15 networks, float32, CPU): gradient updates per second
for K updates per jitted call, policy actions per second for N cars, and env steps per second
of the whole online loop (Pendulum-v1, and optionally the racing env).

    python bench/bench_sac.py [--racing] [--repeats 3]

Prints one line per figure and the ratios against K = 1; timings exclude compilation (a
warm-up call precedes each measurement) and take the best of `--repeats`. Also the matrix
products' FLOPs of one update and the rate they run at, against two dense layers of the
networks' width at the same batch in the same run (bench/flops.py): near 1, the update is
bound by its arithmetic.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from flops import matmul_flops, matmul_rate  # noqa: E402

from pia.env.actions import ACT_DIM  # noqa: E402  (the racing env: [steer, throttle, brake])
from pia.env.observation import OBS_DIM  # noqa: E402  (its 125 ACGym channels)
from pia.sac import agent  # noqa: E402
from pia.sac.config import SACConfig  # noqa: E402
from pia.sac.train import TrainConfig, Trainer  # noqa: E402


def _batches(rng: np.random.Generator, k: int, b: int) -> dict:
    return {
        "obs": rng.normal(size=(k, b, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (k, b, ACT_DIM)).astype(np.float32),
        "reward": rng.normal(size=(k, b)).astype(np.float32),
        "next_obs": rng.normal(size=(k, b, OBS_DIM)).astype(np.float32),
        "discount": np.full((k, b), 0.976, np.float32),
    }


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_updates(cfg: SACConfig, repeats: int, total: int = 256) -> dict[str, float]:
    rng = np.random.default_rng(0)
    out = {}
    for k in (1, 8, 32):
        state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
        stack = _batches(rng, k, cfg.batch_size)
        calls = total // k
        if k == 1:
            one = {n: v[0] for n, v in stack.items()}

            def step(s, one=one):
                return agent.update(s, cfg, one)[0]
        else:

            def step(s, stack=stack):
                return agent.update_many(s, cfg, stack)[0]

        jax.block_until_ready(step(state))  # compile

        def run(state=state, step=step, calls=calls):
            s = state
            for _ in range(calls):
                s = step(s)
            jax.block_until_ready(s)

        out[f"updates_per_s/K={k}"] = calls * k / _best(run, repeats)
        if k == 1:
            flops = matmul_flops(lambda s, b: agent.update(s, cfg, b), state, one)
            width = max(cfg.q_hidden)
            out["update_matmul_gflop"] = flops / 1e9
            out["update_matmul_gflop_per_s/K=1"] = out["updates_per_s/K=1"] * flops / 1e9
            dense = matmul_rate(cfg.batch_size, width) / 1e9
            out[f"dense_gflop_per_s/{cfg.batch_size}x{width}"] = dense
            out["ratio/update rate vs dense layers"] = out["update_matmul_gflop_per_s/K=1"] / dense
    return out


def bench_act(cfg: SACConfig, repeats: int, calls: int = 500) -> dict[str, float]:
    state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    out = {}
    for n in (1, 32):
        obs = np.zeros((n, OBS_DIM), np.float32)
        np.asarray(agent.act(state.policy_params, obs, state.key, cfg))

        def run(obs=obs):
            for _ in range(calls):
                np.asarray(agent.act(state.policy_params, obs, state.key, cfg))

        out[f"act_calls_per_s/N={n}"] = calls / _best(run, repeats)
    return out


def bench_loop(env_id: str, num_envs: int, steps: int, utd: float, k: int, **env_kw) -> float:
    """Env steps per second of `Trainer.run` after the random start steps (compile excluded)."""
    cfg = SACConfig(start_steps=num_envs * 4)
    mode = "vector_entry_point" if env_id.startswith("pia/") else "sync"
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode, **env_kw)
    warm = Trainer(
        env,
        cfg,
        TrainConfig(
            total_env_steps=cfg.start_steps + 64 * num_envs, utd_ratio=utd, updates_per_call=k
        ),
    )
    warm.run()  # compiles act and update for these shapes
    t = Trainer(env, cfg, TrainConfig(total_env_steps=steps, utd_ratio=utd, updates_per_call=k))
    t0 = time.perf_counter()
    t.run()
    return t.env_steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--racing", action="store_true", help="also time the loop on pia/Racing-v0")
    args = p.parse_args()
    cfg = SACConfig()
    res = {
        "machine": f"{platform.machine()} {jax.devices()[0].platform}, "
        f"{__import__('os').cpu_count()} cpus",
        "jax": jax.__version__,
    }
    res.update(bench_updates(cfg, args.repeats))
    res.update(bench_act(cfg, args.repeats))
    res["loop_env_steps_per_s/pendulum N=1 UTD=1 K=1"] = bench_loop("Pendulum-v1", 1, 3000, 1.0, 1)
    res["loop_env_steps_per_s/pendulum N=8 UTD=1 K=8"] = bench_loop("Pendulum-v1", 8, 3000, 1.0, 8)
    if args.racing:
        res["loop_env_steps_per_s/racing-oval N=32 UTD=0.25 K=8"] = bench_loop(
            "pia/Racing-v0", 32, 3200, 0.25, 8, track="oval", start="random"
        )
    base = res["updates_per_s/K=1"]
    for k in (8, 32):
        res[f"ratio/updates K={k} vs K=1"] = res[f"updates_per_s/K={k}"] / base
    for name, v in res.items():
        print(f"{name:55s} {v:10.1f}" if isinstance(v, float) else f"{name:55s} {v}")
    print(json.dumps({k: round(v, 2) if isinstance(v, float) else v for k, v in res.items()}))


if __name__ == "__main__":
    main()
