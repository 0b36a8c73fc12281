"""The standing-start table of issue 14: one row per run directory, then per variant the mean
and range over its seeds.

A run directory holds its finetuning episodes (RUN/episodes/finetune-*.json) and, when
`bench/tdmpc2_racing.py --start line --out RUN/rest_eval.json` was run on it, the distance its
pretrained and finetuned planners drive from rest beside a random policy on the same starts.
An evidence directory of reference/figures/standing_start/ (the episodes beside
run_config.json) reads the same. Directories are grouped into variants by the name before
`-s<seed>` (runs/e1-s0, runs/e1-s1 -> e1), in the order given; `--png` draws each seed's laps,
failures and first lap per variant, so the spread between seeds is seen beside the spread
between variants. `--base VARIANT` adds the ablation view: each other variant's change
against the base run of the same seed (laps, failures, distance from rest after finetuning),
seed by seed, since with 3 seeds a per-seed sign says more than a mean.

    python bench/standing_start_table.py runs/e*-s* [--md reference/figures/standing_start.md]
    python bench/standing_start_table.py reference/figures/standing_start/{mini,floor}-s? \
        --png reference/figures/standing_start/mini_rounds.png
    python bench/standing_start_table.py runs/{t5,prop,noterm}-s? --base t5
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np


def is_run(path: Path) -> bool:
    """A run directory (config.json) or an evidence directory (run_config.json)."""
    return (path / "config.json").exists() or (path / "run_config.json").exists()


def require_runs(paths: list[str]) -> None:
    """SystemExit naming every path that is not a run or evidence directory."""
    missing = [r for r in paths if not is_run(Path(r))]
    if missing:
        raise SystemExit(f"not a run or evidence directory (no config.json or "
                         f"run_config.json): {', '.join(missing)}")  # fmt: skip


def episode_files(run: Path) -> list[Path]:
    """The finetuning episode summaries, in order: RUN/episodes/ or, in an evidence
    directory, beside run_config.json."""
    folder = run / "episodes" if (run / "episodes").is_dir() else run
    return sorted(folder.glob("finetune-*.json"))


def run_row(run: Path) -> dict:
    episodes = [json.loads(p.read_text()) for p in episode_files(run)]
    laps = [int(e.get("lap_count", 0)) for e in episodes]
    first_lap = next((i + 1 for i, n in enumerate(laps) if n > 0), None)
    failures = sum(bool(e.get("terminated")) for e in episodes)
    row = {
        "run": run.name,
        "episodes": len(episodes),
        "laps": int(sum(laps)),
        "first_lap_episode": first_lap,
        "failures": failures,
        "distance_m_mean": float(np.mean([e.get("distance_m", 0.0) for e in episodes]))
        if episodes
        else float("nan"),
        "best_lap_s": min(
            (e["best_lap_s"] for e in episodes if e.get("best_lap_s") is not None), default=None
        ),
    }
    rest = run / "rest_eval.json"
    if rest.exists():
        rows = json.loads(rest.read_text())["rows"]
        for name, r in rows.items():
            if name.startswith("random"):
                row["rest_random_m"] = r["distance_mean_m"]
            elif "pretrained (MPPI" in name:
                row["rest_pretrained_m"] = r["distance_mean_m"]
            elif "finetune-latest (MPPI" in name:
                row["rest_finetuned_m"] = r["distance_mean_m"]
    return row


def variant(name: str) -> str:
    return re.sub(r"-s\d+$", "", name)


def seed_of(name: str) -> int | None:
    """The seed a run directory's name ends in (`-s<seed>`), or None."""
    m = re.search(r"-s(\d+)$", name)
    return int(m.group(1)) if m else None


