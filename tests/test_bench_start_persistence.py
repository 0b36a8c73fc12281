"""bench/start_persistence.py and bench/start_over_pretraining.py: the start-from-rest
tables read run evidence as written by bench/tdmpc2_racing.py and the pipeline, split it
right, and refuse what they cannot read."""

from __future__ import annotations

import json
from math import comb
from pathlib import Path

import pytest
from bench_scripts import load_bench


def _row(distance: float) -> dict:
    return {"distance_mean_m": distance, "distance_median_m": distance, "full_laps_driven": 0}


def _evidence(folder, pretrained_m, finetuned_m, laps, updates=0.5):
    folder.mkdir()
    rows = {"random policy": _row(0.5), "tdmpc2 pretrained (MPPI)": _row(pretrained_m),
            "tdmpc2 finetune-latest (MPPI)": _row(finetuned_m)}  # fmt: skip
    (folder / "rest_eval.json").write_text(json.dumps({"rows": rows}))
    (folder / "run_config.json").write_text(json.dumps({"finetune": {"updates_per_step": updates}}))
    for i, lap in enumerate(laps):
        (folder / f"finetune-{i:04d}.json").write_text(json.dumps({"lap_count": lap}))
    return folder


def test_fisher_matches_the_hypergeometric_sum():
    m = load_bench("start_persistence")
    # [[3, 1], [1, 3]]: tables at least as extreme are a = 0, 1, 3, 4 of a 4-4-4 split
    probs = [comb(4, a) * comb(4, 4 - a) / comb(8, 4) for a in range(5)]
    assert m.fisher_two_sided(3, 1, 1, 3) == pytest.approx(1 - probs[2])
    assert m.fisher_two_sided(2, 2, 2, 2) == pytest.approx(1.0)
    assert m.fisher_two_sided(4, 0, 0, 4) == pytest.approx(2 * probs[4])


def test_runs_are_split_by_the_pretrained_start_and_controls_left_out(tmp_path):
    m = load_bench("start_persistence")
    drove = m.read_run(_evidence(tmp_path / "a-s0", 1500.0, 20.0, [1, 0, 1]))
    assert drove == {"run": "a-s0", "pretrained_m": 1500.0, "finetuned_m": 20.0,
                     "episode0_laps": True, "later_laps": 1, "later_episodes": 2}  # fmt: skip
    assert m.read_run(_evidence(tmp_path / "u0-s0", 1500.0, 1500.0, [1, 1], updates=0)) is None
    incomplete = tmp_path / "b-s0"
    incomplete.mkdir()
    assert m.read_run(incomplete) is None


def test_snapshot_curve_orders_steps_and_refuses_tables_without_snapshots():
    m = load_bench("start_over_pretraining")
    table = {"rows": {"random policy": _row(0.5),
                      "tdmpc2 pretrain-step-010000 (MPPI)": _row(30.0),
                      "tdmpc2 pretrain-step-002000 (MPPI)": _row(900.0),
                      "tdmpc2 pretrain-step-002000 (pi)": _row(5.0)}}  # fmt: skip
    assert [(s, r["distance_mean_m"]) for s, r in m.curve(table)] == [(2000, 900.0), (10000, 30.0)]
    with pytest.raises(SystemExit, match="--snapshots"):
        m.curve({"rows": {"tdmpc2 pretrained (MPPI)": _row(1.0)}})


def test_snapshot_agreement_pairs_steps_across_dynamics_and_refuses_other_steps():
    m = load_bench("start_over_pretraining")

    def table(*distances):
        rows = {f"tdmpc2 pretrain-step-{1000 * (i + 1):06d} (MPPI)": _row(d)
                for i, d in enumerate(distances)}  # fmt: skip
        return {"rows": rows}

    target = table(20.0, 900.0, 1500.0, 10.0)
    ode = table(800.0, 1200.0, 30.0, 5.0)
    assert m.agreement([(target, ode)], 750.0) == {
        "both": 1, "first only": 1, "second only": 1, "neither": 1}  # fmt: skip
    assert m.agreement([(target, ode), (ode, ode)], 750.0)["both"] == 3
    # another threshold in the second table (another track or cap): 800 m is short of 1000
    assert m.agreement([(target, ode)], 750.0, 1000.0) == {
        "both": 1, "first only": 1, "second only": 0, "neither": 2}  # fmt: skip
    with pytest.raises(SystemExit, match="other steps"):
        m.agreement([(target, table(1.0, 2.0))], 750.0)


def test_snapshot_command_pairs_tables_with_their_own_thresholds_and_draws(
    tmp_path, monkeypatch, capsys
):
    pytest.importorskip("matplotlib")
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "bench"))
    m = load_bench("start_over_pretraining")

    def table(path, track, *distances):
        rows = {"random policy": _row(1.0)} | {
            f"tdmpc2 pretrain-step-{1000 * (i + 1):06d} (MPPI)": _row(d)
            for i, d in enumerate(distances)}  # fmt: skip
        blob = {"rows": rows, "dynamics": "target", "track": track,
                "args": {"start": "line", "cars": 4, "max_steps": 500}}  # fmt: skip
        path.write_text(json.dumps(blob))
        return path

    oval = table(tmp_path / "oval.json", "oval", 20.0, 900.0, 1500.0)
    alder = table(tmp_path / "alder.json", "alder", 450.0, 450.0, 100.0)
    png = tmp_path / "curve.png"
    m.main([str(oval), "--against", str(alder), "--drive-m-against", "400", "--png", str(png)])
    out = capsys.readouterr().out
    assert "(--against: >= 400 m)" in out
    assert "{'both': 1, 'first only': 1, 'second only': 1, 'neither': 0}" in out
    assert png.stat().st_size > 1000
