"""PIA-MBRL-ODE against each row: probability of improvement (brute force over pairs, a Fail
below everything), its stratified-bootstrap interval, the paper's direction and the verdict."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pia.experiments.definitions import EXPERIMENTS
from pia.experiments.orderings import (
    p_improvement,
    p_improvement_ci,
    paper_direction,
    reference_row,
    verdict,
)

NAN = math.nan


def _brute(x, y, lower):
    def key(v):
        return -math.inf if math.isnan(v) else (-v if lower else v)

    pairs = list(itertools.product(x, y))
    return sum(
        1.0 if key(a) > key(b) else 0.5 if key(a) == key(b) else 0.0 for a, b in pairs
    ) / len(pairs)


@pytest.mark.parametrize(
    "x, y, lower",
    [([60.1, 61.0, NAN], [62.0, NAN, NAN], True),  # best laps with Fails
     ([2.4, 0.1, 0.0], [0.0, 0.0, 1.3], False),  # miles per failure, ties
     ([NAN, NAN], [NAN], True),  # all Fail: a tie
     ([5, 8, 8], [8, 8, 8], True)],  # failures
)  # fmt: skip
def test_p_improvement_is_the_pairwise_count(x, y, lower):
    assert p_improvement(np.array(x), np.array(y), lower) == pytest.approx(_brute(x, y, lower))


def test_interval_is_a_point_when_every_pair_agrees_and_wide_when_they_split():
    p, lo, hi = p_improvement_ci([([60.0, 61.0, 62.0], [NAN, NAN, NAN])], lower_is_better=True)
    assert (p, lo, hi) == (1.0, 1.0, 1.0)
    p, lo, hi = p_improvement_ci([([60.0, NAN, NAN], [61.0, 62.0, NAN])], lower_is_better=True)
    assert lo < 0.5 < hi and lo <= p <= hi
    # over tasks: the mean of the per-task P; empty tasks are left out
    p, lo, hi = p_improvement_ci([([1.0], [0.0]), ([0.0], [1.0]), ([], [2.0])], False)
    assert p == 0.5 and lo == hi == 0.5
    assert all(math.isnan(v) for v in p_improvement_ci([([], [])], False))


def test_paper_direction_and_verdict():
    assert paper_direction("60.00", "60.19", lower_is_better=True) == "better"
    assert paper_direction("84.34", "Fail", lower_is_better=True) == "better"
    assert paper_direction("34.48", "39.14", lower_is_better=False) == "worse"
    assert paper_direction("0", "0", lower_is_better=True) == "tie"
    assert paper_direction("1233.25", "–", lower_is_better=False) == "n/a"
    assert paper_direction("", "5", lower_is_better=True) == "n/a"
    assert verdict("better", 0.7, 1.0) == "holds"
    assert verdict("better", 0.0, 0.3) == "reversed"
    assert verdict("worse", 0.0, 0.3) == "holds"  # the paper's ordering is FOWM ahead: so here
    assert verdict("better", 0.2, 0.8) == "not resolved"
    assert verdict("tie", 0.7, 1.0) == "ours better (paper tie)"
    assert verdict("", 0.0, 0.2) == "worse"
    assert verdict("better", NAN, NAN) == "not run"


def test_reference_row_is_pia_mbrl_ode_as_the_paper_runs_it():
    assert reference_row(EXPERIMENTS["rq1"].rows).label == "PIA-MBRL-ODE"
    assert reference_row(EXPERIMENTS["ablations"].rows).label == "ODE G+D"
    assert reference_row(EXPERIMENTS["scaling"].rows) is None  # PIA-MBRL-AC rows only


def test_aggregate_writes_the_orderings_of_finished_cells(tmp_path):
    """rq1 with PIA-MBRL-ODE lapping on every seed and FOWM never: the tables gain the
    orderings section and orderings.csv; best lap on the oval 'holds' (the paper has
    PIA-MBRL-ODE ahead of FOWM there), and FOWM's missing task reads 'not run'."""
    import csv
    import json

    from pia.experiments.aggregate import aggregate
    from pia.experiments.plan import make_plan

    plan = make_plan(EXPERIMENTS["rq1"], tmp_path, methods=("pia", "fowm"), seeds=3,
                     tasks=("oval", "redwood"))  # fmt: skip
    for cell in (c for c in plan.cells if c.kind == "run"):
        if cell.row == "FOWM" and cell.task == "redwood":
            continue  # not run
        laps = cell.row == "PIA-MBRL-ODE"
        folder = cell.run_dir / ("episodes" if laps else "methods/fowm/episodes")
        folder.mkdir(parents=True)
        for k in range(2):
            ep = {"episode": k, "reason": "time_limit" if laps else "crash",
                  "distance_m": 6000.0 if laps else 20.0, "episode_return": 1.0,
                  "lap_times_s": [60.0 + cell.seed + k] if laps else []}  # fmt: skip
            (folder / f"finetune-{k:04d}.json").write_text(json.dumps(ep))
        (cell.run_dir / "report").mkdir()
        (cell.run_dir / "report" / "appendix_e.csv").write_text("metric\n")
        (cell.run_dir / "cell.json").write_text(json.dumps({"id": cell.id}))
        driver_laps = [[69.35]] if cell.task == "oval" else [[]]  # redwood: no lap in the cap
        driver = [{"reason": "time_limit", "lap_times_s": t} for t in driver_laps]
        (cell.run_dir / "baselines.json").write_text(json.dumps({"reference driver": driver}))
        (cell.run_dir / "config.json").write_text(
            json.dumps({"finetune": {"max_episode_steps": 2500}})
        )
    out = aggregate(plan, reps=200)
    rows = {(r["task"], r["metric"]): r for r in out["orderings"] if r["other"] == "FOWM"}
    assert rows[("oval", "best_lap_s")]["verdict"] == "holds"
    assert rows[("oval", "best_lap_s")]["p_improvement"] == 1.0
    assert rows[("redwood", "best_lap_s")]["verdict"] == "not run"
    assert rows[("all tasks", "best_lap_s")]["seeds"] == 6
    md = (tmp_path / "tables" / "rq1" / "rq1.md").read_text()
    assert "## Orderings: PIA-MBRL-ODE against each row" in md
    oval, redwood = md.split("## redwood")[0], md.split("## redwood")[1].split("## Table 1")[0]
    note = "times no lap of redwood within the finetuning episode cap (2500 steps = 100 s)"
    assert note in redwood and "reference driver" not in oval
    with open(tmp_path / "tables" / "rq1" / "orderings.csv") as f:
        assert len(list(csv.DictReader(f))) == len(out["orderings"])


def test_orderings_plot(tmp_path):
    pytest.importorskip("matplotlib")
    from pia.experiments.plots import plot_orderings

    assert plot_orderings([], tmp_path, "none") == []
    rows = [{"task": t, "metric": m, "other": "FOWM", "p_improvement": 0.7, "ci_low": 0.4,
             "ci_high": 1.0, "paper": d} for t, d in (("oval", "better"), ("all tasks", ""))
            for m in ("best_lap_s", "failures")]  # fmt: skip
    (path,) = plot_orderings(rows, tmp_path, "rq1")
    assert path.endswith("orderings.png") and (tmp_path / "orderings.png").stat().st_size > 1000
