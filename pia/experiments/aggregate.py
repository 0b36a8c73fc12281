"""Appendix E metrics per row and task over seeds, in the paper's table layout.

For each (row, task): every metric of pia.env.metrics.episode_metrics, computed from each
finished cell's finetuning episodes (RUN/episodes/finetune-*.json, the numbers behind its
RUN/report/appendix_e.csv, unrounded), as the mean over seeds with a 95 % bootstrap interval
(pia.experiments.stats), beside the paper's value (reference/paper_results.csv). Summary
tables in the layout of Tables 1 and 2 (tasks x methods) add an 'Average' row over tasks
with a stratified-bootstrap interval and, with 4 or more runs, the IQM.

    ROOT/tables/<experiment>/<experiment>.md   per-task tables (Table 7 layout), summaries
    ROOT/tables/<experiment>/<experiment>.csv  one line per (task, row, metric)
    ROOT/tables/<experiment>/per_seed.csv      one line per (task, row, seed): raw metrics
    ROOT/tables/<experiment>/orderings.csv     PIA-MBRL-ODE against each row
                                               (pia.experiments.orderings)
    ROOT/tables/<experiment>/surface_loss.csv  lap time lost to each dusty / green surface
                                               per row, share of PIA-MBRL-ODE's loss closed
                                               (pia.experiments.surface_loss)
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from pia.experiments.definitions import Task
from pia.experiments.methods import METHODS
from pia.experiments.orderings import markdown as ordering_markdown
from pia.experiments.orderings import orderings, reference_row
from pia.experiments.paper import paper_value
from pia.experiments.plan import Cell, Plan
from pia.experiments.runner import DONE, cell_state
from pia.experiments.stats import summarize
from pia.experiments.surface_loss import markdown as loss_markdown
from pia.experiments.surface_loss import surface_losses
from pia.pipeline.report import COLUMNS

METRICS = ("best_lap_s", "best_reward", "episodes_to_first_success", "failures", "crashes",
           "low_speed", "miles_per_failure", "total_miles", "episodes", "laps")  # fmt: skip
"""Every key of episode_metrics; the first seven are the paper's columns."""


def cell_metrics(cell: Cell) -> dict[str, float]:
    from pia.env.metrics import episode_metrics

    return episode_metrics(cell.episodes())


def collect(plan: Plan) -> dict[tuple[str, str], dict[int, dict[str, float]]]:
    """{(row label, task name): {seed: metrics}} of the finished run cells."""
    out: dict = {}
    for row in plan.rows:
        for task in plan.tasks:
            out[(row.label, task.name)] = {
                c.seed: cell_metrics(c) for c in plan.run_cells(row.label, task.name)
                if cell_state(c) == DONE
            }  # fmt: skip
    return out


def _fmt(key: str, s: dict) -> str:
    if s["n"] == 0:
        return "not run"
    if s["n_finite"] == 0:
        return "Fail" if key == "best_lap_s" else "–"
    text = f"{s['mean']:.2f} [{s['ci_low']:.2f}, {s['ci_high']:.2f}]"
    return text + (f" ({s['n_finite']}/{s['n']})" if s["n_finite"] < s["n"] else "")


