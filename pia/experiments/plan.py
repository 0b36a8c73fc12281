"""An experiment -> cells, each a run directory under the experiment root.

    ROOT/datasets/<source>-<track>[-<dynamics>]-<h>/seed-S/   a dataset cell: `cli.py
        build-buffer` of one (source, track) dataset; every run cell that needs it (same
        source, track, generator, size and seed) references ROOT/.../datasets/<source>-<track>
        with --buffer.datasets, never a copy
    ROOT/cells/<method>-<task>-<h>/seed-S/   a run cell: `cli.py run` of (row, task, seed);
        cells whose stage B reads the same (method, seed, command without `finetune.*`
        and the planning-only agent flags, `pretraining_argv`, and one-hot track slots)
        pretrain once (PIA-MBRL-ODE on every held-out track, each a slot of its ODE data;
        Table 10's 'W/o uncertainty', a planning switch): the first cell runs stage B, the
        others take it (`--reuse-pretrained`, pia.pipeline.reuse). A finished cell of
        another experiment in the same root serves as well (rq1's PIA-MBRL-ODE for Table
        10's): found from its cell.json when the plan is made.

<h> is a digest of the cell's command without its run directory and seed, so two rows with
the same command (PIA-MBRL-ODE in Tables 7, 9, 10, 12, 14) share one run directory, and a
changed preset or flag gets a new one (a run directory never holds two configurations).
Everything is checked here, before any work: the rows exist, the configurations validate,
the tracks load.
"""

from __future__ import annotations

import argparse
import json
import os
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

from pia.experiments.definitions import Data, Experiment, Row, Task
from pia.experiments.methods import MethodUnavailable, method_command
from pia.pipeline.buffer import dataset_names
from pia.pipeline.config import MAX_SEED, RunConfig
from pia.pipeline.fingerprint import digest
from pia.pipeline.method_config import ADOPTS_PRETRAINED


@dataclass(frozen=True)
class Cell:
    """One unit of work: a `cli.py` command on its own run directory."""

    kind: str
    """'dataset' (build-buffer of one dataset) or 'run' (a row on a task, one seed)."""
    id: str
    """Its run directory relative to the experiment root (unique)."""
    argv: tuple[str, ...]
    """`cli.py` arguments (absolute paths)."""
    seed: int
    needs: tuple[str, ...] = ()
    """Ids of the dataset cells it reads."""
    after: tuple[str, ...] = ()
    """Ids of run cells whose stage B this cell takes (`--reuse-pretrained`): run first when
    they can, but never needed (without them, it pretrains itself)."""
    row: str = ""
    """Row label (run cells)."""
    task: str = ""
    """Task name (run cells)."""
    resources: dict = field(default_factory=dict)
    """Ray resource request: {'num_cpus': ..., 'num_gpus': ...}."""

    @property
    def run_dir(self) -> Path:
        return Path(flag_value(self.argv, "--run-dir"))

    @property
    def method(self) -> str:
        """The pipeline method its command runs (`--method`, else 'pia')."""
        return flag_value(self.argv, "--method", "pia")

    def episodes(self) -> list[dict]:
        """The stage C episode summaries of a run cell, in order, from where its method
        keeps them (RUN/episodes, or RUN/methods/<method>/episodes; IQL's evaluation
        episodes)."""
        from pia.pipeline.methods import stage_c_episodes
        from pia.pipeline.rundir import RunDir

        return stage_c_episodes(RunDir(self.run_dir), self.method)


@dataclass(frozen=True)
class Plan:
    experiment: Experiment
    preset: str
    seeds: tuple[int, ...]
    root: Path
    rows: tuple[Row, ...]
    tasks: tuple[Task, ...]
    cells: tuple[Cell, ...]
    """Dataset cells first, then run cells in (row, task, seed) order."""
    notes: tuple[str, ...] = ()
    """What was left out and why (e.g. real-circuit tasks without $PIA_TRACKS_DIR)."""

    def cell(self, cell_id: str) -> Cell:
        return next(c for c in self.cells if c.id == cell_id)

    def run_cells(self, row: str, task: str) -> list[Cell]:
        return [c for c in self.cells if c.kind == "run" and c.row == row and c.task == task]

    def only_seeds(self, seeds: tuple[int, ...]) -> Plan:
        """The cells of these seeds alone (`--only-seeds`: what to run now, e.g. one more
        seed on a fresh machine without regenerating the other seeds' datasets); the cells
        keep their identities, so the full plan's tables count them with the rest."""
        bad = sorted(set(seeds) - set(self.seeds))
        if bad:
            raise ValueError(f"--only-seeds {bad}: not among the plan's seeds {list(self.seeds)}"
                             " (raise --seeds)")  # fmt: skip
        return replace(self, cells=tuple(c for c in self.cells if c.seed in seeds))


