"""Plots of an experiment (optional extra `plot`: matplotlib), per task:

ROOT/tables/<experiment>/bars-<task>.png      each Appendix E metric: bars of the mean
                                              per row, 95 % bootstrap interval whiskers
ROOT/tables/<experiment>/curves-<task>.png    episode return per finetuning episode:
                                              mean over seeds, band = 95 % interval
ROOT/tables/<experiment>/failures-<task>.png  crash and low-speed end points of every
                                              seed on the track map, one panel per row
ROOT/tables/<experiment>/orderings.png        P(PIA-MBRL-ODE better) with its interval per
                                              task and row, one panel per metric, coloured
                                              by the paper's direction (pia.experiments.orderings)
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pia.experiments.plan import Plan
from pia.experiments.runner import DONE, cell_state
from pia.experiments.stats import summarize
from pia.pipeline.report import COLUMNS


def _summaries(plan: Plan, row: str, task: str) -> list[list[dict]]:
    """Stage C episode summaries of each finished seed of (row, task)."""
    return [c.episodes() for c in plan.run_cells(row, task) if cell_state(c) == DONE]


def plot(plan: Plan, rows: list[dict], out: Path | None = None) -> list[str]:
    """Write the plots from aggregate()'s csv rows; returns the files. ImportError without
    matplotlib (the caller says so and goes on)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pia.track import load_track

    out = out or plan.root / "tables" / plan.experiment.name
    files = []
    labels = [r.label for r in plan.rows]
    for task in plan.tasks:
        fig, axes = plt.subplots(1, len(COLUMNS) - 1, figsize=(3.0 * (len(COLUMNS) - 1), 3.4))
        for ax, (title, key) in zip(axes, COLUMNS[1:], strict=True):
            stats = {r["row"]: r for r in rows if r["task"] == task.name and r["metric"] == key}
            means = np.array([stats[lb]["mean"] for lb in labels], float)
            lo = np.array([stats[lb]["ci_low"] for lb in labels], float)
            hi = np.array([stats[lb]["ci_high"] for lb in labels], float)
            x = np.arange(len(labels))
            ax.bar(x, np.nan_to_num(means), color="C0", alpha=0.7)
            ax.errorbar(x, means, yerr=[means - lo, hi - means], fmt="none", ecolor="k")
            for xi in x[np.isnan(means)]:  # no finite value: the table's 'Fail' / '–'
                ax.text(xi, 0.0, "Fail" if key == "best_lap_s" else "–", ha="center")
            ax.set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
            ax.set_title(title, fontsize=8)
        fig.suptitle(f"{plan.experiment.name}: {task.name} (paper {task.paper})")
        fig.tight_layout()
        files.append(_save(fig, out / f"bars-{task.name}.png", plt))

        fig, ax = plt.subplots(figsize=(6, 4))
        for i, label in enumerate(labels):
            runs = _summaries(plan, label, task.name)
            if not runs:
                continue
            length = max(len(r) for r in runs)
            ret = np.full((len(runs), length), np.nan)  # (seeds, episodes)
            for j, r in enumerate(runs):
                ret[j, : len(r)] = [s.get("episode_return", math.nan) for s in r]
            st = [summarize(ret[:, e], reps=500) for e in range(length)]
            ep = np.arange(1, length + 1)
            ax.plot(ep, [s["mean"] for s in st], color=f"C{i}", label=f"{label} ({len(runs)})")
            ax.fill_between(ep, [s["ci_low"] for s in st], [s["ci_high"] for s in st],
                            color=f"C{i}", alpha=0.2)  # fmt: skip
        ax.set(xlabel="finetuning episode", ylabel="episode return",
               title=f"{task.name}: mean over seeds, 95 % interval")  # fmt: skip
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        files.append(_save(fig, out / f"curves-{task.name}.png", plt))

        track = load_track(task.track)
        fig, axes = plt.subplots(1, len(labels), figsize=(4.2 * len(labels), 4.2), squeeze=False)
        for ax, label in zip(axes[0], labels, strict=True):
            for border in (track.left_border_xy, track.right_border_xy):
                ax.plot(border[:, 0], border[:, 1], "k-", lw=0.6)
            eps = [s for r in _summaries(plan, label, task.name) for s in r]
            for reason, marker in (("crash", "rx"), ("low_speed", "mo")):
                pts = [(s["end_x_m"], s["end_y_m"]) for s in eps if s.get("reason") == reason]
                if pts:
                    xs, ys = zip(*pts, strict=True)
                    ax.plot(xs, ys, marker, ms=6, label=f"{reason} ({len(pts)})")
            ax.set_aspect("equal")
            ax.set_title(label if eps else f"{label} (not run)", fontsize=9)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7, loc="best")
        fig.suptitle(f"failure locations, all seeds: {task.name}")
        files.append(_save(fig, out / f"failures-{task.name}.png", plt))
    return files


PAPER_COLOURS = {"better": "C2", "worse": "C3", "tie": "0.5", "n/a": "0.5", "": "k"}
"""Colour of a comparison by the paper's direction: green where the paper has PIA-MBRL-ODE
ahead, red where behind, grey for a tie or no value, black for 'all tasks'."""


def plot_orderings(order: list[dict], out: Path, title: str) -> list[str]:
    """orderings.png from pia.experiments.orderings rows (none: no file): a point per (task,
    row compared) at P(better), a line for its interval, the 0.5 of a tie dashed."""
    if not order:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = list(dict.fromkeys(r["metric"] for r in order))
    names = dict((k, c) for c, k in COLUMNS[1:])
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics), 0.8 + 0.28 * len(
        [r for r in order if r["metric"] == metrics[0]])), sharey=True, squeeze=False)  # fmt: skip
    for ax, key in zip(axes[0], metrics, strict=True):
        rows = [r for r in order if r["metric"] == key]
        y = np.arange(len(rows))[::-1]
        for yi, r in zip(y, rows, strict=True):
            colour = PAPER_COLOURS.get(r["paper"], "0.5")
            ax.plot([r["ci_low"], r["ci_high"]], [yi, yi], color=colour, lw=2)
            ax.plot([r["p_improvement"]], [yi], "o", color=colour, ms=4)
        ax.axvline(0.5, color="k", ls="--", lw=0.8)
        ax.set_xlim(-0.05, 1.05)
        ax.set_yticks(y, [f"{r['task']}: {r['other']}" for r in rows], fontsize=7)
        ax.set_title(names.get(key, key), fontsize=8)
        ax.set_xlabel("P(better)", fontsize=7)
    fig.suptitle(f"{title}: green = the paper has it ahead, red = behind, grey = tie", fontsize=9)
    fig.tight_layout()
    return [_save(fig, out / "orderings.png", plt)]


def _save(fig, path: Path, plt) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)
