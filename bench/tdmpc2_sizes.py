"""Plan latency and update rate of TD-MPC2 across model widths and MPPI populations: the
measurement behind the `cpu` preset (issue 14: plan within the 40 ms real-time budget of a
25 Hz control step on 2 cores, and an update rate that keeps pretraining within minutes).

Each candidate uses Table 18's proportions of elites (64/512) and policy trajectories
(24/512), the racing shapes (125 observations, 3 actions, 4 track + 2 source slots) and the
termination head. Plan: one car, median of `--repeats` calls after compilation. Update: batch
`--batch`, updates per second over `--updates` calls. Prints a table; `--json` writes it.

    python bench/tdmpc2_sizes.py --repeats 30 --updates 50
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import numpy as np

from pia.env.actions import ACT_DIM  # the racing env: [steer, throttle, brake]
from pia.env.observation import OBS_DIM  # its 125 ACGym channels
from pia.tdmpc2 import agent, config

WIDTHS = {"16/32/16": (16, 32, 16), "32/64/32": (32, 64, 32), "64/128/64": (64, 128, 64),
          "128/256/128": (128, 256, 128)}  # fmt: skip
POPULATIONS = {"256x4": (256, 4), "512x6": (512, 6)}


def candidate(widths: tuple[int, int, int], population: tuple[int, int], batch: int):
    (enc, mlp, latent), (n, iters) = widths, population
    return config.TDMPC2Config(
        enc_dim=enc, mlp_dim=mlp, latent_dim=latent, num_samples=n, iterations=iters,
        num_elites=max(1, round(n * 64 / 512)), num_pi_trajs=round(n * 24 / 512),
        batch_size=batch, episodic=True, num_tracks=4, num_sources=2,
    )  # fmt: skip


def measure(cfg: config.TDMPC2Config, repeats: int, updates: int) -> dict:
    state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    params = sum(x.size for x in jax.tree_util.tree_leaves(state.params))
    obs, ids = np.zeros((1, OBS_DIM), np.float32), np.zeros(1, np.int32)
    mean, first = agent.initial_mean(cfg, 1, ACT_DIM), np.zeros(1, bool)
    state, out = agent.act(state, cfg, obs, ids, ids, mean, first)  # compile
    jax.block_until_ready(out.action)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        state, out = agent.act(state, cfg, obs, ids, ids, mean, first)
        jax.block_until_ready(out.action)
        times.append(time.perf_counter() - t)
    rng, B, H = np.random.default_rng(0), cfg.batch_size, cfg.horizon
    batch = {
        "obs": rng.normal(size=(B, H + 1, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (B, H, ACT_DIM)).astype(np.float32),
        "reward": rng.normal(size=(B, H)).astype(np.float32),
        "terminated": np.zeros((B, H), np.float32),
        "track_id": np.zeros(B, np.int32),
        "source_id": np.zeros(B, np.int32),
    }
    state, info = agent.update(state, cfg, batch)  # compile
    jax.block_until_ready(info["train/wm_loss"])
    t = time.perf_counter()
    for _ in range(updates):
        state, info = agent.update(state, cfg, batch)
    jax.block_until_ready(info["train/wm_loss"])
    return {
        "params": int(params),
        "plan_ms": 1e3 * float(np.median(times)),
        "updates_per_s": updates / (time.perf_counter() - t),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--updates", type=int, default=50)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--widths", nargs="*", default=list(WIDTHS))
    ap.add_argument("--populations", nargs="*", default=list(POPULATIONS))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    print(f"{'enc/mlp/latent':>14} {'N x it':>7} {'params':>8} {'plan ms':>8} {'upd/s':>7}")
    for w in args.widths:
        for p in args.populations:
            r = measure(candidate(WIDTHS[w], POPULATIONS[p], args.batch), args.repeats,
                        args.updates)  # fmt: skip
            rows.append({"widths": w, "population": p, **r})
            print(f"{w:>14} {p:>7} {r['params']:>8} {r['plan_ms']:>8.1f} "
                  f"{r['updates_per_s']:>7.1f}", flush=True)  # fmt: skip
    if args.json:
        meta = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                "jax": jax.__version__, "batch": args.batch}  # fmt: skip
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
