"""Stage B of S seeds in one process (issue 18): S run directories pretrained together, the
TD-MPC2 agents stacked on a seed axis and updated by one vmapped step (pia.tdmpc2.seeds).

Each run keeps what `pretrain` gives it alone: its own B_offline and sampler, the same RNG
streams (`PRNGKey(seed)` for the agent, `default_rng(seed + 1)` for the sampler, one draw per
update in the same order), the same metric lines, probes and checkpoints (pretrain-latest every
`checkpoint_every`, pretrained at the end). Its checkpoints equal those of `cli.py pretrain`
with its seed to float32 rounding (reference/tdmpc2.md, "Seeds in one process"), and a later
`cli.py run` on the run directory skips stage B. The configs may differ in `seed` alone.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from pia.pipeline.config import RunConfig
from pia.pipeline.pretrain import open_pretraining
from pia.pipeline.rundir import RunDir
from pia.progress import Progress

TDMPC2_METHODS = ("pia", "pia-ac")


def _flat(blob: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in blob.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def check_seeds(runs: list[RunDir], cfgs: list[RunConfig]) -> None:
    """Refuse, before any work, what cannot train as one stack: no runs, a run without its
    config, a method other than TD-MPC2, configs that differ in a field other than `seed`
    (named), a seed or a run directory given twice."""
    if not runs or len(runs) != len(cfgs):
        raise ValueError(f"pretrain_many: {len(runs)} run directories for {len(cfgs)} configs")
    for cfg in cfgs:
        if cfg.method not in TDMPC2_METHODS:
            raise ValueError(
                f"--method {cfg.method}: seeds in one process train the TD-MPC2 methods "
                f"{TDMPC2_METHODS} only; pretrain each seed of it with `cli.py pretrain`"
            )
    base = _flat(dataclasses.replace(cfgs[0], seed=0).to_dict())
    for run, cfg in zip(runs[1:], cfgs[1:], strict=True):
        other = _flat(dataclasses.replace(cfg, seed=0).to_dict())
        diff = [k for k in sorted(set(base) | set(other)) if base.get(k) != other.get(k)]
        if diff:
            raise ValueError(
                f"{run.root}: its configuration differs from {runs[0].root}'s in "
                f"{', '.join(diff[:8])} ({diff[0]}: {other.get(diff[0])!r} vs "
                f"{base.get(diff[0])!r}); seeds trained together may differ in --seed alone"
            )
    seeds = [c.seed for c in cfgs]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds {seeds}: each seed once (a repeated seed trains the same agent)")
    roots = [r.root.resolve() for r in runs]
    if len(set(roots)) != len(roots):
        raise ValueError(f"run directories {[str(r.root) for r in runs]}: each one once")


def pretrain_many(runs: list[RunDir], cfgs: list[RunConfig]) -> dict:
    """Stage B of every (run, cfg) pair at once; cfgs equal but for `seed` (`check_seeds`).

    Runs whose stage is done are skipped; the others must stand at the same update (all new,
    or all resumed from pretrain-latest at one step), else ValueError naming each run's step.
    Returns {"runs": [per run: {"run_dir", "seed", "steps"} and "resumed": "done" if skipped],
    "wall_s"}.
    """
    from pia.tdmpc2 import seeds

    check_seeds(runs, cfgs)
    runs = [r.for_method(c.method) for r, c in zip(runs, cfgs, strict=True)]
    opened = [open_pretraining(r, c) for r, c in zip(runs, cfgs, strict=True)]
    out = [{"run_dir": str(r.root), "seed": c.seed} for r, c in zip(runs, cfgs, strict=True)]
    todo = [i for i, o in enumerate(opened) if o is not None]
    for i in set(range(len(runs))) - set(todo):
        out[i].update(resumed="done", steps=cfgs[i].pretrain.steps)
    if not todo:
        return {"runs": out, "wall_s": 0.0}
    stages = [opened[i][0] for i in todo]
    states = [opened[i][1] for i in todo]
    rngs = [opened[i][2] for i in todo]
    starts = [int(s.step) for s in states]
    if len(set(starts)) > 1:
        where = ", ".join(f"{s.run.root} at step {n}" for s, n in zip(stages, starts, strict=True))
        raise ValueError(
            f"the runs stand at different pretraining steps ({where}): seeds resume together "
            "from one step; finish each with `cli.py pretrain --seed S --run-dir DIR`, or delete "
            "the pretrain-latest checkpoints of the runs ahead to restart them"
        )
    for stage, state in zip(stages, states, strict=True):
        stage.begin(state)
    tcfg = stages[0].planner.config
    start, p, n_pre = starts[0], cfgs[0].pretrain, stages[0].planner.steps
    stacked = seeds.stack(states)
    S, B = len(stages), tcfg.batch_size
    t0 = time.perf_counter()
    with Progress(n_pre, f"pretrain {cfgs[0].method} x{S} seeds", initial=start) as bar:
        for step in range(start + 1, n_pre + 1):
            batches = [st.sampler.sample(r, B) for st, r in zip(stages, rngs, strict=True)]
            stacked, info = seeds.update_many(stacked, tcfg, batches)
            logging = step % p.log_every == 0 or step == n_pre
            saving = step % p.checkpoint_every == 0 or step == n_pre
            if not (logging or saving):
                continue
            info = {k: np.asarray(v) for k, v in info.items()}  # (S,) each
            shown = []
            for i, (stage, rng) in enumerate(zip(stages, rngs, strict=True)):
                state = seeds.unstack(stacked, i)
                if logging:
                    shown.append(stage.log(step, state, {k: v[i] for k, v in info.items()}))
                if saving:
                    stage.save(state, rng)
            if shown:  # the mean over seeds
                mean = {k: float(np.mean([s[k] for s in shown])) for k in shown[0]}
                bar.update(step - bar.count, **mean)
    for i, (stage, rng) in enumerate(zip(stages, rngs, strict=True)):
        stage.save(seeds.unstack(stacked, i), rng, final=True)
    for i in todo:
        out[i]["steps"] = n_pre
    return {"runs": out, "wall_s": time.perf_counter() - t0}
