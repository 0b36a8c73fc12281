"""The rolling-start table of issue 14: per run directory, how far its pretrained and
finetuned planners drive from the seeded rolling starts of `bench/tdmpc2_racing.py --start
random` (RUN/rolling_eval.json), then per variant the mean and range over its seeds and, with
`--base VARIANT`, an exact permutation test of each variant against the base.

A run directory holds rolling_eval.json and its finetuning episodes (RUN/episodes/ or, in an
evidence directory of reference/figures/, beside run_config.json). Directories are grouped
into variants by the name before `-s<seed>` (runs/odeE-s0 -> odeE), in the order given. Every
run must have been driven on the same starts (the evaluation's seed, car count, steps, track
and dynamics): a table of other starts is refused, naming the run, since its distances would
not compare.

The test: for the per-seed means of a variant (n seeds) and of the base (m seeds), every one
of the C(n + m, n) ways to split the n + m numbers into two groups of those sizes is drawn;
p is the share of splits whose mean difference (variant - base) is at least the observed one
(one-sided, "the variant drives further"). With 3 seeds against 3 the smallest p is 1/20.

    python bench/rolling_start_table.py runs/ode-s? runs/odeE-s? --base ode \
        --md table.md --png rolling.png
"""

from __future__ import annotations

import argparse
import json
import sys
from itertools import combinations
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from standing_start_table import by_variant, episode_files, parse_labels, require_runs  # noqa: E402

PLANNERS = (("pretrained", "pretrained"), ("finetune-latest", "finetuned"))
"""The evaluation rows compared (`tdmpc2 NAME (MPPI)`) and their names in the table."""

SAME_STARTS = ("seed", "cars", "start", "max_steps")
"""The evaluation arguments that fix the starts (with its track and dynamics); every run of a
table must share them."""