def _split_tracks(spec: str, family: str) -> list[str]:
    """Tracks of a '+'-joined list of split names or track names, in order, once each."""
    from pia.track import BUILTIN_SPLITS, SPLITS

    splits = BUILTIN_SPLITS if family == "builtin" else SPLITS
    out: list[str] = []
    for part in filter(None, spec.split("+")):
        for track in splits.get(part, (part,)):
            if track not in out:
                out.append(track)
    return out


def _section_flags(flags: tuple[str, ...], sections: tuple[str, ...]) -> list[str]:
    """The flags (with their values) of the given config sections: `--buffer.x 1 2` ..."""
    out, keep = [], False
    for item in flags:
        if item.startswith("--"):
            keep = item[2:].split(".")[0] in sections
        if keep:
            out.append(item)
    return out


def _buffer_generator(preset: str, data_flags: list[str]) -> str:
    """`buffer.generator` of the dataset cells: the experiment's flag, else the preset's."""
    if "--buffer.generator" in data_flags:
        return flag_value(data_flags, "--buffer.generator")
    from pia.commands.pipeline import builtin_presets

    presets = builtin_presets()
    return presets[preset].buffer.generator if preset in presets else "driver"


def _episode_flags(tasks: list[Task], preset: str) -> dict[str, list[str]]:
    """Task name -> `--finetune.max_episode_steps` raising the preset's cap to the task's
    `min_episode_s` (none when the preset's is long enough; the experiment's and row's flags
    still win)."""
    from pia.commands.pipeline import builtin_presets
    from pia.dynamics.protocol import steps_covering

    presets = builtin_presets()
    cap = presets[preset].finetune.max_episode_steps if preset in presets else 0
    out = {}
    for task in tasks:
        steps = steps_covering(task.min_episode_s)
        out[task.name] = ["--finetune.max_episode_steps", str(steps)] if steps > cap else []
    return out


def _dataset_seed(seed: int, source: str, track: str, dynamics: str) -> int:
    """A seed per (experiment seed, dataset): distinct streams per dataset, the same for
    every cell that shares the dataset."""
    return seed * 1000 + zlib.crc32(f"{source}:{track}:{dynamics}".encode()) % 1000


REPO_ROOT = Path(__file__).resolve().parents[2]


def _repo_files(argv: list[str]) -> list[str]:
    """The command with the relative file of `--buffer.ode_params` (a file of this
    repository, e.g. reference/sysid_f3_identified.json) made absolute, so a cell runs from
    any working directory; the cell's identity keeps the relative name."""
    out = list(argv)
    for k, item in enumerate(out[:-1]):
        if item == "--buffer.ode_params" and out[k + 1] and not Path(out[k + 1]).is_absolute():
            out[k + 1] = str(REPO_ROOT / out[k + 1])
    return out


def _hash(argv: list[str]) -> str:
    return digest(argv).removeprefix("sha256:")[:8]


def _parser() -> argparse.ArgumentParser:
    from pia.commands import register_all

    parser = argparse.ArgumentParser(prog="cli.py", exit_on_error=False)  # no exit, one line
    register_all(parser.add_subparsers(dest="command"))
    return parser


def validate_argv(argv: tuple[str, ...], where: str) -> RunConfig:
    """Parse a cell's command and build its RunConfig (every field validated), without
    touching its run directory: ValueError naming the cell and the problem."""
    from pia.commands.pipeline import builtin_presets
    from pia.pipeline import flags

    try:
        args = _parser().parse_args(list(argv))
    except (argparse.ArgumentError, SystemExit) as err:
        raise ValueError(f"{where}: `cli.py {' '.join(argv)}` does not parse ({err})") from None
    table = builtin_presets()
    if args.preset not in table:
        raise ValueError(f"--preset {args.preset!r}: choose one of {sorted(table)}")
    try:
        return flags.apply(table[args.preset], flags.overrides(args))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: {err}") from None


