"""Why a planner does not start (issue 14): the value MPPI assigns to each constant action at
rest on the start line, and where 'go' (steering held, throttle up, brake released) ranks.

For a run's checkpoint, from the finetuning track's standing start (env start 'line'), every
constant sequence of H actions with steer, throttle, brake in {-1, 0, +1} (27 sequences) is
valued by `pia.tdmpc2.planner.estimate_value` (the value MPPI ranks: predicted rewards, the
penalty, the termination mask and the bootstrap Q at z_H) under several planning penalty
forms, averaged over 8 draws of the two bootstrap heads. From rest every sequence moves the car
by millimetres within H steps, so the ranking is the bootstrap's: a planner that ranks 'go'
below "steer to lock and brake" values states its data never showed, and a penalty form that
does not lift 'go' to the top cannot fix the start (measured in reference/pipeline.md).

    python bench/rest_action_values.py --run-dir runs/b1-s0 [--checkpoint pretrained]
        [--source target|ode] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np

from pia.pipeline.buffer import SOURCES, track_vocab
from pia.pipeline.config import RunConfig

GO = (0.0, 1.0, -1.0)
"""Steering held, throttle pressed, brake released: what a driver does from rest."""
FORMS = (("tdmpc2", None), ("none", 0.0), ("tdmpc2", 0.05), ("fowm", 1.0), ("fowm", 3.0))
"""Penalty forms and coefficients tried; None = the checkpoint's own coefficient."""


def action_values(state, tcfg, obs, track_id: int, source_id: int, draws: int = 8) -> tuple:
    """(actions (27, 3), {form label: values (27,)}) of constant H-step sequences from obs."""
    import jax
    import jax.numpy as jnp

    from pia.tdmpc2 import planner
    from pia.tdmpc2 import world_model as wm

    acts = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=3)), np.float32)
    n = len(acts)
    task = wm.task_vector(tcfg, jnp.full(n, track_id, jnp.int32), jnp.full(n, source_id, jnp.int32))
    z = wm.encode(state.params, tcfg, jnp.asarray(np.repeat(obs[None], n, 0)), task)
    seq = jnp.asarray(np.repeat(acts[None], tcfg.horizon, 0))
    out = {}
    for form, coef in FORMS:
        c = tcfg.uncertainty_coef if coef is None else coef
        cfg = dataclasses.replace(tcfg, uncertainty=form, uncertainty_coef=c)
        keys = [jax.random.PRNGKey(k) for k in range(draws)]
        values = [
            np.asarray(planner.estimate_value(state.params, cfg, z, seq, task, k)) for k in keys
        ]
        out[f"{form} {c:g}"] = np.mean(values, axis=0)
    return acts, out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run-dir", required=True)
    p.add_argument("--checkpoint", default="pretrained")
    p.add_argument(
        "--source",
        default="target",
        choices=SOURCES,
        help="source id to plan with (and the dynamics of the start state)",
    )
    p.add_argument("--out", default=None, help="write the table as JSON here")
    args = p.parse_args()  # fmt: skip

    from pia.env.racing import RacingEnv
    from pia.tdmpc2 import agent

    run = Path(args.run_dir)
    cfg = RunConfig.from_dict(json.loads((run / "config.json").read_text()))
    state, tcfg = agent.load(run / "checkpoints" / args.checkpoint)
    f = cfg.finetune
    dynamics = f.dynamics if args.source == "target" else cfg.buffer.ode_dynamics
    env = RacingEnv(track=f.track, dynamics=dynamics, surface=f.surface, start="line")
    obs, _ = env.reset(seed=0)
    acts, values = action_values(
        state, tcfg, obs.astype(np.float32), track_vocab(cfg).index(f.track),
        SOURCES.index(args.source),
    )  # fmt: skip
    go = next(i for i, a in enumerate(acts) if tuple(a) == GO)
    print(f"{run.name} {args.checkpoint}: track {f.track}, source {args.source}, from rest, "
          f"{len(acts)} constant {tcfg.horizon}-step sequences")  # fmt: skip
    print(f"{'penalty':<14} {'go rank':>8} {'V(go)':>8} {'best':>16} {'V(best)':>8}")
    table = {}
    for label, v in values.items():
        order = np.argsort(-v)
        rank = int(np.where(order == go)[0][0]) + 1
        best = acts[order[0]]
        print(f"{label:<14} {rank:>5}/{len(acts)} {v[go]:8.2f} {str(best.tolist()):>16} "
              f"{v[order[0]]:8.2f}")  # fmt: skip
        table[label] = {"go_rank": rank, "value_go": float(v[go]), "best_action": best.tolist(),
                        "value_best": float(v[order[0]]), "values": v.tolist()}  # fmt: skip
    if args.out:
        blob = {"run": run.name, "checkpoint": args.checkpoint, "source": args.source,
                "actions": acts.tolist(), "forms": table}  # fmt: skip
        Path(args.out).write_text(json.dumps(blob, indent=2))


if __name__ == "__main__":
    main()
