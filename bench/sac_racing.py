"""Evidence: SAC learns to lap a short built-in track on the ODE environment (issue 7).

Trains SAC (Table 15 values; the env-step budget, number of cars and update-to-data ratio are
stated on the command line) on `pia/Racing-v0` with the full ODE, and evaluates a
deterministic policy every `--eval-interval` env steps: `--eval-cars` episodes run at once,
from the start line at rest (`--eval-start line`, the default; the episodes are then identical,
so one car suffices) or from seeded random points of the racing line (`--eval-start random`).
A car "completes a full lap" when it drives one track length without an incident
(distance_m >= length_m before a crash, a stall or the time limit); timed laps (lap_count:
from the line, each crossing after the start is one) are reported too.
Writes the learning curve as CSV and PNG (matplotlib, the optional `plot` extra).

    python bench/sac_racing.py --steps 300000 --out reference/figures/sac_racing
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time

import gymnasium as gym
import numpy as np

import pia  # noqa: F401  (registers pia/Racing-v0)
from pia import checkpoint
from pia.sac.config import SACConfig
from pia.sac.train import TrainConfig, Trainer


def _plot(rows: list[dict], episodes: list[dict], length_m: float, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    if episodes:
        x = np.array([e["env_steps"] for e in episodes])
        ax1.plot(x, [e["return"] for e in episodes], ".", ms=2, alpha=0.4, label="train episode")
    ax1.plot(
        [r["env_steps"] for r in rows],
        [r["eval/return_mean"] for r in rows],
        "o-",
        label="eval (deterministic, start line)",
    )
    ax1.set_ylabel("episode return")
    ax1.legend(loc="upper left", fontsize=8)
    xs = [r["env_steps"] for r in rows]
    ax2.plot(xs, [r["eval/lap_progress_total"] for r in rows], "o-", label="eval mean")
    ax2.plot(xs, [r["eval/max_laps_driven"] for r in rows], "s--", label="eval best car")
    if episodes:
        ax2.plot(
            x,
            [e.get("info/distance_m", 0.0) / length_m for e in episodes],
            ".",
            ms=2,
            alpha=0.4,
            label="train episode",
        )
    ax2.legend(loc="upper left", fontsize=8)
    ax2.axhline(1.0, color="k", lw=0.8, ls="--")
    ax2.set_ylabel("laps driven (distance / length)")
    ax2.set_xlabel("environment steps (all cars)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--track", default="oval")
    p.add_argument("--dynamics", default="ode")
    p.add_argument("--steps", type=int, default=300_000, help="env-step budget, all cars")
    p.add_argument("--num-envs", type=int, default=32)
    p.add_argument("--utd", type=float, default=0.25, help="gradient updates per transition")
    p.add_argument("--updates-per-call", type=int, default=8)
    p.add_argument("--max-episode-steps", type=int, default=5000)
    p.add_argument("--start", default="random", help="training start: random | line")
    p.add_argument("--eval-interval", type=int, default=50_000)
    p.add_argument("--eval-cars", type=int, default=1, help="eval episodes, run at once")
    p.add_argument("--eval-start", default="line", help="eval start: line | random")
    p.add_argument("--eval-max-steps", type=int, default=3500)
    p.add_argument("--max-wall-s", type=float, default=0.0)
    p.add_argument("--stop-at-lap", action="store_true", help="stop after the first eval lap")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="reference/figures/sac_racing")
    args = p.parse_args()

    cfg = SACConfig()
    tcfg = TrainConfig(
        total_env_steps=args.steps,
        utd_ratio=args.utd,
        updates_per_call=args.updates_per_call,
        seed=args.seed,
        eval_interval=args.eval_interval,
        eval_episodes=args.eval_cars,
        log_interval=5000,
        max_wall_s=args.max_wall_s,
    )
    kw = dict(vectorization_mode="vector_entry_point", track=args.track, dynamics=args.dynamics)
    env = gym.make_vec(
        "pia/Racing-v0",
        num_envs=args.num_envs,
        start=args.start,
        max_episode_steps=args.max_episode_steps,
        **kw,
    )
    eval_env = gym.make_vec(
        "pia/Racing-v0",
        num_envs=args.eval_cars,
        start=args.eval_start,
        max_episode_steps=args.eval_max_steps,
        **kw,
    )
    length_m = eval_env.core.length_m
    t0 = time.perf_counter()
    rows: list[dict] = []

    def log(row: dict) -> None:
        wall = time.perf_counter() - t0
        if row["kind"] == "eval":
            row["wall_s"] = wall
            row["eval/lap_progress_total"] = row.get("eval/distance_m_mean", 0.0) / length_m
            eps = trainer.last_eval_episodes
            row["eval/full_lap_fraction"] = float(
                np.mean([e.get("info/distance_m", 0.0) >= length_m for e in eps])
            )
            row["eval/max_laps_driven"] = max(e.get("info/distance_m", 0.0) for e in eps) / length_m
            row["per_car"] = [
                {
                    k: e.get(k)
                    for k in (
                        "info/distance_m",
                        "info/lap_count",
                        "info/best_lap_s",
                        "info/reason",
                        "length",
                    )
                }
                for e in eps
            ]
            rows.append(row)
            print(
                f"steps {row['env_steps']:7d} wall {wall:6.0f} s  eval return "
                f"{row['eval/return_mean']:8.1f}  laps {row.get('eval/lap_count_mean', 0):.0f}"
                f"  mean {row['eval/lap_progress_total']:.2f} L"
                f"  max {row['eval/max_laps_driven']:.2f} L"
                f"  full-lap cars {row['eval/full_lap_fraction']:.2f}  best lap "
                f"{row.get('eval/best_lap_s_mean', float('nan')):.2f} s",
                flush=True,
            )
        elif row["kind"] == "train":
            print(
                f"steps {row['env_steps']:7d} wall {wall:6.0f} s  updates {row['update_step']}"
                f"  q_loss {row['losses/q']:.3f}  alpha {row['train/alpha']:.4f}",
                flush=True,
            )

    trainer = Trainer(env, cfg, tcfg, eval_env=eval_env, log=log)
    trainer.run(
        stop_after_eval=(lambda r: r.get("eval/lap_count_mean", 0) >= 1)
        if args.stop_at_lap
        else None
    )
    wall_s = time.perf_counter() - t0
    first_lap = next((r for r in rows if r["eval/full_lap_fraction"] > 0), None)
    train_laps = [e for e in trainer.episodes if e.get("info/distance_m", 0) >= length_m]
    first_train_lap = train_laps[0]["env_steps"] if train_laps else None
    summary = {
        "track": args.track,
        "track_length_m": round(length_m, 1),
        "dynamics": args.dynamics,
        "env_steps": trainer.env_steps,
        "updates": int(trainer.state.update_step),
        "wall_s": round(wall_s, 1),
        "stopped": trainer.stopped,
        "first_eval_full_lap_env_steps": first_lap["env_steps"] if first_lap else None,
        "best_eval_full_lap_fraction": max((r["eval/full_lap_fraction"] for r in rows), default=0),
        "best_eval_laps_driven": max((r["eval/max_laps_driven"] for r in rows), default=0),
        "first_train_full_lap_env_steps": first_train_lap,
        "train_episodes": len(trainer.episodes),
        "train_episodes_with_a_full_lap": len(train_laps),
        "train_timed_laps": int(sum(e.get("info/lap_count", 0) for e in trainer.episodes)),
        "args": vars(args),
        "train_config": dataclasses.asdict(tcfg),
    }
    print(json.dumps(summary, default=str))
    with open(args.out + ".csv", "w", newline="") as f:
        keys = [
            "env_steps",
            "wall_s",
            "eval/return_mean",
            "eval/lap_count_mean",
            "eval/lap_progress_total",
            "eval/best_lap_s_mean",
            "eval/length_mean",
        ]
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in keys})
    summary["evals"] = rows
    with open(args.out + ".json", "w") as f:
        json.dump(summary, f, indent=2, default=str)
    # The final policy, for inspection and replays (agent state only; no replay buffer).
    checkpoint.save(
        args.out + "_agent",
        trainer.state,
        {
            "sac_config": cfg.to_dict(),
            "summary": {k: v for k, v in summary.items() if k != "evals"},
        },
    )
    title = (
        f"SAC on {args.track} ({args.dynamics}), {args.num_envs} cars, UTD {args.utd}, "
        f"seed {args.seed}; {trainer.env_steps} steps in {wall_s / 60:.0f} min"
    )
    _plot(rows, trainer.episodes, length_m, args.out + ".png", title)


if __name__ == "__main__":
    main()