def _recorded_commit(run_dir: Path) -> str | None:
    """The code commit a finished cell's cell.json records (cells finished before it was
    recorded: None)."""
    try:
        blob = json.loads((run_dir / "cell.json").read_text())
    except (OSError, ValueError):
        return None
    commit = blob.get("code_commit") if isinstance(blob, dict) else None
    return commit if isinstance(commit, str) else None


def check_made_by_this_config(
    cells: tuple[Cell, ...], configs: dict[tuple[str, ...], RunConfig]
) -> None:
    """Refuse, before any work, a root whose cells were made by another configuration of the
    same command (another version of pia's presets, say: the cell ids hash the command, not
    what its preset resolves to), so a table never mixes results of two configurations and
    no cell's data is touched. ValueError naming the cells and the differing keys."""
    from pia.pipeline.rundir import RunDir

    stale = []
    for c in cells:
        changes = RunDir(c.run_dir).config_changes(configs[c.argv])
        if changes:
            made_by = _recorded_commit(c.run_dir)
            by = f", made by commit {made_by}" if made_by else ""
            stale.append(f"{c.id} ({'; '.join(changes[:3])}{by})")
    if stale:
        more = f" and {len(stale) - 3} more" if len(stale) > 3 else ""
        raise ValueError(
            f"{len(stale)} cell(s) of this root were made by another configuration of the "
            f"same command, usually another version of the preset: {', '.join(stale[:3])}"
            f"{more}. Their results belong to that configuration: use a new --root, or the "
            "code that made them (the cells are left as they are)."
        )


