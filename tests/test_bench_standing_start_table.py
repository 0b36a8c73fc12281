"""bench/standing_start_table.py: per-run rows and per-variant summaries of finetuning
episodes, read from run directories and from the evidence directories of reference/figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from bench_scripts import load_bench


def _write(folder: Path, episodes: list[tuple[int, bool, float]], evidence: bool) -> Path:
    """A run (episodes/ + config.json) or evidence (flat + run_config.json) directory of
    episodes given as (laps, terminated, distance_m)."""
    target = folder if evidence else folder / "episodes"
    target.mkdir(parents=True)
    (folder / ("run_config.json" if evidence else "config.json")).write_text("{}")
    for k, (laps, terminated, dist) in enumerate(episodes):
        summary = {"lap_count": laps, "terminated": terminated, "distance_m": dist}
        if laps:
            summary["best_lap_s"] = 70.0 + k
        (target / f"finetune-{k:04d}.json").write_text(json.dumps(summary))
    return folder


def test_run_and_evidence_directories_give_the_same_row(tmp_path):
    m = load_bench("standing_start_table")
    eps = [(0, True, 10.0), (1, False, 3000.0), (2, False, 6000.0)]
    run = m.run_row(_write(tmp_path / "runs" / "v-s0", eps, evidence=False))
    ev = m.run_row(_write(tmp_path / "figs" / "v-s0", eps, evidence=True))
    assert run == ev
    assert (run["episodes"], run["laps"], run["first_lap_episode"], run["failures"]) == (3, 3, 2, 1)
    assert run["best_lap_s"] == 71.0


def test_variant_row_totals_over_seeds(tmp_path):
    m = load_bench("standing_start_table")
    seeds = {"v-s0": [(0, True, 5.0), (1, False, 3000.0)], "v-s1": [(0, True, 7.0), (0, True, 9.0)]}
    rows = [m.run_row(_write(tmp_path / name, eps, True)) for name, eps in seeds.items()]
    text = m.table(rows)
    assert "| v (2) | 1 / 3 / 4 |" in text  # laps / failures / episodes of both seeds
    assert "| v-s1 | 2 | 0 | - | 2 |" in text  # no lap: first lap '-'


def test_refuses_a_directory_that_is_not_a_run(tmp_path):
    m = load_bench("standing_start_table")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="empty"):
        m.main([str(tmp_path / "empty")])


def test_png_draws_the_seeds(tmp_path):
    pytest.importorskip("matplotlib")
    m = load_bench("standing_start_table")
    a = _write(tmp_path / "a-s0", [(0, True, 5.0), (1, False, 3000.0)], True)
    b = _write(tmp_path / "b-s0", [(0, True, 5.0)], True)
    out = tmp_path / "seeds.png"
    m.main([str(a), str(b), "--png", str(out), "--md", str(tmp_path / "t.md")])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| a (1) | 1 / 1 / 2 |" in (tmp_path / "t.md").read_text()


def test_base_view_gives_each_seed_its_own_change(tmp_path):
    m = load_bench("standing_start_table")
    runs = {
        "base-s0": [(1, False, 3000.0)], "base-s1": [(0, True, 5.0)],
        "abl-s0": [(0, True, 9.0)], "abl-s1": [(2, False, 6000.0)],
    }  # fmt: skip
    rows = [m.run_row(_write(tmp_path / n, eps, True)) for n, eps in runs.items()]
    text = m.paired_table(rows, "base")
    # seed 0 loses its lap and fails, seed 1 gains two laps and stops failing: the sums cancel
    assert "| abl (0, 1) | -1, +2 | +1 | +1, -1 | +0 | -, - | - |" in text
    assert "\n| base (" not in text  # the base is not compared with itself


def test_base_view_refuses_an_unpaired_seed_and_an_unknown_base(tmp_path):
    m = load_bench("standing_start_table")
    rows = [m.run_row(_write(tmp_path / n, [(0, True, 5.0)], True)) for n in ("b-s0", "v-s1")]
    with pytest.raises(SystemExit, match="v-s1"):
        m.paired_table(rows, "b")
    with pytest.raises(SystemExit, match="--base nope"):
        m.paired_table(rows, "nope")
    rows.append(m.run_row(_write(tmp_path / "b-final", [(0, True, 5.0)], True)))
    with pytest.raises(SystemExit, match="b-final is not in its name"):
        m.paired_table(rows, "b")


def test_labels_name_variants_and_refuse_a_malformed_item(tmp_path):
    m = load_bench("standing_start_table")
    assert m.parse_labels(["t5=the recipe", "p=a=b"]) == {"t5": "the recipe", "p": "a=b"}
    with pytest.raises(SystemExit, match="--label 'nolabel'"):
        m.parse_labels(["nolabel"])
