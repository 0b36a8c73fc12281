"""How far the pretrained planner drives from rest at each kept step of its pretraining.

Reads one or more tables of `bench/tdmpc2_racing.py --snapshots --start line --out J` (one per
seed: the run's `pretrain-step-NNNNNN` checkpoints, kept with `cli.py pretrain --keep-every
N`, each driven from rest on the same seeded starts) and prints, per kept step, the mean and
median distance and the cars that drove a full lap; `--png` draws the mean distance against
the pretraining step, one line per table, with the random policy's distance for scale. The
question it answers (issue 14): is a zero-shot start from rest a stable property of the
pretrained agent, or one that comes and goes between nearby checkpoints?

    python bench/start_over_pretraining.py runs/snap-s0/rest_snapshots.json --png curve.png
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

STEP = re.compile(r"^tdmpc2 pretrain-step-(\d+) \(MPPI")


def curve(table: dict) -> list[tuple[int, dict]]:
    """(step, row) of each snapshot's MPPI row in a tdmpc2_racing table, in step order."""
    rows = [(int(m.group(1)), row) for name, row in table["rows"].items()
            if (m := STEP.match(name))]  # fmt: skip
    if not rows:
        raise SystemExit(
            "no 'tdmpc2 pretrain-step-N (MPPI...)' row: drive the snapshots "
            "with tdmpc2_racing.py --snapshots"
        )
    return sorted(rows, key=lambda r: r[0])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tables", nargs="+", type=Path, help="tdmpc2_racing.py --snapshots JSON")
    p.add_argument("--png", type=Path, default=None, help="draw the curves here")
    args = p.parse_args()
    curves = {}
    for path in args.tables:
        try:
            table = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise SystemExit(f"{path}: not a readable tdmpc2_racing.py table ({err})") from None
        curves[str(path)] = (curve(table), table["rows"].get("random policy"))
        print(f"{path} (start {table['args']['start']}, {table['args']['cars']} cars, "
              f"cap {table['args']['max_steps']} steps)")  # fmt: skip
        print(f"{'step':>7s} {'mean m':>8s} {'median m':>9s} {'laps':>5s}")
        for step, row in curves[str(path)][0]:
            print(f"{step:7d} {row['distance_mean_m']:8.0f} {row['distance_median_m']:9.0f} "
                  f"{row['full_laps_driven']:5d}")  # fmt: skip
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.6))
        for label, (rows, random_row) in curves.items():
            steps = [s for s, _ in rows]
            line = ax.plot(steps, [r["distance_mean_m"] for _, r in rows], "o-", ms=3,
                           label=Path(label).parent.name or label)[0]  # fmt: skip
            if random_row:
                ax.axhline(random_row["distance_mean_m"], color=line.get_color(), ls=":", lw=1)
        ax.set_xlabel("pretraining updates")
        ax.set_ylabel("mean distance from rest (m)")
        ax.set_yscale("symlog", linthresh=10)
        ax.set_ylim(bottom=0)  # distances: no negative decades
        ax.set_title("Start from rest of the planner at each kept pretraining step", fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.png, dpi=120)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
