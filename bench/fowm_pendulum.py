"""Evidence: FOWM pretrained offline on the fixed Pendulum-v1 dataset of bench/iql_pendulum.py
(every episode of a 5000-step SAC run), then finetuned online as [F] `train_off2on.py` does:
collect one planner episode, then len(episode) updates on batches drawn half from the offline
dataset and half from the online buffer (balanced sampling, Algorithm 1); no updates while
an episode runs. Evaluation: the planner without exploration noise on 10 fixed start states,
after pretraining and every `--eval-every` online episodes.

    python bench/fowm_pendulum.py --offline-updates 2000 --episodes 10 --json out.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from iql_pendulum import DATA, EVAL_SEEDS, make_env, open_dataset  # noqa: E402
from pendulum_online import EpisodeBuffer  # noqa: E402

from pia.fowm import agent, config  # noqa: E402
from pia.store import SequenceSampler  # noqa: E402


def episode(state, cfg, seed: int, explore: bool):
    """One planner episode; returns the state and (obs (T+1, 3), action (T, 1), reward (T,))."""
    env = make_env()
    obs, _ = env.reset(seed=seed)
    mean = agent.initial_mean(cfg, 1, 1)
    obs_l, act_l, rew_l, first, done = [obs], [], [], True, False
    while not done:
        state, out = agent.act(state, cfg, obs[None], None, None, mean, [first], explore)
        a, mean = np.asarray(out.action[0]), np.asarray(out.mean)
        obs, r, term, trunc, _ = env.step(a)
        obs_l.append(obs)
        act_l.append(a)
        rew_l.append(float(r))
        first, done = False, term or trunc
    return state, (np.array(obs_l), np.array(act_l), np.array(rew_l))


def evaluate(state, cfg):
    rets = []
    for s in EVAL_SEEDS:
        state, ep = episode(state, cfg, s, explore=False)
        rets.append(float(ep[2].sum()))
    return state, rets


def updates(state, cfg, sample, n: int, per_call: int, rng):
    metrics = {}
    while n > 0:
        k = min(per_call, n)
        bs = [sample(rng) for _ in range(k)]
        stack = {key: np.stack([b[key] for b in bs]) for key in agent.BATCH_KEYS}
        state, metrics = agent.update_many(state, cfg, stack)
        n -= k
    return state, {k: float(v) for k, v in metrics.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", default=DATA)
    ap.add_argument("--preset", default="default", choices=sorted(config.PRESETS))
    ap.add_argument("--mlp-dim", type=int, default=128)
    ap.add_argument("--enc-dim", type=int, default=64)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--num-samples", type=int, default=256)
    ap.add_argument("--discount", type=float, default=0.99)
    ap.add_argument("--offline-updates", type=int, default=2000)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--eval-every", type=int, default=2)
    ap.add_argument("--per-call", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="")
    ap.add_argument("--png", default="", help="learning-curve figure (needs matplotlib)")
    args = ap.parse_args()
    cfg = config.preset(
        args.preset,
        mlp_dim=args.mlp_dim,
        enc_dim=args.enc_dim,
        batch_size=args.batch_size,
        num_samples=args.num_samples,
        discount=args.discount,
    )
    ds, returns = open_dataset(args.data)
    offline = SequenceSampler(ds, horizon=cfg.horizon)
    online = EpisodeBuffer(cfg.horizon)
    rng = np.random.default_rng(args.seed)
    state = agent.init(jax.random.PRNGKey(args.seed), cfg, 3, 1)
    t0 = time.perf_counter()
    log = {"config": cfg.to_dict(), "args": vars(args), "rows": []}
    log["dataset_return_mean"] = float(returns.mean())

    def record(row):
        row = {**row, "wall_s": round(time.perf_counter() - t0, 1)}
        log["rows"].append(row)
        print(json.dumps({k: v for k, v in row.items() if not k.startswith("fowm/")}), flush=True)

    def off_sample(r):
        return offline.sample(r, cfg.batch_size)

    state, m = updates(state, cfg, off_sample, args.offline_updates, args.per_call, rng)
    state, rets = evaluate(state, cfg)
    record(
        {
            "phase": "offline",
            "updates": args.offline_updates,
            "env_steps": 0,
            "eval/return_mean": float(np.mean(rets)),
            "eval/returns": rets,
            **m,
        }
    )

    half = cfg.batch_size // 2

    def mixed(r):  # balanced sampling: half offline, half online ([F] demo_schedule 0.5)
        a, b = offline.sample(r, half), online.sample(r, cfg.batch_size - half)
        return {k: np.concatenate([a[k], b[k]]) for k in agent.BATCH_KEYS}

    steps = 0
    for ep in range(1, args.episodes + 1):
        state, (obs, act, rew) = episode(state, cfg, args.seed * 1000 + ep, explore=True)
        online.add_episode(obs, act, rew, terminated=False)
        steps += len(rew)
        state, m = updates(state, cfg, mixed, len(rew), args.per_call, rng)
        row = {
            "phase": "online",
            "episode": ep,
            "env_steps": steps,
            "train/return": float(rew.sum()),
        }
        if ep % args.eval_every == 0 or ep == args.episodes:
            state, rets = evaluate(state, cfg)
            row.update({"eval/return_mean": float(np.mean(rets)), "eval/returns": rets})
        record({**row, **m})
    if args.json:
        Path(args.json).write_text(json.dumps(log, indent=2))
    if args.png:
        plot(log, args.png)


TDMPC2_REFERENCE = [(1000, -282), (2000, -134), (3000, -198), (4000, -99), (5000, -99), (6000, -98)]
"""pia.tdmpc2 on Pendulum-v1 from scratch (reference/tdmpc2.md, Evidence): (env steps, eval)."""


def plot(log: dict, path: str) -> None:
    """Eval return against online env steps (0 = after offline pretraining)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in log["rows"] if "eval/return_mean" in r]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = [r["env_steps"] for r in rows]
    ax.plot(
        steps,
        [r["eval/return_mean"] for r in rows],
        marker="o",
        label="FOWM, 10 starts (offline pretrain at 0, then online)",
    )
    ax.plot(
        steps,
        [float(np.mean(r["eval/returns"][:5])) for r in rows],
        marker="^",
        label="FOWM, the 5 starts of the TD-MPC2 evaluation",
    )
    ax.plot(
        *zip(*TDMPC2_REFERENCE, strict=True),
        marker="s",
        ls="--",
        label="pia.tdmpc2 from scratch, 5 starts (reference/tdmpc2.md)",
    )
    ax.axhline(log["dataset_return_mean"], color="k", ls=":", label="dataset mean")
    ax.set_xlabel("online env steps")
    ax.set_ylabel("eval return (deterministic planner)")
    ax.set_title("FOWM on Pendulum-v1")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
