"""`cli.py sac train ...` (online SAC: the model-free baseline, optionally warm-started on a
dataset as SAC+ODE, Appendix F.8) and `cli.py sac generate PATH ...` (the paper's dataset
generator: SAC trained on one track and dynamics, every episode logged to the store).

Flags of the form `--sac.FIELD` / `--train.FIELD` come from `SACConfig` / `TrainConfig`
(their field docstrings are the help); `--preset` picks the base config.
"""

from __future__ import annotations

import json
from pathlib import Path

PRESETS = ("paper", "smoke", "tiny")


def _configs(args):
    from pia.pipeline import flags
    from pia.sac import config as sac_config
    from pia.sac.train import TrainConfig

    base = {"paper": sac_config.PAPER, "smoke": sac_config.SMOKE, "tiny": sac_config.TINY}
    changes = flags.overrides(args)
    cfg = flags.apply(
        base[args.preset],
        {k.removeprefix("sac."): v for k, v in changes.items() if k.startswith("sac.")},
    )
    tcfg = flags.apply(
        TrainConfig(total_env_steps=args.steps, seed=args.seed),
        {k.removeprefix("train."): v for k, v in changes.items() if k.startswith("train.")},
    )
    return cfg, tcfg


def _make_env(args, num_envs: int, start: str | None = None, max_steps: int | None = None):
    import gymnasium as gym

    import pia  # noqa: F401  (registers pia/Racing-v0)

    if args.env != "racing":
        return gym.make_vec(args.env, num_envs=num_envs, vectorization_mode="sync")
    return gym.make_vec(
        "pia/Racing-v0",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        track=args.track,
        dynamics=args.dynamics,
        surface=args.surface,
        tracks_dir=args.tracks_dir,
        start=start or args.start,
        max_episode_steps=max_steps or args.max_episode_steps,
    )


def _jsonl_logger(path: Path):
    f = path.open("a")

    def log(row: dict) -> None:
        f.write(json.dumps(row, default=float) + "\n")
        f.flush()
        if row["kind"] in ("eval", "pretrain") or (row["kind"] == "train"):
            short = {k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}
            print(json.dumps(short), flush=True)

    return log


def run_train(args) -> int:
    import jax
    import numpy as np

    from pia.sac.train import Trainer

    cfg, tcfg = _configs(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = _jsonl_logger(out / "metrics.jsonl")
    env = _make_env(args, args.num_envs)
    eval_env = _make_env(args, args.eval_envs, start="line", max_steps=args.eval_max_steps)
    trainer = Trainer(env, cfg, tcfg, eval_env=eval_env if tcfg.eval_interval else None, log=log)
    ckpt = out / "checkpoint"
    if args.resume and ckpt.with_suffix(".json").exists():
        trainer.restore(ckpt)
        print(f"resumed at env step {trainer.env_steps}", flush=True)
    elif args.warm_start:
        from pia.sac.offline import pretrain_offline
        from pia.store import Dataset, TransitionSampler

        sampler = TransitionSampler(
            [Dataset.open(p) for p in args.warm_start], n_step=cfg.n_step, gamma=cfg.gamma
        )
        state = pretrain_offline(
            trainer.state, sampler.sample, args.warm_start_updates, cfg,
            np.random.default_rng(tcfg.seed + 1), log=log,
        )  # fmt: skip
        # Phase 2 starts from the pretrained networks, optimiser moments and alpha (our
        # choice; F.8 does not say) and does its own random start steps.
        trainer.state = state._replace(key=jax.random.fold_in(state.key, 1))
    trainer.run(ckpt)
    summary = {
        "env_steps": trainer.env_steps,
        "updates": int(trainer.state.update_step),
        "episodes": len(trainer.episodes),
        "last_evals": trainer.evals[-3:],
        "checkpoint": str(ckpt),
    }
    print(json.dumps(summary, default=float))
    return 0


def run_generate(args) -> int:
    from pia.sac.train import generate_dataset

    if args.env != "racing":
        raise SystemExit("sac generate writes racing datasets: use --env racing")
    cfg, tcfg = _configs(args)
    env = _make_env(args, args.num_envs)
    stats = generate_dataset(
        args.path, env, steps=tcfg.total_env_steps, seed=tcfg.seed, meta_source=args.source,
        track_id=args.track, cfg=cfg, utd_ratio=tcfg.utd_ratio,
        updates_per_call=tcfg.updates_per_call, checkpoint_path=args.checkpoint,
    )  # fmt: skip
    print(json.dumps(stats))
    return 0


def _common(p) -> None:
    from pia.pipeline import flags
    from pia.sac.config import SACConfig
    from pia.sac.train import TrainConfig

    p.add_argument("--env", default="racing", help="'racing' (pia/Racing-v0) or a gymnasium id")
    p.add_argument("--track", default="oval", help="racing: built-in name, paper code, CSV")
    p.add_argument("--dynamics", default="ode", help="racing: ode | ode_simplified | target")
    p.add_argument("--surface", default="optimal", help="racing: optimal | green | dusty")
    p.add_argument("--tracks-dir", default=None, help="racing: TUMFTM database folder")
    p.add_argument("--start", default="random", help="racing training start: random | line")
    p.add_argument("--max-episode-steps", type=int, default=None, help="racing time limit")
    p.add_argument("--num-envs", type=int, default=1, help="cars / env copies stepped together")
    p.add_argument("--steps", type=int, default=100_000, help="env-step budget (all envs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", choices=PRESETS, default="paper", help="base SACConfig")
    flags.add_flags(p, SACConfig, prefix="sac.")
    flags.add_flags(p, TrainConfig, prefix="train.")


def register(subparsers) -> None:
    p = subparsers.add_parser("sac", help="SAC: train the baseline, generate datasets")
    sub = p.add_subparsers(dest="sac_command", required=True)

    t = sub.add_parser("train", help="online SAC (optionally SAC+ODE warm start)")
    _common(t)
    t.add_argument("--out", required=True, help="run folder: checkpoint.{json,npz}, metrics")
    t.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint")
    t.add_argument("--eval-envs", type=int, default=1, help="episodes per evaluation")
    t.add_argument("--eval-max-steps", type=int, default=None, help="racing eval time limit")
    t.add_argument("--warm-start", nargs="*", default=None, help="datasets for SAC+ODE phase 1")
    t.add_argument("--warm-start-updates", type=int, default=50_000, help="F.8: 50k")
    t.set_defaults(func=run_train)

    g = sub.add_parser("generate", help="SAC from scratch, every episode logged to a dataset")
    _common(g)
    g.add_argument("path", help="dataset folder (created or appended to)")
    g.add_argument("--source", default="ode", help="source id recorded in the dataset meta")
    g.add_argument("--checkpoint", default=None, help="SAC checkpoint path (resumed if present)")
    g.set_defaults(func=run_generate)