def run_row(run: Path) -> dict:
    """One run's row: per planner the mean / median distance (m) and the cars that ran to the
    time limit; the finetuning episodes that did; the random and driver means of the same
    starts; the evaluation's starts (SAME_STARTS, track, dynamics)."""
    path = run / "rolling_eval.json"
    if not path.exists():
        raise SystemExit(f"{run}: no rolling_eval.json (run `bench/tdmpc2_racing.py --run-dir "
                         f"{run} --start random --out {path}` first)")  # fmt: skip
    try:
        ev = json.loads(path.read_text())
        rows, args = ev["rows"], ev["args"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise SystemExit(f"{path}: not a tdmpc2_racing.py table ({exc})") from exc
    starts = {k: args.get(k) for k in SAME_STARTS} | {k: ev.get(k) for k in ("track", "dynamics")}
    row: dict = {"run": run.name, "starts": starts}
    for name, r in rows.items():
        if name.startswith("random"):
            row["random_m"] = r["distance_mean_m"]
        elif name.startswith("reference driver"):
            row["driver_m"] = r["distance_mean_m"]
    for key, label in PLANNERS:
        r = rows.get(f"tdmpc2 {key} (MPPI)")
        if r is None:
            raise SystemExit(f"{path}: no row 'tdmpc2 {key} (MPPI)' (rows: {', '.join(rows)})")
        row[f"{label}_m"] = r["distance_mean_m"]
        row[f"{label}_median_m"] = r["distance_median_m"]
        row[f"{label}_full"] = int(r.get("reasons", {}).get("time_limit", 0))
    episodes = [json.loads(p.read_text()) for p in episode_files(run)]
    row["episodes"] = len(episodes)
    row["episodes_to_cap"] = sum(e.get("reason") == "time_limit" for e in episodes)
    return row


def check_same_starts(rows: list[dict]) -> None:
    """SystemExit naming the first run whose evaluation starts differ from the first run's."""
    first = rows[0]
    for r in rows[1:]:
        if r["starts"] != first["starts"]:
            diff = [f"{k} {v!r} vs {first['starts'][k]!r}" for k, v in r["starts"].items()
                    if v != first["starts"][k]]  # fmt: skip
            raise SystemExit(f"{r['run']}: evaluated on other starts than {first['run']} "
                             f"({'; '.join(diff)}); its distances would not compare")  # fmt: skip


def permutation_p(a: list[float], b: list[float]) -> float:
    """One-sided exact permutation p of mean(a) - mean(b) >= observed (module docstring)."""
    pooled = np.asarray(list(a) + list(b), dtype=float)
    observed = np.mean(a) - np.mean(b)
    total = pooled.sum()
    hits = splits = 0
    for idx in combinations(range(len(pooled)), len(a)):
        sa = pooled[list(idx)].sum()
        diff = sa / len(a) - (total - sa) / len(b)
        hits += diff >= observed - 1e-9
        splits += 1
    return hits / splits


def table(rows: list[dict], base: str | None = None) -> str:
    lines = ["| run | pretrained m (median; cars full 60 s) | finetuned m (median; cars full "
             "60 s) | finetuning episodes to the cap |", "|---|---|---|---|"]  # fmt: skip
    for r in rows:
        cells = [f"{r[f'{lab}_m']:,.0f} ({r[f'{lab}_median_m']:,.0f}; {r[f'{lab}_full']})"
                 for _, lab in PLANNERS]  # fmt: skip
        lines.append(f"| {r['run']} | {' | '.join(cells)} | {r['episodes_to_cap']} of "
                     f"{r['episodes']} |")  # fmt: skip
    groups = by_variant(rows)
    if base is not None and base not in groups:
        raise SystemExit(f"--base {base}: no run directory of that variant among "
                         f"{', '.join(groups)}")  # fmt: skip
    head = "| variant (seeds) | pretrained m: mean [min, max] | finetuned m: mean [min, max] | " \
           "cars full 60 s, finetuned |"  # fmt: skip
    sep = "|---|---|---|---|"
    if base is not None:
        head += f" p (pretrained > {base}) | p (finetuned > {base}) |"
        sep += "---|---|"
    lines += ["", head, sep]
    for name, rs in groups.items():
        cells = []
        for _, lab in PLANNERS:
            v = [r[f"{lab}_m"] for r in rs]
            cells.append(f"{np.mean(v):,.0f} [{min(v):,.0f}, {max(v):,.0f}]")
        full = sum(r["finetuned_full"] for r in rs)
        line = f"| {name} ({len(rs)}) | {' | '.join(cells)} | {full} of " \
               f"{sum(r['starts']['cars'] or 0 for r in rs)} |"  # fmt: skip
        if base is not None:
            if name == base:
                line += " - | - |"
            else:
                for _, lab in PLANNERS:
                    p = permutation_p([r[f"{lab}_m"] for r in rs],
                                      [r[f"{lab}_m"] for r in groups[base]])  # fmt: skip
                    line += f" {p:.2f} |"
        lines.append(line)
    return "\n".join(lines)


def figure(rows: list[dict], path: Path, labels: dict[str, str] | None = None) -> None:
    """Per variant (x) each seed's pretrained and finetuned mean distance (dots), the variant's
    mean (bar), the random policy and the reference driver on the same starts (lines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = by_variant(rows)
    names = list(groups)
    fig, axes = plt.subplots(1, 2, figsize=(3 + 1.2 * len(names), 3.8), sharey=True)
    for ax, (_, lab) in zip(axes, PLANNERS, strict=True):
        for i, name in enumerate(names):
            vals = [r[f"{lab}_m"] for r in groups[name]]
            off = np.linspace(-0.15, 0.15, len(vals)) if len(vals) > 1 else [0.0]
            ax.bar(i, np.mean(vals), width=0.6, color="0.88", zorder=0)
            ax.scatter(i + np.asarray(off), vals, color="C0", s=22, zorder=2)
        for key, style, text in (("driver_m", "C2", "reference driver"),
                                 ("random_m", "C3", "random policy")):  # fmt: skip
            ax.axhline(rows[0][key], color=style, lw=0.8, ls="--")
            ax.text(len(names) - 0.5, rows[0][key], text, color=style, ha="right",
                    va="bottom", fontsize=8)  # fmt: skip
        ax.set_title(f"{lab} planner", fontsize=10)
        ax.set_xticks(range(len(names)), [(labels or {}).get(n, n) for n in names],
                      rotation=30, ha="right", fontsize=8)  # fmt: skip
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("mean distance from the rolling starts (m)")
    cars, steps = rows[0]["starts"]["cars"], rows[0]["starts"]["max_steps"]
    fig.suptitle(f"each dot one seed ({cars} cars, {steps} steps), bar: mean over seeds",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--base", default=None, help="a variant: each other one tested against it")
    ap.add_argument("--md", default=None, help="also write the table here")
    ap.add_argument("--png", default=None, help="also draw each variant's seeds here")
    ap.add_argument("--label", action="append", default=[], metavar="VARIANT=TEXT",
                    help="the figure's name for a variant (repeatable)")  # fmt: skip
    args = ap.parse_args(argv)
    labels = parse_labels(args.label)  # malformed flags stop before any work
    require_runs(args.runs)
    rows = [run_row(Path(r)) for r in args.runs]
    check_same_starts(rows)
    text = table(rows, args.base)
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")
    if args.png:
        figure(rows, Path(args.png), labels)


if __name__ == "__main__":
    main()
