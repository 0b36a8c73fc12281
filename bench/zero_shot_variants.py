"""Evidence tool (issue 14): a pretrained run's zero-shot finetuning episode, driven again
under another planning horizon or in another dynamics, without any update.

Loads RUN/checkpoints/pretrained (checked against RUN's configuration, as finetuning does),
then drives finetuning episode K (its seed and start, `finetune.episode_seed`) with the
planner, exploration on, as `cli.py finetune` does for its first episode, for each horizon
of --horizons (the model was trained with the run's own H: a longer one rolls the latent
dynamics further than training did) and, with --dynamics, in that simulator instead of the
run's (e.g. `ode`: the dynamics of part of the offline data, which separates "the agent did
not learn the start" from "the start does not transfer to the target simulator"). One JSON
line per episode: distance, reason, laps, steps.

    python bench/zero_shot_variants.py runs/mini-s2 --horizons 3 6 10
    python bench/zero_shot_variants.py runs/mini-s2 --dynamics ode
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from pia.pipeline import finetune as ft
from pia.pipeline.methods import planner_agent
from pia.pipeline.pretrain import load_agent
from pia.pipeline.rundir import RunDir


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--horizons", type=int, nargs="+", default=None,
                    help="planning horizons (default: the run's own)")  # fmt: skip
    ap.add_argument("--dynamics", default=None, help="drive in this simulator (default: the run's)")
    ap.add_argument("--episode", type=int, default=0, help="finetuning episode K (0-based)")
    args = ap.parse_args(argv)
    run = RunDir(args.run)
    cfg = run.load_config()
    state, tcfg, _ = load_agent(run.checkpoints / "pretrained", run, cfg)
    if args.dynamics:  # after the provenance check, which compares the run's own config
        cfg = dataclasses.replace(
            cfg, finetune=dataclasses.replace(cfg.finetune, dynamics=args.dynamics)
        )
    agent = planner_agent(cfg).module
    track_id, source_id = ft.task_ids(cfg)
    env = ft.make_env(cfg)
    for h in args.horizons or [tcfg.horizon]:
        if h < 1:
            raise SystemExit(f"--horizons: {h} is not a horizon (>= 1)")
        t0 = time.perf_counter()
        _, trans, s = ft.run_episode(
            env, state, dataclasses.replace(tcfg, horizon=h), track_id, source_id,
            seed=ft.episode_seed(cfg, args.episode), explore=True, agent=agent,
        )  # fmt: skip
        row = {"run": args.run.name, "dynamics": cfg.finetune.dynamics, "horizon": h,
               "trained_horizon": tcfg.horizon, "episode": args.episode,
               "reason": s.get("reason"), "distance_m": round(float(s["distance_m"]), 1),
               "laps": s.get("lap_count"), "steps": len(trans[1]),
               "wall_s": round(time.perf_counter() - t0, 1)}  # fmt: skip
        print(json.dumps(row), flush=True)
    env.close()


if __name__ == "__main__":
    main()
