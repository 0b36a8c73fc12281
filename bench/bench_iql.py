"""Update throughput of pia.iql per preset, racing shapes (obs 125, A 3): `update_many` over
K pre-sampled random 1-step batches at the preset's batch size (the compiling call is not
timed), median of `--repeats` calls. Usage: python bench/bench_iql.py [--presets tiny paper]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

from pia.env.actions import ACT_DIM  # the racing env: [steer, throttle, brake]
from pia.env.observation import OBS_DIM  # its 125 ACGym channels
from pia.iql import agent, config, nets


def bench(name: str, k: int, repeats: int) -> dict:
    cfg = config.preset(name)
    rng = np.random.default_rng(0)
    B = cfg.batch_size
    batches = {
        "obs": rng.normal(size=(k, B, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (k, B, ACT_DIM)).astype(np.float32),
        "reward": rng.normal(size=(k, B)).astype(np.float32),
        "next_obs": rng.normal(size=(k, B, OBS_DIM)).astype(np.float32),
        "discount": np.full((k, B), cfg.gamma, np.float32),
    }
    state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    state, m = agent.update_many(state, cfg, batches)  # compile
    jax.block_until_ready(m)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, m = agent.update_many(state, cfg, batches)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    n = nets.num_params((state.actor, state.critic, state.value))
    return {
        "preset": name,
        "params": n,
        "batch": B,
        "updates_per_call": k,
        "updates_per_s": round(k / float(np.median(times)), 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--presets", nargs="+", default=["tiny", "paper"])
    ap.add_argument("--k", type=int, default=100, help="updates per jitted call")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    for name in args.presets:
        print(json.dumps(bench(name, args.k, args.repeats)), flush=True)


if __name__ == "__main__":
    main()
