"""Wall time of S seeds' pretraining updates in one process (issue 18) against one seed's.

Each step pays what stage B pays: one SequenceSampler draw per seed (its own sampler and RNG)
and the update, `agent.update` for 1 seed, `seeds.update_many` (vmap of the same update) for S.
The agent has the `default` pipeline preset's shapes (TD-MPC2 tiny, batch 256, the racing env's
125 observations and 3 actions, its 2 track + 2 source slots); the data are synthetic pia.store
datasets (random numbers: the cost of a draw does not depend on them). Blocks of `--updates`
steps alternate between 1 and S seeds, in turn first, so both see the same machine load.
Prints medians (ms per step), the ratio S-seed / 1-seed (issue 18's target: <= 1.6 for S = 3),
the parts of a step (draws alone, update alone) and, for contrast, S single-seed steps in turn
(what S processes cost on one core) and the S updates in turn inside one jit (`lax.map`).

    taskset -c 0 python bench/bench_seeds.py --seeds 3 --updates 20 --rounds 10
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from pia.checkpoint import cpu_model
from pia.env.actions import ACT_DIM  # the racing env: [steer, throttle, brake]
from pia.env.observation import OBS_DIM  # its 125 ACGym channels
from pia.store import Dataset, DatasetMeta, DatasetWriter, SequenceSampler
from pia.tdmpc2 import agent, seeds

TRACKS, SOURCES = ["alder", "oval"], ["ode", "target"]


def synthetic_datasets(root: Path, episodes: int, steps: int) -> list[Dataset]:
    """One dataset per (track, source) of the default buffer's vocabulary, `episodes` random
    episodes of `steps` transitions each."""
    rng = np.random.default_rng(0)
    out = []
    for track, source in zip(TRACKS, SOURCES[::-1], strict=True):
        meta = DatasetMeta(
            obs_layout="bench-125",
            obs_dim=OBS_DIM,
            act_dim=ACT_DIM,
            action_semantics="bench-delta",
            track_id=track,
            source_id=source,
        )
        path = root / f"{source}-{track}"
        with DatasetWriter(path, meta, durable=False) as w:
            for _ in range(episodes):
                obs = rng.normal(size=(steps + 1, OBS_DIM)).astype(np.float32)
                action = rng.uniform(-1, 1, (steps, ACT_DIM)).astype(np.float32)
                w.add_episode(
                    obs,
                    action,
                    rng.normal(size=steps).astype(np.float32),
                    terminated=False,
                    truncated=True,
                )
        out.append(Dataset.open(path))
    return out


def default_agent_config(batch: int):
    from pia.commands.pipeline import builtin_presets
    from pia.pipeline.methods import agent_adapter

    cfg = agent_adapter(builtin_presets()["default"]).config
    return cfg.replace(batch_size=batch) if batch else cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="S, seeds stacked")
    ap.add_argument("--updates", type=int, default=20, help="steps per timed block")
    ap.add_argument("--rounds", type=int, default=10, help="blocks of each variant")
    ap.add_argument("--batch", type=int, default=0, help="batch size (0: the preset's, 256)")
    ap.add_argument("--episodes", type=int, default=16, help="episodes per synthetic dataset")
    ap.add_argument("--steps", type=int, default=1000, help="transitions per episode")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args()
    cfg = default_agent_config(args.batch)
    S, B, K = args.seeds, cfg.batch_size, args.updates
    with tempfile.TemporaryDirectory() as tmp:
        datasets = synthetic_datasets(Path(tmp), args.episodes, args.steps)
        samplers = [SequenceSampler(datasets, cfg.horizon, TRACKS, SOURCES) for _ in range(S)]
        rngs = [np.random.default_rng(s + 1) for s in range(S)]
        one = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
        many = seeds.init_many(
            np.stack([jax.random.PRNGKey(s) for s in range(S)]), cfg, OBS_DIM, ACT_DIM
        )

        def step_one():
            nonlocal one
            one, info = agent.update(one, cfg, samplers[0].sample(rngs[0], B))
            return info

        def step_many():
            nonlocal many
            batches = [sm.sample(r, B) for sm, r in zip(samplers, rngs, strict=True)]
            many, info = seeds.update_many(many, cfg, batches)
            return info

        singles = [agent.init(jax.random.PRNGKey(s), cfg, OBS_DIM, ACT_DIM) for s in range(S)]

        def step_in_turn():  # S single-seed steps one after another: S processes on one core
            for i in range(S):
                singles[i], info = agent.update(singles[i], cfg, samplers[i].sample(rngs[i], B))
            return info

        seq = jax.jit(
            lambda st, b: jax.lax.map(lambda x: agent._update(x[0], cfg, x[1]), (st, b)),
            donate_argnums=0,
        )
        mapped = seeds.init_many(
            np.stack([jax.random.PRNGKey(s) for s in range(S)]), cfg, OBS_DIM, ACT_DIM
        )

        def step_mapped():  # the seeds one after another inside one jit (lax.map), for contrast
            nonlocal mapped
            batches = [sm.sample(r, B) for sm, r in zip(samplers, rngs, strict=True)]
            mapped, info = seq(mapped, seeds.stack_batches(batches, cfg, OBS_DIM, ACT_DIM))
            return info

        def draws():
            return [sm.sample(r, B) for sm, r in zip(samplers, rngs, strict=True)][-1]["obs"]

        fixed = samplers[0].sample(rngs[0], B)
        fixed_many = [sm.sample(r, B) for sm, r in zip(samplers, rngs, strict=True)]

        def update_one():
            nonlocal one
            one, info = agent.update(one, cfg, fixed)
            return info

        def update_stack():
            nonlocal many
            many, info = seeds.update_many(many, cfg, fixed_many)
            return info

        variants = {
            "1 seed": step_one,
            f"{S} seeds": step_many,
            f"{S} x 1 seed": step_in_turn,
            f"{S} seeds lax.map": step_mapped,
            f"{S} draws": draws,
            "update 1": update_one,
            f"update_many {S}": update_stack,
        }
        t0 = time.perf_counter()
        for fn in variants.values():  # compile, warm caches
            jax.block_until_ready(fn())
            jax.block_until_ready(fn())
        compile_s = time.perf_counter() - t0
        times: dict[str, list[float]] = {name: [] for name in variants}
        order = list(variants)
        for r in range(args.rounds):
            for name in order if r % 2 == 0 else order[::-1]:
                fn = variants[name]
                t = time.perf_counter()
                for _ in range(K):
                    out = fn()
                jax.block_until_ready(out)
                times[name].append((time.perf_counter() - t) / K * 1e3)
    med = {name: float(np.median(v)) for name, v in times.items()}
    ratios = [m / o for m, o in zip(times[f"{S} seeds"], times["1 seed"], strict=True)]
    result = {
        "ms_per_step_median": med,
        "ms_per_step_min": {name: float(np.min(v)) for name, v in times.items()},
        "ratio_of_medians": med[f"{S} seeds"] / med["1 seed"],
        "ratio_per_round_median": float(np.median(ratios)),
        "ratio_in_turn": med[f"{S} x 1 seed"] / med["1 seed"],
        "ratio_lax_map": med[f"{S} seeds lax.map"] / med["1 seed"],
        "target": 1.6,
        "seeds": S,
        "batch": B,
        "updates_per_block": K,
        "rounds": args.rounds,
        "compile_and_warmup_s": compile_s,
        "machine": f"{cpu_model()}, {len(os.sched_getaffinity(0))} usable core(s)",
        "jax": jax.__version__,
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
    }
    print(f"{'variant':<18} {'median ms/step':>15} {'min ms/step':>12}")
    for name in variants:
        print(f"{name:<18} {med[name]:>15.2f} {result['ms_per_step_min'][name]:>12.2f}")
    print(
        f"{S} seeds / 1 seed: {result['ratio_of_medians']:.2f}x (ratio of medians), "
        f"{result['ratio_per_round_median']:.2f}x (median of per-round ratios); target <= 1.6"
    )
    print(
        f"for contrast: {S} x 1 seed in turn {result['ratio_in_turn']:.2f}x, "
        f"lax.map {result['ratio_lax_map']:.2f}x; {result['machine']}"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
