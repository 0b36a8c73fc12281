"""Evidence: TD-MPC2 learns Pendulum-v1 online within a fixed step budget.

Prints and logs (JSONL) every episode and evaluation, then a summary comparing the final
deterministic-planner return with uniform random actions on the same evaluation seeds.
Usage: python bench/tdmpc2_pendulum.py --steps 10000 --log /tmp/tdmpc2_pendulum.jsonl
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
from pendulum_online import OnlineConfig, run_episode, run_online

from pia.tdmpc2 import config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="small", choices=sorted(config.PRESETS))
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--seed-steps", type=int, default=1_000)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--discount", type=float, default=0.99)
    ap.add_argument("--eval-every", type=int, default=2_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--enc-dim", type=int, default=64)
    ap.add_argument("--mlp-dim", type=int, default=128)
    ap.add_argument("--latent-dim", type=int, default=64)
    ap.add_argument("--num-samples", type=int, default=256)
    ap.add_argument("--num-elites", type=int, default=32)
    ap.add_argument("--uncertainty", default="tdmpc2", choices=["tdmpc2", "fowm", "none"])
    ap.add_argument("--log", default="/tmp/tdmpc2_pendulum.jsonl")
    args = ap.parse_args()
    cfg = config.preset(
        args.preset,
        batch_size=args.batch_size,
        discount=args.discount,
        enc_dim=args.enc_dim,
        mlp_dim=args.mlp_dim,
        latent_dim=args.latent_dim,
        num_samples=args.num_samples,
        num_elites=args.num_elites,
        uncertainty=args.uncertainty,
    )
    ocfg = OnlineConfig(
        total_steps=args.steps,
        seed_steps=args.seed_steps,
        eval_every=args.eval_every,
        eval_episodes=5,
        seed=args.seed,
    )

    def make_env():
        return gym.make("Pendulum-v1")

    rng = np.random.default_rng(args.seed + 1)
    env = make_env()
    random_returns = [
        float(np.sum(run_episode(env, None, cfg, 10_000 + i, True, rng)[1][2])) for i in range(5)
    ]
    with open(args.log, "w") as f:

        def log(record: dict) -> None:
            f.write(json.dumps(record) + "\n")
            f.flush()
            keys = ("step", "train/return", "eval/return_mean", "time/total_s")
            print({k: record[k] for k in keys if k in record}, flush=True)

        log({"config": cfg.to_dict(), "online": ocfg.__dict__, "random_returns": random_returns})
        t0 = time.time()
        _, history = run_online(make_env, cfg, ocfg, log)
        summary = {
            "summary": True,
            "steps": args.steps,
            "wall_s": time.time() - t0,
            "random_return_mean": float(np.mean(random_returns)),
            "final_eval_return_mean": history[-1]["eval/return_mean"],
            "best_eval_return_mean": max(h["eval/return_mean"] for h in history),
        }
        log(summary)
        print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