def make_plan(
    exp: Experiment,
    root: Path,
    preset: str | None = None,
    seeds: int | None = None,
    methods: tuple[str, ...] = (),
    gpus_per_cell: float = 0.0,
    cpus_per_cell: float = 1.0,
    skip_unavailable: bool = False,
    tasks: tuple[str, ...] = (),
    rows: tuple[str, ...] = (),
) -> Plan:
    """The cells of `exp` (its preset and seeds unless given; only the rows of `methods`,
    the rows labelled in `rows` and the tasks named in `tasks` if given). MethodUnavailable
    or ValueError before any work when a row cannot run, unless `skip_unavailable` (then
    such rows are left out, with a note)."""
    from pia.track import TRACKS_DIR_ENV, load_track

    preset = preset or exp.preset
    n_seeds = exp.seeds if seeds is None else seeds
    if not 1 <= n_seeds <= MAX_SEED // 1000 - 1:
        raise ValueError(f"--seeds {n_seeds}: must be in 1..{MAX_SEED // 1000 - 1}")
    unknown = sorted(set(methods) - {r.method for r in exp.rows})
    if unknown:
        raise ValueError(
            f"--methods {unknown}: not in experiment {exp.name!r} (its methods: "
            f"{sorted({r.method for r in exp.rows})})"
        )
    unknown = sorted(set(rows) - {r.label for r in exp.rows})
    if unknown:
        raise ValueError(f"--rows {unknown}: not in experiment {exp.name!r} (its rows: "
                         f"{[r.label for r in exp.rows]})")  # fmt: skip
    labels, notes, rows = set(rows), [], []
    chosen = (r for r in exp.rows if (not methods or r.method in methods)
              and (not labels or r.label in labels))  # fmt: skip
    for row in chosen:
        try:
            if row.unavailable:
                raise MethodUnavailable(
                    f"experiment {exp.name!r}, row {row.label!r} is not available yet: "
                    f"{row.unavailable}. Leave it out (--methods, --skip-unavailable)."
                )
            method_command(row.method)
        except MethodUnavailable as err:
            if not skip_unavailable:
                raise
            notes.append(f"row {row.label!r} left out: {err}")
            continue
        rows.append(row)
    if not rows:
        raise MethodUnavailable(f"experiment {exp.name!r}: no row can run ({'; '.join(notes)})")
    unknown = sorted(set(tasks) - {t.name for t in exp.tasks})
    if unknown:
        raise ValueError(f"--tasks {unknown}: not in experiment {exp.name!r} (its tasks: "
                         f"{[t.name for t in exp.tasks]})")  # fmt: skip
    wanted, tasks = set(tasks), []
    for task in exp.tasks:
        if wanted and task.name not in wanted:
            continue
        if task.family == "paper" and not os.environ.get(TRACKS_DIR_ENV):
            notes.append(f"task {task.name} left out: real circuits need ${TRACKS_DIR_ENV}")
        else:
            tasks.append(task)
    root = Path(root).expanduser().resolve()
    seed_list = tuple(range(n_seeds))
    data_flags = _section_flags(exp.flags, ("buffer", "agent", "env"))  # env: its rules
    generator = _buffer_generator(preset, data_flags)
    datasets: dict[str, Cell] = {}

    def dataset_cell(source: str, track: str, dynamics: str, seed: int, data: Data) -> Cell:
        argv = ["build-buffer", "--preset", preset, "--buffer.sim_tracks"]
        argv += [track] if source == "target" else []
        argv += ["--buffer.ode_tracks"] + ([track] if source == "ode" else [])
        if source == "ode" and dynamics != "ode":
            argv += ["--buffer.ode_dynamics", dynamics]
        extra = data.ode_flags if source == "ode" else ()
        argv += [*extra, "--finetune.track", track, *data_flags]
        tag = f"{source}-{track}" + ("" if dynamics in ("ode", "target") else f"-{dynamics}")
        tag += f"-{data.ode_tag}" if extra and data.ode_tag else ""
        cid = f"datasets/{tag}-{_hash(argv)}/seed-{seed}"
        if cid not in datasets:
            s = _dataset_seed(seed, source, track, dynamics)
            full = (*_repo_files(argv), "--run-dir", str(root / cid), "--seed", str(s))
            datasets[cid] = Cell("dataset", cid, full, seed, resources={"num_cpus": 1})
        return datasets[cid]

    runs = []
    owners: dict[tuple, str] = {}  # (method, stage B's argv, slots) -> whose stage B is used
    donors = finished_run_cells(root)
    episode_flags = _episode_flags(tasks, preset)
    plan_ids: set[str] = set()
    for row in rows:
        for task in tasks:
            for seed in seed_list:
                d = row.data
                specs = [("target", t, "target", 1.0) for t in _split_tracks(d.sim, task.family)]
                specs += [("ode", t, d.ode_dynamics, d.ode_fraction)
                          for t in _split_tracks(d.ode, task.family)]  # fmt: skip
                needs, entries = [], []
                for source, track, dyn, frac in specs:
                    dcell = dataset_cell(source, track, dyn, seed, d)
                    needs.append(dcell.id)
                    for name in dataset_names(source, track, generator):
                        rel = f"{dcell.id}/datasets/{name}"
                        entries.append(rel if frac >= 1.0 else f"{rel}:{frac:g}")
                argv = [*method_command(row.method), "--preset", preset,
                        "--finetune.track", task.track, "--finetune.surface", task.surface,
                        *episode_flags[task.name],
                        "--buffer.sim_tracks", "--buffer.ode_tracks", "--buffer.datasets",
                        *entries, *exp.flags, *row.flags]  # fmt: skip
                same = [a.replace(f"/seed-{seed}/", "/") if a in entries else a for a in argv]
                cid = f"cells/{row.method}-{task.name}-{_hash(same)}/seed-{seed}"
                full = [str(root / e) if e in entries else e for e in argv]
                full += ["--run-dir", str(root / cid), "--seed", str(seed)]
                plan_ids.add(cid)
                after: tuple[str, ...] = ()
                if row.method in ADOPTS_PRETRAINED:  # the same stage B for every task's cell
                    data_tracks = frozenset(t for _, t, _, _ in specs)
                    method = flag_value(full, "--method", "pia")
                    key = (method, pretraining_argv(full), data_tracks | {task.track})
                    if key not in owners:
                        owners[key] = _finished_donor(donors, key, data_tracks, cid) or cid
                    owner = owners[key]
                    if owner != cid:
                        after = (owner,) if owner in plan_ids else ()
                        full += ["--reuse-pretrained", str(root / owner)]
                res = {"num_cpus": cpus_per_cell, "num_gpus": gpus_per_cell}
                runs.append(Cell("run", cid, tuple(full), seed, tuple(needs), row=row.label,
                                 task=task.name, resources=res, after=after))  # fmt: skip
    cells = (*datasets.values(), *{c.id: c for c in runs}.values())
    for track in sorted({t.track for t in tasks} | {_track_of(c) for c in datasets.values()}):
        try:
            load_track(track)
        except (ValueError, FileNotFoundError, OSError) as err:
            msg = f"experiment {exp.name!r}: track {track!r} does not load ({err})"
            raise ValueError(msg) from None
    configs = {c.argv: validate_argv(c.argv, f"cell {c.id}")
               for c in {c.argv: c for c in cells}.values()}  # fmt: skip
    check_made_by_this_config(cells, configs)
    return Plan(exp, preset, seed_list, root, tuple(rows), tuple(tasks), cells, tuple(notes))


