"""Average the network weights of kept pretraining snapshots into one checkpoint (issue 14).

The zero-shot start from rest comes and goes between snapshots 3,000 updates apart
(reference/pipeline.md, "`mini` end to end, with pretraining snapshots"). Averaging the
weights of the last few snapshots of one run (stochastic weight averaging, Izmailov et al.
2018) is a standard way to land in the middle of the region they wander over; this writes
that average as a checkpoint beside them, so `bench/tdmpc2_racing.py --checkpoints NAME`
can drive it from the same starts as the snapshots themselves.

Averaged: the world model and policy (`params`) and the target Qs (`target_q`), element by
element in float32. Taken from the last snapshot: the optimiser moments (an average of Adam
moments means nothing), the value scale, the RNG key and the update counter, and the
sidecar (with `stage` "pretrain-average" and the names averaged). Snapshots of other
configurations or shapes are refused, naming both.

    python bench/average_checkpoints.py runs/minie-s0 --steps 36000 39000 42000 45000
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pia import checkpoint  # noqa: E402
from pia.tdmpc2 import agent  # noqa: E402


def snapshot_path(run: Path, step: int) -> Path:
    return run / "checkpoints" / f"pretrain-step-{step:06d}"


def average(paths: list[Path]):
    """(state, cfg, meta) whose params and target Qs are the mean of the checkpoints'
    at `paths`; everything else is the last one's. SystemExit naming the files when two
    checkpoints differ in configuration or in an array's shape."""
    if len(paths) < 2:
        raise SystemExit("average: give at least 2 checkpoints")
    import jax

    loaded = []
    for path in paths:
        if not path.with_suffix(".json").exists():
            raise SystemExit(f"{path}.json: no such checkpoint (pretrain with --keep-every)")
        loaded.append(agent.load(path))
    last_state, last_cfg = loaded[-1]
    for path, (state, cfg) in zip(paths, loaded, strict=True):
        if cfg != last_cfg:
            raise SystemExit(f"{path} and {paths[-1]}: other agent configurations")
        shapes = jax.tree.map(np.shape, (state.params, state.target_q))
        if shapes != jax.tree.map(np.shape, (last_state.params, last_state.target_q)):
            raise SystemExit(f"{path} and {paths[-1]}: other array shapes")

    def mean(*leaves):
        return np.mean(np.stack([np.asarray(x, np.float32) for x in leaves]), axis=0)

    params = jax.tree.map(mean, *[s.params for s, _ in loaded])
    target_q = jax.tree.map(mean, *[s.target_q for s, _ in loaded])
    state = last_state._replace(params=params, target_q=target_q)
    meta = checkpoint.load_meta(paths[-1])
    keep = {k: v for k, v in meta.items() if k not in ("format", "config", "obs_dim",
                                                       "act_dim", "step", "versions",
                                                       "num_arrays")}  # fmt: skip
    extra = keep | {"stage": "pretrain-average", "averaged": [p.name for p in paths]}
    return state, last_cfg, extra


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--steps", type=int, nargs="+", required=True,
                   help="pretraining steps of the kept snapshots to average")  # fmt: skip
    p.add_argument("--name", help="checkpoint name (default pretrain-average-FIRST-LAST)")
    args = p.parse_args(argv)
    steps = sorted(set(args.steps))
    name = args.name or f"pretrain-average-{steps[0]:06d}-{steps[-1]:06d}"
    if "/" in name or name.startswith(("pretrain-step-", "pretrain-latest", "pretrained",
                                       "finetune-")):  # fmt: skip
        raise SystemExit(f"--name {name!r}: a plain name the pipeline does not use itself")
    state, cfg, extra = average([snapshot_path(args.run_dir, s) for s in steps])
    out = args.run_dir / "checkpoints" / name
    agent.save(out, state, cfg, extra)
    print(f"wrote {out} (the mean of {len(steps)} snapshots, steps {steps})")


if __name__ == "__main__":
    main()
