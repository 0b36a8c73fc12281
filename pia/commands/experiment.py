"""`cli.py experiment NAME`: run one of the paper's experiments (pia.experiments.definitions)
as resumable cells under an experiment root, then write its tables and plots. Rerunning the
same command continues where it stopped; `--status` only reports."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def cmd_experiment(args: argparse.Namespace) -> int:
    from pia.experiments.aggregate import aggregate
    from pia.experiments.definitions import EXPERIMENTS
    from pia.experiments.plan import make_plan, plan_json
    from pia.experiments.runner import format_status, run_sequential, status
    from pia.pipeline.rundir import write_json_atomic

    if args.name not in EXPERIMENTS:
        raise ValueError(f"experiment {args.name!r}: choose one of {sorted(EXPERIMENTS)}")
    exp = EXPERIMENTS[args.name]
    if args.preset_episodes:  # the cells of the first rounds, before tasks had a floor
        from dataclasses import replace

        tasks = tuple(replace(t, min_episode_s=0.0) for t in exp.tasks)
        exp = replace(exp, name=f"{exp.name}-preset-episodes", tasks=tasks)
    if args.attempts < 1:
        raise ValueError(f"--attempts {args.attempts}: must be >= 1")
    if args.jobs and args.executor != "local":
        raise ValueError(f"--jobs {args.jobs} is for --executor local (given: {args.executor})")
    preset = args.preset or exp.preset
    root = Path(args.root or f"runs/experiments-{preset}")
    if root.exists() and not root.is_dir():
        raise ValueError(f"--root {root} is a file, not a directory")
    plan = make_plan(
        exp, root, preset=preset, seeds=args.seeds, methods=tuple(args.methods or ()),
        gpus_per_cell=args.gpus_per_cell, cpus_per_cell=args.cpus_per_cell,
        skip_unavailable=args.skip_unavailable, tasks=tuple(args.tasks or ()),
        rows=tuple(args.rows or ()),
    )  # fmt: skip
    work = plan.only_seeds(tuple(args.only_seeds)) if args.only_seeds else plan
    if args.status:
        print(format_status(work, status(work)))
        return 0
    if args.export:
        from pia.experiments.runner import export

        ids = export(plan, Path(args.export))
        print(f"exported the small files of {len(ids)} finished run cells to {args.export}")
        return 0
    if not args.report_only:
        if args.executor == "ray":
            from pia.experiments.ray_executor import connect

            connect(args.ray_address)  # a missing Ray or cluster is reported before any work
        if args.executor == "local":
            from pia.experiments.local_executor import check_jobs

            check_jobs(args.jobs)  # before any work
        write_json_atomic(plan.root / f"experiment-{exp.name}.json", plan_json(plan))
        print(format_status(work, status(work)))
        if args.executor == "ray":
            from pia.experiments.ray_executor import run_ray

            result = run_ray(work, attempts=args.attempts, address=args.ray_address)
        elif args.executor == "local":
            from pia.experiments.local_executor import run_local

            result = run_local(work, jobs=args.jobs, attempts=args.attempts)
        else:
            result = run_sequential(work, attempts=args.attempts)
    else:
        result = {"done": [], "failed": {}, "blocked": {}}
    tables = aggregate(plan)
    files = list(tables["files"])
    if not args.no_plots:
        try:
            from pia.experiments.plots import plot, plot_orderings

            files += plot(plan, tables["rows"])
            out = plan.root / "tables" / exp.name
            files += plot_orderings(tables["orderings"], out, f"{exp.name} ({plan.preset})")
        except ImportError:
            print("matplotlib is not installed: tables only (pip install 'pia[plot]')")
    print((plan.root / "tables" / exp.name / f"{exp.name}.md").read_text())
    print("artefacts:", *files, sep="\n  ")
    print(format_status(plan, status(plan)))
    if result.get("waiting"):
        print(f"{len(result['waiting'])} cells wait on cells another process runs now: rerun "
              "the same command when it has finished them")  # fmt: skip
    if result["failed"] or result["blocked"]:
        print(json.dumps({"failed": result["failed"], "blocked": result["blocked"]}, indent=2))
        print("some cells failed: rerun the same command to retry them")
        return 1
    return 0


def register(subparsers) -> None:
    text = "run a paper experiment (Tables 1-14) as resumable cells, then tables and plots"
    p = subparsers.add_parser("experiment", help=text, description=text)
    p.add_argument("name", help="rq1 | surfaces | scaling | synthetic | ablations | fraction "
                   "| simplified | sac-ode | tiny")  # fmt: skip
    p.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default: the "
                   "experiment's, 3 as in the paper)")  # fmt: skip
    p.add_argument("--only-seeds", type=int, nargs="+", default=None, metavar="S",
                   help="run (and --status) only the cells of these seeds, e.g. one more seed "
                   "without the others' datasets; the tables still count every finished "
                   "seed")  # fmt: skip
    p.add_argument("--preset", default=None, help="run preset of every cell (default: the "
                   "experiment's)")  # fmt: skip
    p.add_argument("--methods", nargs="*", default=None, help="only the rows of these methods")
    p.add_argument("--rows", nargs="*", default=None, help="only the rows of these labels "
                   "(as in the tables: 'W/o uncertainty' ...)")  # fmt: skip
    p.add_argument("--tasks", nargs="*", default=None, help="only these tasks (names as in "
                   "the tables: oval, redwood, sequoia-dusty, IND ...)")  # fmt: skip
    p.add_argument(
        "--skip-unavailable",
        action="store_true",
        help="leave out rows that cannot run yet (with a note) instead of stopping",
    )
    p.add_argument("--preset-episodes", action="store_true", help="keep the preset's "
                   "finetuning episode cap on every task (no Task.min_episode_s floor; tables "
                   "in tables/NAME-preset-episodes): the cells run before the floor existed, "
                   "e.g. rq1's first redwood round with 100 s episodes")  # fmt: skip
    p.add_argument("--status", action="store_true", help="report cells done / running / "
                   "failed / left and an ETA; run nothing")  # fmt: skip
    p.add_argument("--report-only", action="store_true", help="tables and plots of the "
                   "finished cells; run nothing")  # fmt: skip
    p.add_argument("--executor", choices=("sequential", "local", "ray"), default="sequential",
                   help="sequential: one cell at a time in this process; local: --jobs cells "
                   "at once, each in its own process pinned to one CPU with single-threaded "
                   "XLA (how reference/results/ ran); ray: a Ray cluster")  # fmt: skip
    p.add_argument("--jobs", type=int, default=0,
                   help="--executor local: cells at once (default 0: one per CPU)")  # fmt: skip
    p.add_argument("--ray-address", default=None, help="Ray cluster (default: $RAY_ADDRESS, "
                   "else a local Ray)")  # fmt: skip
    p.add_argument("--root", default=None, help="experiment root (default: "
                   "runs/experiments-PRESET; cells of all experiments share it)")  # fmt: skip
    p.add_argument("--attempts", type=int, default=2, help="tries per cell before it is "
                   "reported failed")  # fmt: skip
    p.add_argument("--cpus-per-cell", type=float, default=1.0, help="Ray CPUs per run cell")
    p.add_argument("--gpus-per-cell", type=float, default=0.0, help="Ray GPUs per run cell")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument("--export", default=None, metavar="DIR", help="copy the small files of "
                   "the finished run cells (episodes, reports, configs) to DIR, the same tree "
                   "as the root; run nothing")  # fmt: skip
    p.set_defaults(func=cmd_experiment)
