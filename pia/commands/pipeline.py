"""The PIA-MBRL pipeline commands (Algorithm 1): build-buffer, pretrain, finetune, run,
eval, report. All take --preset and --run-dir plus one flag per config field; rerunning a
command on the same run directory resumes it. `--method` picks the row of Table 7 that
pretrain, finetune and run train (pia.pipeline.methods); a run directory holds them all."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from pia.pipeline import flags
from pia.pipeline.config import NO_FLAG, RunConfig, presets
from pia.pipeline.rundir import RunDir

DEFAULT_PRESET = "default"


def builtin_presets() -> dict[str, RunConfig]:
    from pia.track import BUILTIN_SPLITS

    train = list(BUILTIN_SPLITS["15T"])
    test = list(BUILTIN_SPLITS["Test"])
    return presets(train, test)


def resolve(args: argparse.Namespace) -> tuple[RunDir, RunConfig]:
    """The run directory and its config: the preset with the flags applied, every field
    validated and every track loaded, then the run directory checked against it (a
    different, missing or damaged config.json is refused); nothing is written yet."""
    table = builtin_presets()
    if args.preset not in table:
        raise ValueError(f"--preset {args.preset!r}: choose one of {sorted(table)}")
    cfg = flags.apply(table[args.preset], flags.overrides(args))
    run = RunDir(Path(args.run_dir or f"runs/{args.preset}"), cfg.method)
    _check_tracks(cfg)
    run.check(cfg)
    return run, cfg


def _check_tracks(cfg: RunConfig) -> None:
    """Every track the pipeline drives must load: the finetuning track and those of the
    generated datasets. Tracks of `buffer.datasets` are only one-hot slots (a user's Assetto
    Corsa track need not exist here); they are read and checked here, so a missing or unfit
    one is reported before any work."""
    from pia.pipeline.buffer import external_datasets
    from pia.track import load_track

    external_datasets(cfg.buffer)
    b = cfg.buffer
    named = [("--finetune.track", cfg.finetune.track)]
    named += [("--buffer.sim_tracks", t) for t in b.sim_tracks]
    named += [("--buffer.ode_tracks", t) for t in b.ode_tracks]
    for where, name in named:
        if not name:
            raise ValueError(f"{where} is empty: name a track (a built-in name or a track file)")
        try:
            load_track(name)
        except (ValueError, FileNotFoundError, OSError) as err:
            raise ValueError(f"{where} {name!r}: not a loadable track ({err})") from None


def episode_cap_warning(cfg: RunConfig) -> str:
    """A warning, before any work, when the finetuning episode cap is shorter than the
    finetuning track's floor (pia.track.MIN_EPISODE_S: the reference driver itself times no
    lap there within the cap, so no best lap could be measured); '' otherwise."""
    from pia.dynamics.protocol import CONTROL_DT_S, steps_covering
    from pia.track import MIN_EPISODE_S

    f = cfg.finetune
    floor = MIN_EPISODE_S.get(f.track, 0.0)
    cap_s = f.max_episode_steps * CONTROL_DT_S
    if cap_s >= floor:
        return ""
    steps = steps_covering(floor)
    return (f"warning: --finetune.max_episode_steps {f.max_episode_steps} ({cap_s:g} s) is "
            f"shorter than {f.track}'s {floor:g} s floor: the reference driver times no lap "
            f"from rest there within it, so no best lap can be measured; "
            f"--finetune.max_episode_steps {steps} gives the floor")  # fmt: skip


def dataset_jobs(flag: int) -> int:
    """`--jobs`: datasets generated at once; 0 = one per CPU this process may use."""
    if flag < 0:
        raise ValueError(f"--jobs {flag}: give 0 (one per CPU) or a positive number")
    if flag:
        return flag
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not on Linux
        return max(os.cpu_count() or 1, 1)


def _require(path: Path, what: str) -> None:
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: {what}")


def _print(obj) -> None:
    print(json.dumps(obj, indent=2, default=float))


def cmd_build_buffer(args) -> int:
    from pia.pipeline.buffer import build_buffer

    jobs = dataset_jobs(args.jobs)
    run, cfg = resolve(args)
    run.prepare(cfg)
    _print({"datasets": build_buffer(run, cfg, jobs=jobs)})
    return 0


def cmd_pretrain(args) -> int:
    from pia.pipeline.buffer import verify_buffer
    from pia.pipeline.methods import check_keep, check_reuse, needs_buffer, pretrain_stage

    run, cfg = resolve(args)
    check_reuse(cfg.method, args.reuse_pretrained)
    check_keep(cfg.method, args.reuse_pretrained, args.keep_every)
    if needs_buffer(cfg.method):
        verify_buffer(run)
    run.prepare(cfg)
    _print(pretrain_stage(run, cfg, args.reuse_pretrained, args.keep_every))
    return 0


def cmd_finetune(args) -> int:
    from pia.pipeline.buffer import verify_buffer
    from pia.pipeline.methods import finetune_stage, needs_buffer, stage_b_output

    run, cfg = resolve(args)
    if needs_buffer(cfg.method):
        verify_buffer(run)
    if name := stage_b_output(cfg.method):
        _require(run.for_method(cfg.method).checkpoints / f"{name}.json",
                 f"run `cli.py pretrain --method {cfg.method} --run-dir {run.root}`")  # fmt: skip
    run.prepare(cfg)
    if warning := episode_cap_warning(cfg):
        print(warning, file=sys.stderr)
    _print(finetune_stage(run, cfg))
    return 0


def cmd_run(args) -> int:
    from pia.pipeline.buffer import build_buffer
    from pia.pipeline.methods import (
        LABELS,
        check_keep,
        check_reuse,
        finetune_stage,
        needs_buffer,
        pretrain_stage,
    )
    from pia.pipeline.report import report

    jobs = dataset_jobs(args.jobs)
    run, cfg = resolve(args)
    check_reuse(cfg.method, args.reuse_pretrained)
    check_keep(cfg.method, args.reuse_pretrained, args.keep_every)
    run.prepare(cfg)
    print(f"{LABELS[cfg.method]} run '{cfg.name}' in {run.root} (rerun the same command to "
          "resume)")  # fmt: skip
    if warning := episode_cap_warning(cfg):
        print(warning, file=sys.stderr)
    if needs_buffer(cfg.method):  # SAC scratch uses no offline data
        build_buffer(run, cfg, jobs=jobs)
    pretrain_stage(run, cfg, args.reuse_pretrained, args.keep_every)
    finetune_stage(run, cfg)
    result = report(run)
    print((run.report / "appendix_e.md").read_text())
    print("artefacts:", *result["files"], sep="\n  ")
    return 0


def cmd_eval(args) -> int:
    from pia.pipeline.evaluate import evaluate, latest_checkpoint
    from pia.pipeline.methods import is_planner

    run, cfg = resolve(args)
    if not is_planner(cfg.method):
        raise ValueError(
            f"--method {cfg.method}: `cli.py eval` drives the planners (pia, pia-ac, fowm, "
            "tdmpc2-scratch); "
            "IQL's evaluation episodes are its finetune stage, SAC's episodes its training"
        )
    if args.checkpoint:
        path = Path(args.checkpoint)
        path = path.with_suffix("") if path.suffix in (".json", ".npz") else path
        _require(path.with_suffix(".json"), "--checkpoint names no checkpoint (PATH.json)")
    else:
        path = latest_checkpoint(run)
    run.prepare(cfg)
    result = evaluate(run, cfg, path)
    _print({"checkpoint": result["checkpoint"], "metrics": result["metrics"]})
    return 0


def cmd_report(args) -> int:
    from pia.pipeline.report import report

    run = RunDir(Path(args.run_dir or f"runs/{args.preset}"))
    if run.root.exists() and not run.root.is_dir():
        raise ValueError(f"--run-dir {run.root} is a file, not a run directory")
    cfg = run.load_config()
    run.check(cfg)
    run.check_writable()
    result = report(run, plots=not args.no_plots)
    print((run.report / "appendix_e.md").read_text())
    print("artefacts:", *result["files"], sep="\n  ")
    return 0


def _common(p: argparse.ArgumentParser, with_config: bool = True) -> None:
    p.add_argument("--preset", default=DEFAULT_PRESET, help="smoke | default | mini | paper | ode")
    p.add_argument("--run-dir", default=None, help="run directory (default: runs/PRESET)")
    if with_config:
        flags.add_flags(
            p.add_argument_group("configuration (override the preset)"), RunConfig, skip=NO_FLAG
        )


def register(subparsers) -> None:
    for name, func, text in (
        ("build-buffer", cmd_build_buffer, "stage A: generate datasets, assemble B_offline"),
        ("pretrain", cmd_pretrain, "stage B: offline pretraining of --method on B_offline"),
        ("finetune", cmd_finetune, "stage C: online finetuning in the target simulator"),
        ("run", cmd_run, "stages A-C of --method and the report (Algorithm 1)"),
        ("eval", cmd_eval, "evaluate a checkpoint without exploration noise"),
    ):
        p = subparsers.add_parser(name, help=text, description=text)
        _common(p)
        if name in ("pretrain", "run"):
            p.add_argument(
                "--reuse-pretrained", default=None, metavar="RUN_DIR",
                help="take RUN_DIR's finished stage B instead of pretraining when its "
                "pretraining inputs equal this run's (a cache; otherwise pretrain, with a note)",
            )  # fmt: skip
            p.add_argument(
                "--keep-every", type=int, default=0, metavar="N",
                help="also keep the planner's state every N pretraining updates as "
                "checkpoints/pretrain-step-NNNNNN (default 0: none; the result is the same)",
            )  # fmt: skip
        if name in ("build-buffer", "run"):
            p.add_argument(
                "--jobs", type=int, default=0, metavar="N",
                help="datasets generated at once, one process each (default 0: one per CPU; "
                "the datasets are the same for any N)",
            )  # fmt: skip
        if name == "eval":
            p.add_argument("--checkpoint", default=None, help="checkpoint path (default: latest)")
        p.set_defaults(func=func)
    p = subparsers.add_parser("report", help="Appendix E tables and plots from a run directory")
    _common(p, with_config=False)
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.set_defaults(func=cmd_report)
