"""Evidence: SAC (Table 15 values) on gymnasium Pendulum-v1 within a 20k env-step budget.

Target (issue 7): average deterministic evaluation return above -250 by 20,000 env steps.
Prints one line per evaluation and a summary; writes the curve as CSV.

    python bench/sac_pendulum.py --steps 20000 --seed 0 --csv out.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import time

import gymnasium as gym

from pia.sac.config import SACConfig
from pia.sac.train import TrainConfig, Trainer


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-interval", type=int, default=2000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--updates-per-call", type=int, default=1)
    p.add_argument("--csv", default="")
    args = p.parse_args()

    cfg = SACConfig()  # Table 15 exactly
    tcfg = TrainConfig(
        total_env_steps=args.steps,
        seed=args.seed,
        eval_interval=args.eval_interval,
        eval_episodes=args.eval_episodes,
        log_interval=2000,
        updates_per_call=args.updates_per_call,
    )
    env = gym.make_vec("Pendulum-v1", num_envs=1, vectorization_mode="sync")
    eval_env = gym.make_vec("Pendulum-v1", num_envs=args.eval_episodes, vectorization_mode="sync")
    t0 = time.perf_counter()

    def log(row: dict) -> None:
        if row["kind"] == "eval":
            print(
                f"steps {row['env_steps']:6d}  eval return {row['eval/return_mean']:8.1f} "
                f"(min {row['eval/return_min']:8.1f})  wall {time.perf_counter() - t0:6.0f} s",
                flush=True,
            )

    trainer = Trainer(env, cfg, tcfg, eval_env=eval_env, log=log)
    trainer.run()
    wall_s = time.perf_counter() - t0
    evals = trainer.evals
    first = next((e["env_steps"] for e in evals if e["eval/return_mean"] > -250), None)
    summary = {
        "final_eval_return": evals[-1]["eval/return_mean"],
        "best_eval_return": max(e["eval/return_mean"] for e in evals),
        "first_step_above_minus_250": first,
        "passed": evals[-1]["eval/return_mean"] > -250,
        "env_steps": trainer.env_steps,
        "updates": int(trainer.state.update_step),
        "wall_s": round(wall_s, 1),
        "seed": args.seed,
    }
    print(json.dumps(summary))
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["env_steps", "eval/return_mean", "eval/return_min"])
            w.writeheader()
            for e in evals:
                w.writerow({k: e[k] for k in w.fieldnames})


if __name__ == "__main__":
    main()
