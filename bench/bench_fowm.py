"""Update throughput and plan latency of pia.fowm per preset, racing shapes (obs 125, A 3).

Updates/s: `update_many` over K pre-sampled random batches at the preset's batch size (the
first call, which compiles, is not timed), median of `--repeats` calls. Plan: one `act` for
one env (population N + 0.1 N, H, iterations and the lambda std-penalty of the preset),
median of `--plans` calls. Usage: python bench/bench_fowm.py [--presets tiny default paper]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

from pia.env.actions import ACT_DIM  # the racing env: [steer, throttle, brake]
from pia.env.observation import OBS_DIM  # its 125 ACGym channels
from pia.fowm import agent, config, model


def _batches(cfg: config.FOWMConfig, k: int, rng: np.random.Generator) -> dict:
    B, H = cfg.batch_size, cfg.horizon
    return {
        "obs": rng.normal(size=(k, B, H + 1, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (k, B, H, ACT_DIM)).astype(np.float32),
        "reward": rng.normal(size=(k, B, H)).astype(np.float32),
        "terminated": np.zeros((k, B, H), np.float32),
    }


def bench(name: str, k: int, repeats: int, plans: int) -> dict:
    cfg = config.preset(name)
    rng = np.random.default_rng(0)
    state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    batches = _batches(cfg, k, rng)
    state, m = agent.update_many(state, cfg, batches)  # compile
    jax.block_until_ready(m)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, m = agent.update_many(state, cfg, batches)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    obs = rng.normal(size=(1, OBS_DIM)).astype(np.float32)
    mean = agent.initial_mean(cfg, 1, ACT_DIM)
    state, out = agent.act(state, cfg, obs, None, None, mean, [True])  # compile
    plan_s = []
    for _ in range(plans):
        t0 = time.perf_counter()
        state, out = agent.act(state, cfg, obs, None, None, out.mean, [False])
        jax.block_until_ready(out.action)
        plan_s.append(time.perf_counter() - t0)
    return {
        "preset": name,
        "params": model.num_params(state.params),
        "batch": cfg.batch_size,
        "updates_per_call": k,
        "updates_per_s": round(k / float(np.median(times)), 2),
        "plan_ms": round(1e3 * float(np.median(plan_s)), 2),
        "population": cfg.population,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--presets", nargs="+", default=["tiny", "default", "paper"])
    ap.add_argument("--k", type=int, default=10, help="updates per jitted call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--plans", type=int, default=10)
    args = ap.parse_args()
    for name in args.presets:
        print(json.dumps(bench(name, args.k, args.repeats, args.plans)), flush=True)


if __name__ == "__main__":
    main()