def _driver_note(plan: Plan, task: Task) -> str:
    """pia.pipeline.report.no_lap_note where the reference driver, run on the same starts in
    a finished cell of `task` (its baselines.json), times no lap within the episode cap."""
    import json

    from pia.env.metrics import episode_metrics
    from pia.pipeline.report import no_lap_note

    for cell in (c for c in plan.cells if c.kind == "run" and c.task == task.name):
        path = cell.run_dir / "baselines.json"
        if cell_state(cell) != DONE or not path.exists():
            continue
        try:
            driver = json.loads(path.read_text()).get("reference driver")
            config = json.loads((cell.run_dir / "config.json").read_text())
            steps = int(config["finetune"]["max_episode_steps"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if driver is None:
            continue
        return "" if episode_metrics(driver)["laps"] else no_lap_note(task.track, steps)
    return ""


def _paper_model(plan: Plan, label: str) -> tuple[str, str]:
    return next(r.paper for r in plan.rows if r.label == label)


def aggregate(plan: Plan, out: Path | None = None, reps: int = 2000) -> dict:
    """Write the tables of `plan` (finished cells only; the others count as 'not run').
    Returns {'files': [...], 'rows': [csv dicts]}."""
    out = out or plan.root / "tables" / plan.experiment.name
    out.mkdir(parents=True, exist_ok=True)
    data = collect(plan)
    lines = [f"# {plan.experiment.title}", "",
             f"Preset `{plan.preset}`, seeds {list(plan.seeds)}. Each cell: mean over seeds "
             "[95 % bootstrap interval] (finite/seeds where some seeds failed); the row "
             "below each: the paper's value for the task it stands for.", ""]  # fmt: skip
    lines += [f"- {n}" for n in plan.notes] + ([""] if plan.notes else [])
    csv_rows, seed_rows = [], []
    header = [c for c, _ in COLUMNS]
    for task in plan.tasks:
        lines += [f"## {task.name} (paper: {task.paper})", ""]
        lines += [f"Note: {n}", ""] if (n := _driver_note(plan, task)) else []
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for row in plan.rows:
            per_seed = data[(row.label, task.name)]
            cells = [row.label]
            for key in METRICS:
                vals = np.array([m[key] for m in per_seed.values()], float)
                s = summarize(vals, reps=reps, seed=0)
                table, model = row.paper
                pv = paper_value(table, task.paper, model, key)
                csv_rows.append({"experiment": plan.experiment.name, "task": task.name,
                                 "paper_task": task.paper, "row": row.label,
                                 "method": row.method, "metric": key, **s,
                                 "paper_table": table, "paper_value": pv})  # fmt: skip
                if key in dict(COLUMNS[1:]).values():
                    cells.append(_fmt(key, s))
            lines.append("| " + " | ".join(cells) + " |")
            table, model = row.paper
            ref = [paper_value(table, task.paper, model, k) or "n/a" for _, k in COLUMNS[1:]]
            lines.append(f"| ↳ paper ({table}, {task.paper}: {model}) | " + " | ".join(ref) + " |")
            for seed, m in sorted(per_seed.items()):
                seed_rows.append({"task": task.name, "row": row.label, "seed": seed, **m})
        lines.append("")
    for table, key in plan.experiment.summaries:
        lines += _summary(plan, data, table, key, reps)
    ref = reference_row(plan.rows)
    labels = [r.label for r in plan.rows]
    losses = surface_losses(plan.tasks, labels, data, ref.label, reps) if ref else []
    lines += loss_markdown(losses, ref.label if ref else "")
    order = orderings(plan, data, reps=reps)
    lines += ordering_markdown(order)
    md = out / f"{plan.experiment.name}.md"
    md.write_text("\n".join(lines) + "\n")
    path_csv = out / f"{plan.experiment.name}.csv"
    _write_csv(path_csv, csv_rows)
    path_seeds = out / "per_seed.csv"
    _write_csv(path_seeds, seed_rows, ["task", "row", "seed", *METRICS])
    files = [str(md), str(path_csv), str(path_seeds)]
    if losses:
        path_loss = out / "surface_loss.csv"
        _write_csv(path_loss, losses)
        files.append(str(path_loss))
    if order:
        path_order = out / "orderings.csv"
        _write_csv(path_order, order)
        files.append(str(path_order))
    return {"files": files, "rows": csv_rows, "orderings": order}


def _summary(plan: Plan, data: dict, table: str, key: str, reps: int) -> list[str]:
    """Tasks x methods for one metric (the layout of Tables 1 and 2), with an Average row
    over tasks (stratified bootstrap) and an IQM row."""
    name = dict((k, c) for c, k in COLUMNS[1:])[key]
    cols = [r for r in plan.rows]
    head = ["Task"] + [METHODS[r.method].short for r in cols]
    lines = [f"## {table} layout: {name}", "", "| " + " | ".join(head) + " |",
             "|" + "---|" * len(head)]  # fmt: skip
    for task in plan.tasks:
        cells = [f"{task.name} ({task.paper})"]
        for r in cols:
            s = summarize(np.array([m[key] for m in data[(r.label, task.name)].values()]),
                          reps=reps)  # fmt: skip
            pv = paper_value(table, task.paper, METHODS[r.method].short, key) or "n/a"
            cells.append(f"{_fmt(key, s)} (paper {pv})")
        lines.append("| " + " | ".join(cells) + " |")
    for label, agg in (("Average", "mean"), ("IQM", "iqm")):
        cells = [label]
        for r in cols:
            per_task = [np.array([m[key] for m in data[(r.label, t.name)].values()], float)
                        for t in plan.tasks]  # fmt: skip
            s = summarize(per_task, reps=reps, with_iqm=True)
            if agg == "iqm":
                cells.append(f"{s['iqm']:.2f} [{s['iqm_low']:.2f}, {s['iqm_high']:.2f}]"
                             if "iqm" in s else "– (< 4 runs)")  # fmt: skip
            else:
                pv = paper_value(table, "Average", METHODS[r.method].short, key) or "n/a"
                cells.append(f"{_fmt(key, s)} (paper {pv})")
        lines.append("| " + " | ".join(cells) + " |")
    return lines + ["", "Average and IQM: over every run of every task above (stratified "
                    "bootstrap over seeds within each task); the paper's Average is over its "
                    "five tasks.", ""]  # fmt: skip


def _write_csv(path: Path, rows: list[dict], fields: list[str] | None = None) -> None:
    fields = fields or (list(rows[0]) if rows else ["experiment"])
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v)
                        for k, v in r.items()})  # fmt: skip
