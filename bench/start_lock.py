"""Evidence tool (issue 14): does the agent wind the steering to full lock at the standing
start, and does that decide the episode?

For each run directory: every finetuning episode of its online buffer (RUN/datasets/online-*)
beside its summary (RUN/episodes/finetune-*.json): the first step at which the reported
steering (observation channel 47, steer / 450 as ACGym reports it) is within `--tol` of the
F317 lock (240 / 450), within the first `--window` steps, and how the episode ended. With
`--data RUN`: the same for the episodes of that run's offline datasets that start at rest
(what the agent learned the start from). Prints markdown tables and an aggregate.

    python bench/start_lock.py runs/mini-s0 runs/mini-s1 runs/mini-s2 [--json rows.json]
    python bench/start_lock.py --data runs/mini-s1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pia.env.actions import ActionConfig
from pia.env.observation import LAYOUT
from pia.store import Dataset

_CHANNEL = {c.name: c for c in LAYOUT}
STEER_NOW = _CHANNEL["steer"].index
"""Observation channel of the reported steering at t (steer / 450, as ACGym reports it)."""
SPEED = _CHANNEL["speed"].index
"""Observation channel of the speed (normalised); 0 at rest."""
LOCK = ActionConfig().steer_lock_deg / _CHANNEL["steer"].scale


def lock_step(obs: np.ndarray, window: int, tol: float) -> int:
    """First step (0-based) within `window` whose reported steering is at lock, or -1."""
    at = np.flatnonzero(np.abs(obs[:window, STEER_NOW]) >= LOCK - tol)
    return int(at[0]) if at.size else -1


def online_rows(run: Path, window: int, tol: float) -> list[dict]:
    rows = []
    for path in sorted(run.glob("datasets/online-*")):
        ds = Dataset.open(path)
        for k in range(ds.num_episodes):
            ep = json.loads((run / "episodes" / f"finetune-{k:04d}.json").read_text())
            rows.append({
                "run": run.name, "episode": k + 1,
                "lock_step": lock_step(ds.episode(k)["obs"], window, tol),
                "distance_m": ep["distance_m"], "laps": ep["lap_count"], "reason": ep["reason"],
            })  # fmt: skip
    if not rows:
        raise SystemExit(f"{run}: no online buffer (datasets/online-*)")
    return rows


def data_rows(run: Path, window: int, tol: float) -> list[dict]:
    rows = []
    for path in sorted(p for p in (run / "datasets").iterdir() if (p / "manifest.json").exists()):
        if path.name.startswith("online-"):
            continue
        ds = Dataset.open(path)
        steps, returns = [], []
        for k in range(ds.num_episodes):
            e = ds.episode(k)
            if e["obs"][0, SPEED] == 0.0:  # at rest: a line start
                steps.append(lock_step(e["obs"], window, tol))
                returns.append(float(e["reward"].sum()))
        if steps:
            s, ret = np.array(steps), np.array(returns)
            locked = s >= 0
            rows.append({
                "dataset": path.name, "from_rest": len(s), "locked": int(locked.sum()),
                "median_lock_step": float(np.median(s[locked])) if locked.any() else None,
                "return_locked": float(ret[locked].mean()) if locked.any() else None,
                "return_free": float(ret[~locked].mean()) if (~locked).any() else None,
            })  # fmt: skip
    return rows


def summary(rows: list[dict], label: str) -> str:
    if not rows:  # a group no episode falls in: a row of dashes, not a mean of nothing
        return f"| {label} | 0 | - | - | - |"
    d = np.array([r["distance_m"] for r in rows])
    laps = sum(r["laps"] > 0 for r in rows)
    return (f"| {label} | {len(rows)} | {laps} | {np.median(d):.0f} | "
            f"{np.mean(d < 100):.2f} |")  # fmt: skip


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="*", type=Path)
    p.add_argument("--data", type=Path, help="a run whose offline datasets to read instead")
    p.add_argument("--window", type=int, default=60, help="steps from the start (60 = 2.4 s)")
    p.add_argument("--tol", type=float, default=0.01, help="distance to lock, steer / 450")
    p.add_argument("--json", type=Path, help="also write the per-episode rows to this file")
    args = p.parse_args(argv)
    if args.data is not None:
        print("| dataset | episodes from rest | at lock within the window | median step | "
              "return, locked | return, not |")  # fmt: skip
        print("|---|---|---|---|---|---|")
        for r in data_rows(args.data, args.window, args.tol):
            fmt = [f"{v:.0f}" if isinstance(v, float) else str(v) for v in r.values()]
            print("| " + " | ".join(fmt) + " |")
        return
    if not args.runs:
        p.error("give run directories, or --data RUN")
    rows = [r for run in args.runs for r in online_rows(run, args.window, args.tol)]
    if args.json is not None:
        blob = {"window_steps": args.window, "tol": args.tol, "lock": LOCK, "episodes": rows}
        args.json.write_text(json.dumps(blob, indent=1) + "\n")
    print("| run | episode | lock step | distance, m | laps | end |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        step = "-" if r["lock_step"] < 0 else str(r["lock_step"])
        print(f"| {r['run']} | {r['episode']} | {step} | {r['distance_m']:.0f} | {r['laps']} | "
              f"{r['reason']} |")  # fmt: skip
    print()
    print("| episodes | n | with a lap | median distance, m | share ending within 100 m |")
    print("|---|---|---|---|---|")
    print(
        summary(
            [r for r in rows if r["lock_step"] >= 0], f"at lock in the first {args.window} steps"
        )
    )
    print(summary([r for r in rows if r["lock_step"] < 0], "not at lock"))


if __name__ == "__main__":
    main()