def pretraining_argv(argv: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """A run cell's command without what its stage B does not read (pia.pipeline.reuse:
    `finetune.*`, the agent's planning-only fields) and without its run directory and
    `--reuse-pretrained`: two cells with the same one (and the same track slots) pretrain
    the same weights, whichever experiment they belong to."""
    from pia.pipeline.reuse import NOT_READ_BY_PRETRAINING, read_by_pretraining

    out, keep = [], True
    for item in argv:
        if item.startswith("--"):
            section, _, name = item[2:].partition(".")
            if name:
                keep = read_by_pretraining(section, name)
            else:
                unread = NOT_READ_BY_PRETRAINING.get(section, ()) is None
                keep = not unread and section not in ("run-dir", "reuse-pretrained")
        if keep:
            out.append(item)
    return tuple(out)


def flag_value(argv, flag: str, default: str | None = None) -> str | None:
    """The value after `flag` in a command; `default` where the flag is absent (the
    pipeline method of a `cli.py run` command: `flag_value(argv, "--method", "pia")`,
    PIA-MBRL-AC being 'pia' without ODE data)."""
    argv = list(argv)
    return argv[argv.index(flag) + 1] if flag in argv else default


def finished_run_cells(root: Path) -> dict[tuple, list[tuple[str, str]]]:
    """Finished run cells under ROOT/cells, of every experiment sharing the root:
    (method, `pretraining_argv`) -> [(finetuning track, cell id)], from their cell.json."""
    out: dict[tuple, list[tuple[str, str]]] = {}
    for path in sorted((root / "cells").glob("*/seed-*/cell.json")):
        try:
            argv = json.loads(path.read_text())["argv"]
            track = flag_value(argv, "--finetune.track")
            method = flag_value(argv, "--method", "pia")
        except (OSError, ValueError, KeyError, IndexError, TypeError):
            continue  # unreadable: its cell is redone, never a donor
        if track is None:
            continue
        cid = str(path.parent.relative_to(root))
        out.setdefault((method, pretraining_argv(argv)), []).append((track, cid))
    return out


def _finished_donor(donors: dict, key: tuple, data_tracks: frozenset, cid: str) -> str | None:
    """A finished cell (maybe of another experiment) whose stage B `key`'s cells can take:
    the same method and stage B command (so the same datasets), and the same track slots;
    `cid` itself when it is one of them (a finished cell keeps its own stage B)."""
    method, argv, slots = key
    found = [other for track, other in donors.get((method, argv), ())
             if data_tracks | {track} == slots]  # fmt: skip
    return cid if cid in found else (found[0] if found else None)


def _track_of(cell: Cell) -> str:
    return flag_value(cell.argv, "--finetune.track")


def plan_json(plan: Plan) -> dict:
    """What ROOT/experiment-<name>.json records (provenance; rewritten on each start)."""
    return json.loads(
        json.dumps(
            {
                "experiment": plan.experiment.name,
                "title": plan.experiment.title,
                "preset": plan.preset,
                "seeds": list(plan.seeds),
                "notes": list(plan.notes),
                "cells": [
                    {"id": c.id, "kind": c.kind, "row": c.row, "task": c.task, "seed": c.seed,
                     "needs": list(c.needs), "after": list(c.after), "argv": list(c.argv)}
                    for c in plan.cells
                ],
            }
        )
    )  # fmt: skip
