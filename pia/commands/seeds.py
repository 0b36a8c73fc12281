"""`cli.py pretrain-seeds`: stage B of several seeds in one process (issue 18).

    cli.py build-buffer --seed 0 --run-dir runs/x-s0   (and so on for each seed)
    cli.py pretrain-seeds --seeds 0 1 2 --run-dir 'runs/x-s{seed}'
    cli.py run --seed 0 --run-dir runs/x-s0            (skips stage B: it is done)

Each run directory is the one `cli.py pretrain --seed S --run-dir DIR` with the same flags
would train (pia.pipeline.pretrain_many); every check of that command applies to each of them.
"""

from __future__ import annotations

import argparse
import json

from pia.commands.pipeline import DEFAULT_PRESET, resolve
from pia.pipeline import flags
from pia.pipeline.config import NO_FLAG, RunConfig
from pia.pipeline.rundir import RunDir


def _template(text: str) -> str:
    """The --run-dir template, refused unless it names the seed, and only the seed."""
    try:
        names = {text.format(seed=s) for s in (0, 1)}
    except (KeyError, IndexError, ValueError) as err:
        raise ValueError(
            f"--run-dir {text!r}: a template with '{{seed}}' and no other braces ({err!r})"
        ) from None
    if len(names) < 2:
        raise ValueError(f"--run-dir {text!r} has no '{{seed}}': each seed needs its own run dir")
    return text


def resolve_seeds(args: argparse.Namespace) -> tuple[list[RunDir], list[RunConfig]]:
    """Each seed's run directory and config, resolved and checked as `cli.py pretrain`
    resolves one (pia.commands.pipeline.resolve); nothing is written yet."""
    seeds = list(args.seeds or [])
    if not seeds:
        raise ValueError("--seeds: give at least one seed, e.g. --seeds 0 1 2")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {seeds}: a seed is given twice")
    if getattr(args, "cfg:seed", None) is not None:
        raise ValueError("--seed: give the seeds with --seeds alone")
    template = _template(args.run_dir or f"runs/{args.preset}-s{{seed}}")
    runs, cfgs = [], []
    for seed in seeds:
        one = argparse.Namespace(**{**vars(args), "cfg:seed": seed,
                                    "run_dir": template.format(seed=seed)})  # fmt: skip
        run, cfg = resolve(one)
        runs.append(run)
        cfgs.append(cfg)
    return runs, cfgs


def cmd_pretrain_seeds(args) -> int:
    from pia.pipeline.buffer import verify_buffer
    from pia.pipeline.pretrain_many import check_seeds, pretrain_many

    runs, cfgs = resolve_seeds(args)
    check_seeds(runs, cfgs)
    for run in runs:
        verify_buffer(run)
    for run, cfg in zip(runs, cfgs, strict=True):
        run.prepare(cfg)
    print(json.dumps(pretrain_many(runs, cfgs), indent=2, default=float))
    return 0


def register(subparsers) -> None:
    text = "stage B of several seeds in one process (TD-MPC2 methods; one run dir per seed)"
    p = subparsers.add_parser("pretrain-seeds", help=text, description=text)
    p.add_argument("--seeds", type=int, nargs="*", default=None, help="seeds, e.g. 0 1 2")
    p.add_argument("--preset", default=DEFAULT_PRESET, help="smoke | default | mini | paper | ode")
    p.add_argument("--run-dir", default=None,
                   help="run directory template with {seed} (default: runs/PRESET-s{seed}); "
                   "each must hold its buffer (`cli.py build-buffer --seed S`)")  # fmt: skip
    flags.add_flags(
        p.add_argument_group("configuration (override the preset)"), RunConfig, skip=NO_FLAG
    )
    p.set_defaults(func=cmd_pretrain_seeds)
