"""pia.experiments.surface_loss: lap time lost to a surface, and the share of it closed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pia.experiments.definitions import Task
from pia.experiments.surface_loss import markdown, seed_losses, share_closed, surface_losses

REF, FAMILY = "PIA-MBRL-ODE", "ODE grip family"
TASKS = (Task("oval"), Task("oval", "dusty"), Task("sequoia"))


def _laps(*best) -> dict[int, dict]:
    return {s: {"best_lap_s": b} for s, b in enumerate(best)}


def _data(ref_opt, ref_dusty, fam_opt, fam_dusty) -> dict:
    nothing = {}
    return {
        (REF, "oval"): _laps(*ref_opt), (REF, "oval-dusty"): _laps(*ref_dusty),
        (FAMILY, "oval"): _laps(*fam_opt), (FAMILY, "oval-dusty"): _laps(*fam_dusty),
        (REF, "sequoia"): nothing, (FAMILY, "sequoia"): nothing,
    }  # fmt: skip


def test_losses_pair_seeds_and_leave_no_lap_undefined():
    losses = seed_losses(_laps(60.0, 61.0, math.nan), _laps(69.0, 62.5, 70.0, 80.0))
    assert list(losses) == [0, 1, 2]  # seed 3 has no optimal cell: left out
    assert losses[0] == 9.0 and losses[1] == 1.5 and math.isnan(losses[2])


def test_a_row_losing_a_third_of_the_reference_closes_two_thirds():
    data = _data((60, 61, 62), (69, 70, 71), (60, 61, 62), (63, 64, 65))
    rows = surface_losses(TASKS, [REF, FAMILY], data, REF, reps=500)
    assert [(r["track"], r["surface"], r["row"]) for r in rows] == [
        ("oval", "dusty", REF),
        ("oval", "dusty", FAMILY),
    ]  # sequoia: no second surface
    ref, fam = rows
    assert ref["loss_s"] == 9.0 and ref["verdict"] == "reference"
    assert fam["loss_s"] == 3.0 and fam["seeds_with_loss"] == 3
    assert math.isclose(fam["share_closed"], 1 - 3 / 9)
    # every seed loses exactly the same: the interval collapses onto the value
    assert math.isclose(fam["share_low"], 2 / 3) and math.isclose(fam["share_high"], 2 / 3)
    assert fam["verdict"] == "at least half"
    assert fam["per_seed"] == "+3.00 +3.00 +3.00"


def test_verdicts_less_than_half_not_resolved_and_too_few_seeds():
    data = _data((60, 61, 62), (69, 70, 71), (60, 61, 62), (68, 69, 70))
    (fam,) = [r for r in surface_losses(TASKS, [REF, FAMILY], data, REF) if r["row"] == FAMILY]
    assert math.isclose(fam["share_closed"], 1 / 9) and fam["verdict"] == "less than half"
    data = _data((60, 61, 62), (66, 72, 69), (60, 61, 62), (61, 69, 65))
    (fam,) = [r for r in surface_losses(TASKS, [REF, FAMILY], data, REF) if r["row"] == FAMILY]
    assert fam["share_low"] < 0.5 < fam["share_high"] and fam["verdict"] == "not resolved"
    data = _data((60, 61, 62), (69, 70, 71), (60, math.nan, 62), (63, 64, 65))
    (fam,) = [r for r in surface_losses(TASKS, [REF, FAMILY], data, REF) if r["row"] == FAMILY]
    assert fam["seeds_with_loss"] == 2 and fam["verdict"] == "too few seeds"
    assert "–" in fam["per_seed"]


def test_no_share_without_a_reference_loss_or_any_lap():
    assert all(math.isnan(v) for v in share_closed(np.array([1.0]), np.array([-0.5, 0.0])))
    assert all(math.isnan(v) for v in share_closed(np.array([math.nan]), np.array([9.0])))
    data = _data((60,), (math.nan,), (math.nan,), (math.nan,))
    rows = surface_losses(TASKS, [REF, FAMILY], data, REF)
    assert math.isnan(rows[1]["share_closed"]) and rows[1]["verdict"] == "too few seeds"
    text = "\n".join(markdown(rows, REF))
    assert (
        "## Lap time lost to the surface" in text and "| oval | dusty | ODE grip family |" in text
    )


def test_no_section_without_a_track_on_two_surfaces():
    data = {(REF, "oval"): _laps(60.0), (REF, "sequoia"): _laps(90.0)}
    assert surface_losses((Task("oval"), Task("sequoia")), [REF], data, REF) == []
    assert markdown([], REF) == []


def test_the_grip_experiment_tables_gain_the_section(tmp_path):
    """grip on the oval's two surfaces, PIA-MBRL-ODE losing 9 s to the dust in every seed,
    the family 3 s, the identified ODE lapping nowhere: grip.md and surface_loss.csv."""
    import csv
    import json

    from pia.experiments.aggregate import aggregate
    from pia.experiments.definitions import EXPERIMENTS
    from pia.experiments.plan import make_plan

    plan = make_plan(EXPERIMENTS["grip"], tmp_path, methods=("pia",), seeds=3,
                     tasks=("oval", "oval-dusty"))  # fmt: skip
    loss = {REF: 9.0, FAMILY: 3.0}
    for cell in (c for c in plan.cells if c.kind == "run"):
        folder = cell.run_dir / "episodes"
        folder.mkdir(parents=True)
        lap = 60.0 + cell.seed + (loss.get(cell.row, 0.0) if cell.task == "oval-dusty" else 0)
        laps = [lap] if cell.row in loss else []
        ep = {"episode": 0, "reason": "time_limit" if laps else "crash", "distance_m": 4000.0,
              "episode_return": 1.0, "lap_times_s": laps}  # fmt: skip
        (folder / "finetune-0000.json").write_text(json.dumps(ep))
        (cell.run_dir / "report").mkdir()
        (cell.run_dir / "report" / "appendix_e.csv").write_text("metric\n")
        (cell.run_dir / "cell.json").write_text(json.dumps({"id": cell.id}))
    out = aggregate(plan, reps=200)
    md = (tmp_path / "tables" / "grip" / "grip.md").read_text()
    section = md.split("## Lap time lost to the surface")[1].split("## Orderings")[0]
    assert (
        f"| oval | dusty | {FAMILY} | +3.00 +3.00 +3.00 | +3.00 [+3.00, +3.00] (3/3) |" in section
    )
    assert "| +0.67 [+0.67, +0.67] | at least half |" in section
    assert "| oval | dusty | ODE identified | – – – | – (0/3) | – | too few seeds |" in section
    assert str(tmp_path / "tables" / "grip" / "surface_loss.csv") in out["files"]
    with open(tmp_path / "tables" / "grip" / "surface_loss.csv") as f:
        rows = {r["row"]: r for r in csv.DictReader(f)}
    assert float(rows[FAMILY]["share_closed"]) == pytest.approx(2 / 3)
    assert rows[REF]["verdict"] == "reference"