def by_variant(rows: list[dict]) -> dict[str, list[dict]]:
    """Rows grouped by variant, variants and seeds in the order given."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(variant(r["run"]), []).append(r)
    return groups


COLUMNS = [
    ("episodes", "ep"),
    ("laps", "laps"),
    ("first_lap_episode", "1st lap ep"),
    ("failures", "failures"),
    ("distance_m_mean", "m / episode"),
    ("best_lap_s", "best lap s"),
    ("rest_random_m", "rest: random m"),
    ("rest_pretrained_m", "rest: pretrained m"),
    ("rest_finetuned_m", "rest: finetuned m"),
]


def fmt(v) -> str:
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "-"
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def table(rows: list[dict]) -> str:
    head = "| run | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 1)]
    for r in rows:
        lines.append(f"| {r['run']} | " + " | ".join(fmt(r.get(k)) for k, _ in COLUMNS) + " |")
    groups = by_variant(rows)
    lines += ["", "| variant (seeds) | laps / failures / episodes, all seeds | "
              + " | ".join(c[1] for c in COLUMNS) + " |"]  # fmt: skip
    lines.append("|" + "---|" * (len(COLUMNS) + 2))
    for name, rs in groups.items():
        totals = "{} / {} / {}".format(*(sum(r[k] for r in rs) for k in TOTALS))
        cells = []
        for k, _ in COLUMNS:
            vals = [r[k] for r in rs if r.get(k) is not None]
            if not vals:
                cells.append("-")
            elif len(vals) == 1:
                cells.append(fmt(vals[0]))
            else:  # mean [min, max] over seeds; with 3 seeds an interval would be no tighter
                cells.append(f"{np.mean(vals):.1f} [{min(vals):.4g}, {max(vals):.4g}]")
        lines.append(f"| {name} ({len(rs)}) | {totals} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


TOTALS = ("laps", "failures", "episodes")

PAIRED = (("laps", "laps"), ("failures", "failures"), ("rest_finetuned_m", "rest: finetuned m"))
"""What the ablation view compares with the base run of the same seed."""


def paired_table(rows: list[dict], base: str) -> str:
    """Per variant other than `base`: for each quantity of PAIRED, 'variant - base' per seed
    (seeds in order) and the sum over the seeds both have; a seed the base lacks is
    refused, since an unpaired seed would compare other starts."""
    groups = by_variant(rows)
    if base not in groups:
        raise SystemExit(f"--base {base}: no run directory of that variant among "
                         f"{', '.join(groups)}")  # fmt: skip
    unnamed = [r["run"] for r in rows if seed_of(r["run"]) is None]
    if unnamed:
        raise SystemExit(f"--base {base}: the seed of {', '.join(unnamed)} is not in its name "
                         "(it must end in -s<seed>)")  # fmt: skip
    base_by_seed = {seed_of(r["run"]): r for r in groups[base]}
    head = "| variant - " + base + " (seeds) | " + " | ".join(
        f"{label}: per seed | {label}: sum" for _, label in PAIRED) + " |"  # fmt: skip
    lines = [head, "|" + "---|" * (2 * len(PAIRED) + 1)]
    for name, rs in groups.items():
        if name == base:
            continue
        unpaired = [r["run"] for r in rs if seed_of(r["run"]) not in base_by_seed]
        if unpaired:
            raise SystemExit(f"--base {base}: no base run for the seed of {', '.join(unpaired)}")
        seeds = sorted(seed_of(r["run"]) for r in rs)
        by_seed = {seed_of(r["run"]): r for r in rs}
        cells = []
        for key, _ in PAIRED:
            deltas = [by_seed[s].get(key) - base_by_seed[s].get(key)
                      if by_seed[s].get(key) is not None and base_by_seed[s].get(key) is not None
                      else None for s in seeds]  # fmt: skip
            cells.append(", ".join("-" if d is None else f"{d:+.0f}" for d in deltas))
            known = [d for d in deltas if d is not None]
            cells.append(f"{sum(known):+.0f}" if known else "-")
        seed_list = ", ".join(str(s) for s in seeds)
        lines.append(f"| {name} ({seed_list}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(rows: list[dict], path: Path, labels: dict[str, str] | None = None) -> None:
    """Per variant (x), each seed's laps, failures and first lap (markers, one per seed, jittered
    apart), the variant's mean as a bar; a seed without a lap is drawn above the last episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = by_variant(rows)
    names = list(groups)
    most = max(r["episodes"] for r in rows)
    panels = [("laps", "laps (all episodes)"), ("failures", "failures"),
              ("first_lap_episode", "first lap: episode")]  # fmt: skip
    fig, axes = plt.subplots(1, 3, figsize=(4 + 1.3 * len(names), 3.6), sharex=True)
    for ax, (key, title) in zip(axes, panels, strict=True):
        for i, name in enumerate(names):
            rs = groups[name]
            vals = [r[key] if r[key] is not None else most + 1 for r in rs]
            offsets = np.linspace(-0.15, 0.15, len(rs)) if len(rs) > 1 else [0.0]
            ax.bar(i, np.mean(vals), width=0.6, color="0.88", zorder=0)
            never = [r[key] is None for r in rs]
            ax.scatter(i + np.asarray(offsets), vals, c=["C3" if n else "C0" for n in never],
                       marker="o", s=22, zorder=2)  # fmt: skip
        if key == "first_lap_episode":
            ax.axhline(most + 1, color="C3", lw=0.6, ls=":")
            ax.text(len(names) - 0.5, most + 1, "never", color="C3", ha="right", va="bottom",
                    fontsize=8)  # fmt: skip
        ax.set_title(title, fontsize=10)
        ticks = [(labels or {}).get(n, n) for n in names]
        ax.set_xticks(range(len(names)), ticks, rotation=30, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    note = f"a seed that never laps (red) counts as episode {most + 1}"
    fig.suptitle(f"each dot one seed ({most} finetuning episodes at most), bar: mean over "
                 f"seeds;\n{note}", fontsize=9)  # two lines: a narrow figure cuts one  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_labels(items: list[str]) -> dict[str, str]:
    """--label VARIANT=TEXT items -> {variant: text}; SystemExit naming a malformed one."""
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name or not text:
            raise SystemExit(f"--label {item!r}: expected VARIANT=TEXT")
        out[name] = text
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--md", default=None, help="also write the table here")
    ap.add_argument("--png", default=None, help="also draw the seeds of each variant here")
    ap.add_argument("--label", action="append", default=[], metavar="VARIANT=TEXT",
                    help="the figure's name for a variant (repeatable)")  # fmt: skip
    ap.add_argument("--base", default=None,
                    help="a variant: each other one's change against it, seed by seed")  # fmt: skip
    args = ap.parse_args(argv)
    labels = parse_labels(args.label)  # a malformed flag stops before any work
    require_runs(args.runs)
    rows = [run_row(Path(r)) for r in args.runs]
    text = table(rows)
    if args.base:
        text += "\n\n" + paired_table(rows, args.base)
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")
    if args.png:
        figure(rows, Path(args.png), labels)


if __name__ == "__main__":
    main()
