"""How far the pretrained planner drives from rest at each kept step of its pretraining.

Reads one or more tables of `bench/tdmpc2_racing.py --snapshots --start line --out J` (one per
seed: the run's `pretrain-step-NNNNNN` checkpoints, kept with `cli.py pretrain --keep-every
N`, each driven from rest on the same seeded starts) and prints, per kept step, the mean and
median distance and the cars that drove a full lap; `--png` draws the mean distance against
the pretraining step, one line per table (the `--against` tables dashed, each labelled with
its dynamics and track), with the random policy's distance for scale. The question it
answers (issue 14): is a zero-shot start from rest a stable property of the pretrained
agent, or one that comes and goes between nearby checkpoints? `--against` takes the same
snapshots driven in other dynamics or on another track (`tdmpc2_racing.py --dynamics ode`,
`--track alder`; `--drive-m-against` for another cap), one table per table, and counts how
often a snapshot that drives (`--drive-m`) in one drives in the other, with Fisher's exact
test: could the cheap simulator, or a training track, pick the checkpoint?

    python bench/start_over_pretraining.py runs/snap-s0/rest_snapshots.json --png curve.png
    python bench/start_over_pretraining.py runs/snap-s?/rest_snapshots.json \
        --against runs/snap-s?/rest_snapshots_ode.json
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


def agreement(
    pairs: list[tuple[dict, dict]], drive_m: float, second_m: float | None = None
) -> dict[str, int]:
    """Counts of snapshots (matched by step) that drive (mean >= drive_m; >= second_m in the
    second table when given) in both tables of a pair, in the first only, in the second
    only, in neither; a step missing from either table is a SystemExit naming it."""
    second_m = drive_m if second_m is None else second_m
    counts = {"both": 0, "first only": 0, "second only": 0, "neither": 0}
    for first, second in pairs:
        a, b = dict(curve(first)), dict(curve(second))
        if set(a) != set(b):
            raise SystemExit(f"--against: the tables keep other steps ({sorted(set(a) ^ set(b))})")
        for step in sorted(a):
            x, y = a[step]["distance_mean_m"] >= drive_m, b[step]["distance_mean_m"] >= second_m
            key = "both" if x and y else "first only" if x else "second only" if y else "neither"
            counts[key] += 1
    return counts


def read_table(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise SystemExit(f"{path}: not a readable tdmpc2_racing.py table ({err})") from None


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tables", nargs="+", type=Path, help="tdmpc2_racing.py --snapshots JSON")
    p.add_argument("--png", type=Path, default=None, help="draw the curves here")
    p.add_argument("--against", type=Path, nargs="*", default=[],
                   help="the same snapshots in other dynamics or on another track, one table "
                   "per table")  # fmt: skip
    p.add_argument("--drive-m", type=float, default=750.0, help="'drives from rest' threshold")
    p.add_argument("--drive-m-against", type=float, default=None,
                   help="the threshold in the --against tables (default --drive-m), for "
                   "another track or cap")  # fmt: skip
    args = p.parse_args(argv)
    if args.against and len(args.against) != len(args.tables):
        raise SystemExit(f"--against: {len(args.against)} tables for {len(args.tables)}")
    tables = {path: read_table(path) for path in [*args.tables, *args.against]}
    curves = {}
    for path, table in tables.items():
        where = f"{table['dynamics']}, {table['track']}"
        curves[str(path)] = (curve(table), table["rows"].get("random policy"), where,
                             path in args.against)  # fmt: skip
        print(f"{path} (start {table['args']['start']}, {table['args']['cars']} cars, "
              f"cap {table['args']['max_steps']} steps)")  # fmt: skip
        print(f"{'step':>7s} {'mean m':>8s} {'median m':>9s} {'laps':>5s}")
        for step, row in curves[str(path)][0]:
            print(f"{step:7d} {row['distance_mean_m']:8.0f} {row['distance_median_m']:9.0f} "
                  f"{row['full_laps_driven']:5d}")  # fmt: skip
    if args.against:
        pairs = [(tables[a], tables[b]) for a, b in zip(args.tables, args.against, strict=True)]
        against_m = args.drive_m if args.drive_m_against is None else args.drive_m_against
        counts = agreement(pairs, args.drive_m, against_m)
        print(f"snapshots driving >= {args.drive_m:.0f} m (--against: >= {against_m:.0f} m), "
              f"tables vs --against: {counts}")  # fmt: skip
        from start_persistence import fisher_two_sided

        p_value = fisher_two_sided(counts["both"], counts["first only"],
                                   counts["second only"], counts["neither"])  # fmt: skip
        print(f"Fisher exact (drives in one vs in the other): p = {p_value:.2g}")
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.6))
        colours: dict[str, str] = {}
        for label, (rows, random_row, where, against) in curves.items():
            steps = [s for s, _ in rows]
            name = Path(label).parent.name or label
            colour = colours.setdefault(name, f"C{len(colours)}")  # one colour per run
            style = "s--" if against else "o-"  # the --against tables dashed
            line = ax.plot(steps, [r["distance_mean_m"] for _, r in rows], style, ms=3,
                           color=colour, label=f"{name} ({where})")[0]  # fmt: skip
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
