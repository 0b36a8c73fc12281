"""Evidence: IQL (Table 16 values, gamma 0.99 for 200-step episodes) trained offline on a fixed
Pendulum-v1 dataset beats the dataset's behaviour policy.

The dataset is made like the paper's AC datasets (Sec. 4.1): every episode of a SAC run
trained from scratch (Table 15 values, 2000 random start steps), logged through pia.collect's
recorder into a pia.store dataset, actions rescaled to [-1, 1]. It is built once (--data) and
reused by bench/fowm_pendulum.py. IQL then learns from it alone (1-step TransitionSampler) and
is evaluated with its deterministic mean action on 10 fixed start states.

    python bench/iql_pendulum.py --seeds 0 1 2 --updates 20000 --json out.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import jax
import numpy as np

DATA = "/tmp/pia_pendulum_sac5k"
EVAL_SEEDS = [10_000 + i for i in range(10)]


def make_env() -> gym.Env:
    """Pendulum-v1 with actions rescaled to [-1, 1] (the agents' action convention)."""
    return gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0)


def make_dataset(path: str | Path, sac_steps: int = 5000, seed: int = 0) -> dict:
    """Log every episode of a SAC run of `sac_steps` env steps to a dataset at `path`."""
    from pia.collect import EpisodeRecorder
    from pia.sac.config import SACConfig
    from pia.sac.train import TrainConfig, Trainer
    from pia.store import DatasetMeta, DatasetWriter

    env = gym.vector.SyncVectorEnv([make_env])
    cfg = SACConfig()
    tcfg = TrainConfig(total_env_steps=sac_steps, seed=seed)
    meta = DatasetMeta(
        obs_layout="gym-pendulum-v1",
        obs_dim=3,
        act_dim=1,
        action_semantics="pendulum-torque-in-[-1,1]",
        track_id="pendulum",
        source_id="gym",
        policy="sac",
        seed=seed,
        extra={"sac_steps": sac_steps, "sac_config": cfg.to_dict()},
    )
    with DatasetWriter(path, meta) as writer:
        recorder = EpisodeRecorder(writer, 1)
        trainer = Trainer(env, cfg, tcfg, recorder=recorder)
        trainer.run()
    returns = [e["return"] for e in trainer.episodes]
    return {"episodes": len(returns), "return_mean": float(np.mean(returns)), "returns": returns}


def open_dataset(path: str | Path, sac_steps: int = 5000):
    """The dataset at `path`, built first if absent; returns (Dataset, per-episode returns)."""
    from pia.store import Dataset

    if not (Path(path) / "manifest.json").exists():
        info = make_dataset(path, sac_steps)
        print(f"built {path}: {info['episodes']} episodes, mean return {info['return_mean']:.1f}")
    ds = Dataset.open(path)
    return ds, np.asarray(ds.returns(), np.float64)


def evaluate(policy, seeds=EVAL_SEEDS) -> list[float]:
    """Returns of deterministic episodes from fixed start states; policy(obs (1, 3)) -> (1, 1)."""
    env = make_env()
    out = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        done, total = False, 0.0
        while not done:
            obs, r, term, trunc, _ = env.step(np.asarray(policy(obs[None]))[0])
            total += float(r)
            done = term or trunc
        out.append(total)
    return out


def train_iql(ds, seed: int, updates: int, per_call: int, eval_every: int, gamma: float):
    from pia.iql import agent
    from pia.iql.config import preset
    from pia.store import TransitionSampler

    cfg = preset("default", gamma=gamma, num_updates=updates)
    sampler = TransitionSampler(ds, n_step=1, gamma=cfg.gamma)
    rng = np.random.default_rng(seed)
    state = agent.init(jax.random.PRNGKey(seed), cfg, 3, 1)
    curve, done, t0 = [], 0, time.perf_counter()
    while done < updates:
        k = min(per_call, updates - done)
        batches = [sampler.sample(rng, cfg.batch_size) for _ in range(k)]
        stack = {n: np.stack([b[n] for b in batches]) for n in agent.BATCH_KEYS}
        state, metrics = agent.update_many(state, cfg, stack)
        done += k
        if done % eval_every == 0 or done == updates:
            holder = {"s": state}

            def policy(obs, holder=holder):
                holder["s"], a = agent.act(holder["s"], cfg, obs, deterministic=True)
                return a

            rets = evaluate(policy)
            row = {
                "seed": seed,
                "updates": done,
                "eval/return_mean": float(np.mean(rets)),
                "eval/return_min": float(np.min(rets)),
                "wall_s": round(time.perf_counter() - t0, 1),
                **{k: float(v) for k, v in metrics.items()},
            }
            curve.append(row)
            print(
                json.dumps({k: row[k] for k in ("seed", "updates", "eval/return_mean", "wall_s")})
            )
    return curve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", default=DATA)
    ap.add_argument("--sac-steps", type=int, default=5000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--updates", type=int, default=20_000)
    ap.add_argument("--per-call", type=int, default=250)
    ap.add_argument("--eval-every", type=int, default=2500)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--json", default="")
    ap.add_argument("--png", default="", help="learning-curve figure (needs matplotlib)")
    args = ap.parse_args()
    ds, returns = open_dataset(args.data, args.sac_steps)
    summary = {
        "dataset": {
            "path": args.data,
            "episodes": len(returns),
            "transitions": int(ds.num_transitions),
            "behaviour_return_mean": float(returns.mean()),
            "last10_return_mean": float(returns[-10:].mean()),
            "best_episode_return": float(returns.max()),
        },
        "curves": {},
    }
    print(json.dumps(summary["dataset"]))
    for seed in args.seeds:
        curve = train_iql(ds, seed, args.updates, args.per_call, args.eval_every, args.gamma)
        summary["curves"][str(seed)] = curve
    finals = [c[-1]["eval/return_mean"] for c in summary["curves"].values()]
    summary["final_return_mean_over_seeds"] = float(np.mean(finals))
    summary["beats_behaviour"] = bool(min(finals) > summary["dataset"]["behaviour_return_mean"])
    print(json.dumps({k: v for k, v in summary.items() if k != "curves"}, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    if args.png:
        plot(summary, args.png)


def plot(summary: dict, path: str) -> None:
    """Eval return against updates per seed, with the dataset's returns as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for seed, curve in summary["curves"].items():
        ax.plot(
            [r["updates"] for r in curve],
            [r["eval/return_mean"] for r in curve],
            marker="o",
            label=f"IQL seed {seed}",
        )
    d = summary["dataset"]
    ax.axhline(d["behaviour_return_mean"], color="k", ls="--", label="dataset mean (behaviour)")
    ax.axhline(d["last10_return_mean"], color="grey", ls=":", label="dataset, last 10 episodes")
    ax.set_xlabel("offline updates")
    ax.set_ylabel("eval return (10 fixed starts)")
    ax.set_title("IQL offline on a Pendulum-v1 SAC-log dataset")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
