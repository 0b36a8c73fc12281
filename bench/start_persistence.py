"""Does finetuning keep a zero-shot start from rest? A cross-tabulation of committed evidence.

Reads every evidence directory of reference/figures/standing_start/ (or the directories given)
that holds both `rest_eval.json` (bench/tdmpc2_racing.py --start line: the pretrained and the
finetuned planner driven from rest without exploration, 8 cars) and the finetuning episodes,
and splits the runs by whether the *pretrained* planner drives from rest (mean distance >=
`--drive-m`, default 750 m: half of what 30 s allow; the distances are bimodal, a crash
in the first corner or most of the cap: no committed rest evaluation of a planner lies
between 641 and 885 m, 2026-12-25). Per group: runs, how many lap
in finetuning episode 0 (zero-shot with finetuning's exploration), the laps of the later
episodes (after the first updates), and how many finetuned planners drive from rest; with a
two-sided Fisher exact test of "finetuned drives" against "pretrained drives" (runs forked
from one pretraining are counted apart, so the test reads as a description, not an
inference on independent samples; the distinct pretrainings are counted). Runs without
finetuning updates (`finetune.updates_per_step 0`) are left out: they are the control.

    python bench/start_persistence.py
    python bench/start_persistence.py --skip-prefix mt5 --json out.json
"""

from __future__ import annotations

import argparse
import json
from math import comb
from pathlib import Path

EVIDENCE = Path(__file__).resolve().parent.parent / "reference" / "figures" / "standing_start"


def _mppi(rows: dict, checkpoint: str) -> dict | None:
    hits = [v for k, v in rows.items() if k.startswith(f"tdmpc2 {checkpoint} (MPPI")]
    return hits[0] if hits else None


def read_run(folder: Path) -> dict | None:
    """One run's record, or None where the evidence is incomplete or has no updates."""
    rest = folder / "rest_eval.json"
    episodes = sorted(folder.glob("finetune-*.json"))
    if not rest.exists() or not episodes:
        return None
    rows = json.loads(rest.read_text())["rows"]
    pre, fin = _mppi(rows, "pretrained"), _mppi(rows, "finetune-latest")
    if pre is None or fin is None:
        return None
    config = folder / "run_config.json"
    if config.exists():
        updates = json.loads(config.read_text())["finetune"].get("updates_per_step")
        if updates == 0:
            return None
    laps = [json.loads(p.read_text())["lap_count"] > 0 for p in episodes]
    return {"run": folder.name, "pretrained_m": pre["distance_mean_m"],
            "finetuned_m": fin["distance_mean_m"], "episode0_laps": laps[0],
            "later_laps": sum(laps[1:]), "later_episodes": len(laps) - 1}  # fmt: skip


def fisher_two_sided(a: int, b: int, c: int, d: int) -> float:
    """Fisher's exact test of the 2x2 table [[a, b], [c, d]] (two-sided, by probability)."""
    n, row, col = a + b + c + d, a + b, a + c

    def prob(x: int) -> float:
        return comb(row, x) * comb(n - row, col - x) / comb(n, col)

    observed = prob(a)
    lo, hi = max(0, col - (n - row)), min(row, col)
    return min(1.0, sum(p for x in range(lo, hi + 1) if (p := prob(x)) <= observed * (1 + 1e-9)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="*", type=Path, help="evidence directories (default: all)")
    p.add_argument("--drive-m", type=float, default=750.0, help="'drives from rest' threshold")
    p.add_argument("--skip-prefix", nargs="*", default=[], help="leave out runs named so")
    p.add_argument("--json", type=Path, default=None, help="write the table here")
    args = p.parse_args()
    folders = args.dirs or sorted(d for d in EVIDENCE.iterdir() if d.is_dir())
    runs = [r for f in folders if (r := read_run(f)) is not None
            if not any(r["run"].startswith(s) for s in args.skip_prefix)]  # fmt: skip
    if not runs:
        raise SystemExit("no run with rest_eval.json and finetuning episodes")
    table = {}
    for drives in (True, False):
        group = [r for r in runs if (r["pretrained_m"] >= args.drive_m) == drives]
        table["pretrained drives" if drives else "pretrained crashes"] = {
            "runs": len(group),
            "episode0_laps": sum(r["episode0_laps"] for r in group),
            "later_laps": sum(r["later_laps"] for r in group),
            "later_episodes": sum(r["later_episodes"] for r in group),
            "finetuned_drives": sum(r["finetuned_m"] >= args.drive_m for r in group),
            # forks of one pretraining share its checkpoint (the same distance to the bit)
            "pretrained_checkpoints": len({r["pretrained_m"] for r in group}),
            "names": [r["run"] for r in group],
        }
    (a, n1), (c, n2) = ((g["finetuned_drives"], g["runs"]) for g in table.values())
    p_value = fisher_two_sided(a, n1 - a, c, n2 - c)
    print(f"{len(runs)} runs with finetuning updates; 'drives' = mean distance from rest "
          f">= {args.drive_m:.0f} m (8 cars, 30 s)")  # fmt: skip
    print(f"{'group':20s} {'runs':>5s} {'pretrainings':>13s} {'ep 0 laps':>10s} "
          f"{'later laps':>12s} {'finetuned drives':>17s}")  # fmt: skip
    for name, g in table.items():
        later = f"{g['later_laps']}/{g['later_episodes']}"
        print(f"{name:20s} {g['runs']:5d} {g['pretrained_checkpoints']:13d} "
              f"{g['episode0_laps']:10d} {later:>12s} {g['finetuned_drives']:17d}")  # fmt: skip
    print(f"Fisher exact, finetuned drives vs pretrained drives: p = {p_value:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"drive_m": args.drive_m, "groups": table,
                                         "fisher_p": p_value}, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
