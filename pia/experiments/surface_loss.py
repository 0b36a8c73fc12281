"""Lap time lost to a surface: each row's best lap on a track's dusty or green surface minus
its best lap on the optimal one, per seed, and how much of a reference row's loss it closes.

Issue 19's question ("does the grip family close at least half of the optimal -> dusty
degradation that the nominal ODE leaves?") in numbers, for every experiment whose tasks put
one track on the optimal and on another surface (the grip and surfaces experiments):

- loss (s) of a row and seed: best lap on the surface - best lap on the optimal surface, in
  the same seed (both cells finetune from that seed's pretrained agent); undefined when
  either cell laps no lap;
- its mean over the seeds where it is defined, with a 95 % bootstrap interval;
- share closed = 1 - mean loss of the row / mean loss of the reference row (PIA-MBRL-ODE as
  orderings.reference_row picks it):
  1 closes all of it, 0.5 half, 0 none, < 0 loses more; its interval from resampling each
  row's seeds independently. Undefined where the reference loses no time.

Verdict: 'at least half' when the interval lies at or above 0.5, 'less than half' when it
lies below, 'not resolved' when it contains 0.5, 'too few seeds' below 3 defined losses in
either row. With 3 seeds it describes these seeds; it is not a significance test.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pia.experiments.definitions import Task
from pia.experiments.stats import summarize

MIN_SEEDS = 3
"""Defined losses per row below which no verdict is given."""


def seed_losses(opt: dict[int, dict], surf: dict[int, dict]) -> dict[int, float]:
    """{seed: best lap on the surface - best lap on the optimal surface} over the seeds with
    both cells finished (NaN where either laps no lap)."""
    return {s: float(surf[s]["best_lap_s"]) - float(opt[s]["best_lap_s"])
            for s in sorted(set(opt) & set(surf))}  # fmt: skip


def share_closed(row: np.ndarray, ref: np.ndarray, reps: int = 2000, seed: int = 0):
    """(share, low, high) of 1 - mean(row) / mean(ref) over finite losses, with a percentile
    bootstrap interval (each array resampled on its own); NaNs where either has no finite
    loss or the reference's mean loss is not positive."""
    row, ref = row[np.isfinite(row)], ref[np.isfinite(ref)]
    if row.size == 0 or ref.size == 0 or ref.mean() <= 0.0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    a = rng.choice(row, (reps, row.size)).mean(axis=1)
    b = rng.choice(ref, (reps, ref.size)).mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        boot = 1.0 - a / b
    boot = boot[np.isfinite(boot)]
    lo, hi = np.percentile(boot, [2.5, 97.5]) if boot.size else (math.nan, math.nan)
    return float(1.0 - row.mean() / ref.mean()), float(lo), float(hi)


def verdict(n_row: int, n_ref: int, low: float, high: float) -> str:
    if min(n_row, n_ref) < MIN_SEEDS:
        return "too few seeds"
    if math.isnan(low):
        return "–"
    return "at least half" if low >= 0.5 else "less than half" if high < 0.5 else "not resolved"


def surface_losses(tasks: Sequence[Task], labels: Sequence[str], data: dict,
                   reference: str, reps: int = 2000) -> list[dict]:  # fmt: skip
    """One dict per (track, surface other than optimal, row) where the plan has the track's
    optimal task too. `data`: {(row label, task name): {seed: metrics}} (aggregate.collect)."""
    out = []
    optimal = {t.track: t for t in tasks if t.surface == "optimal"}
    for task in (t for t in tasks if t.surface != "optimal" and t.track in optimal):
        opt = optimal[task.track].name
        ref = np.array(list(seed_losses(data[(reference, opt)], data[(reference, task.name)])
                            .values()), float)  # fmt: skip
        n_ref = int(np.isfinite(ref).sum())
        for label in labels:
            losses = seed_losses(data[(label, opt)], data[(label, task.name)])
            vals = np.array(list(losses.values()), float)
            s = summarize(vals, reps=reps, seed=0)
            share = (math.nan,) * 3 if label == reference else share_closed(vals, ref, reps)
            out.append({
                "track": task.track, "surface": task.surface, "row": label,
                "seeds": len(losses), "seeds_with_loss": s["n_finite"],
                "loss_s": s["mean"], "loss_low": s["ci_low"], "loss_high": s["ci_high"],
                "per_seed": " ".join("–" if math.isnan(v) else f"{v:+.2f}"
                                     for v in losses.values()),
                "share_closed": share[0], "share_low": share[1], "share_high": share[2],
                "verdict": "reference" if label == reference
                else verdict(s["n_finite"], n_ref, share[1], share[2]),
            })  # fmt: skip
    return out


def markdown(rows: list[dict], reference: str) -> list[str]:
    """The section of an experiment's tables (no lines without a track on two surfaces)."""
    if not rows:
        return []

    def num(v: float, lo: float, hi: float) -> str:
        return "–" if math.isnan(v) else f"{v:+.2f} [{lo:+.2f}, {hi:+.2f}]"

    lines = ["## Lap time lost to the surface", "",
             "Best lap on the surface minus best lap on the optimal surface, per seed (– where "
             "either cell laps no lap), mean over the seeds where both lap [95 % bootstrap "
             f"interval]; share closed = 1 - the row's mean loss / {reference}'s (1: all of "
             "it, 0.5: half, < 0: more lost). Verdict against half: 'at least half' / 'less "
             f"than half' when the interval lies on one side of 0.5, 'too few seeds' below "
             f"{MIN_SEEDS} seeds with a loss in either row.", "",
             "| track | surface | row | per seed (s) | loss (s) | share closed | verdict |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        loss = num(r["loss_s"], r["loss_low"], r["loss_high"])
        loss += f" ({r['seeds_with_loss']}/{r['seeds']})" if r["seeds"] else " (not run)"
        share = num(r["share_closed"], r["share_low"], r["share_high"])
        lines.append(f"| {r['track']} | {r['surface']} | {r['row']} | {r['per_seed'] or '–'} "
                     f"| {loss} | {share} | {r['verdict']} |")  # fmt: skip
    return lines + [""]
