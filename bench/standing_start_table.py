"""The standing-start table of issue 14: one row per run directory, then per variant the mean
and range over its seeds.

A run directory holds its finetuning episodes (RUN/episodes/finetune-*.json) and, when
`bench/tdmpc2_racing.py --start line --out RUN/rest_eval.json` was run on it, the distance its
pretrained and finetuned planners drive from rest beside a random policy on the same starts.
Run directories are grouped into variants by the name before `-s<seed>` (runs/e1-s0,
runs/e1-s1 -> e1).

    python bench/standing_start_table.py runs/e*-s* [--md reference/figures/standing_start.md]
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np


def run_row(run: Path) -> dict:
    episodes = [json.loads(p.read_text()) for p in sorted((run / "episodes").glob("finetune-*"))]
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
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(variant(r["run"]), []).append(r)
    lines += ["", "| variant (seeds) | " + " | ".join(c[1] for c in COLUMNS) + " |"]
    lines.append("|" + "---|" * (len(COLUMNS) + 1))
    for name, rs in groups.items():
        cells = []
        for k, _ in COLUMNS:
            vals = [r[k] for r in rs if r.get(k) is not None]
            if not vals:
                cells.append("-")
            elif len(vals) == 1:
                cells.append(fmt(vals[0]))
            else:  # mean [min, max] over seeds; with 3 seeds an interval would be no tighter
                cells.append(f"{np.mean(vals):.1f} [{min(vals):.4g}, {max(vals):.4g}]")
        lines.append(f"| {name} ({len(rs)}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--md", default=None, help="also write the table here")
    args = ap.parse_args()
    rows = [run_row(Path(r)) for r in args.runs if (Path(r) / "config.json").exists()]
    text = table(rows)
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")


if __name__ == "__main__":
    main()
