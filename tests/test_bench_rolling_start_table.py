"""bench/rolling_start_table.py: rows from rolling-start evaluations, the per-variant summary,
the exact permutation test and the refusal of tables driven on other starts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from bench_scripts import load_bench


def _write(folder: Path, pretrained: float, finetuned: float, *, seed: int = 12345,
           full: int = 0, capped_episodes: int = 0) -> Path:  # fmt: skip
    """An evidence directory: rolling_eval.json (4 cars) and 2 finetuning episodes."""
    folder.mkdir(parents=True)
    (folder / "run_config.json").write_text("{}")

    def row(m: float, reasons: dict) -> dict:
        return {"distance_mean_m": m, "distance_median_m": m / 2, "reasons": reasons}

    rows = {
        "random policy": row(40.0, {"crash": 4}),
        "reference driver": row(3900.0, {"time_limit": 4}),
        "tdmpc2 pretrained (MPPI)": row(pretrained, {"crash": 4}),
        "tdmpc2 finetune-latest (MPPI)": row(finetuned, {"crash": 4 - full, "time_limit": full}),
    }
    args = {"seed": seed, "cars": 4, "start": "random", "max_steps": 1500}
    ev = {"args": args, "track": "oval", "dynamics": "ode", "rows": rows}
    (folder / "rolling_eval.json").write_text(json.dumps(ev))
    for k in range(2):
        reason = "time_limit" if k < capped_episodes else "crash"
        (folder / f"finetune-{k:04d}.json").write_text(json.dumps({"reason": reason}))
    return folder


def test_permutation_p_is_exact():
    m = load_bench("rolling_start_table")
    # 3 against 3, the variant's numbers all above the base's: 1 of C(6, 3) = 20 splits
    assert m.permutation_p([4, 5, 6], [1, 2, 3]) == pytest.approx(1 / 20)
    # the reverse: every split is at least as large as the observed (most negative) one
    assert m.permutation_p([1, 2, 3], [4, 5, 6]) == 1.0
    # 1 against 2: splits {3}, {2}, {1} -> differences 1.5, 0, -1.5; observed 0
    assert m.permutation_p([2], [1, 3]) == pytest.approx(2 / 3)


def test_rows_variants_and_the_test_against_the_base(tmp_path):
    m = load_bench("rolling_start_table")
    runs = [_write(tmp_path / f"base-s{s}", 100.0 + s, 200.0 + s) for s in range(3)]
    runs += [_write(tmp_path / f"v-s{s}", 300.0 + s, 3000.0 + s, full=2, capped_episodes=1)
             for s in range(3)]  # fmt: skip
    rows = [m.run_row(r) for r in runs]
    assert rows[3]["finetuned_full"] == 2 and rows[3]["episodes_to_cap"] == 1
    text = m.table(rows, base="base")
    assert "| v-s0 | 300 (150; 0) | 3,000 (1,500; 2) | 1 of 2 |" in text
    assert "| v (3) | 301 [300, 302] | 3,001 [3,000, 3,002] | 6 of 12 | 0.05 | 0.05 |" in text
    assert "| base (3) | 101 [100, 102] | 201 [200, 202] | 0 of 12 | - | - |" in text
    with pytest.raises(SystemExit, match="--base nope"):
        m.table(rows, base="nope")


def test_refuses_other_starts_missing_rows_and_non_runs(tmp_path):
    m = load_bench("rolling_start_table")
    a = _write(tmp_path / "a-s0", 100.0, 200.0)
    b = _write(tmp_path / "b-s0", 100.0, 200.0, seed=7)
    with pytest.raises(SystemExit, match=r"b-s0: evaluated on other starts.*seed 7 vs 12345"):
        m.main([str(a), str(b)])
    c = _write(tmp_path / "c-s0", 100.0, 200.0)
    ev = json.loads((c / "rolling_eval.json").read_text())
    del ev["rows"]["tdmpc2 finetune-latest (MPPI)"]
    (c / "rolling_eval.json").write_text(json.dumps(ev))
    with pytest.raises(SystemExit, match="no row 'tdmpc2 finetune-latest"):
        m.main([str(c)])
    (tmp_path / "d-s0").mkdir()
    (tmp_path / "d-s0" / "run_config.json").write_text("{}")
    with pytest.raises(SystemExit, match="d-s0: no rolling_eval.json"):
        m.main([str(tmp_path / "d-s0")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="empty"):
        m.main([str(tmp_path / "empty")])
    with pytest.raises(SystemExit, match="--label 'x'"):
        m.main([str(a), "--label", "x"])


def test_png_and_md(tmp_path):
    pytest.importorskip("matplotlib")
    m = load_bench("rolling_start_table")
    a = _write(tmp_path / "a-s0", 100.0, 200.0)
    b = _write(tmp_path / "b-s0", 300.0, 400.0)
    out, md = tmp_path / "r.png", tmp_path / "t.md"
    m.main([str(a), str(b), "--base", "a", "--png", str(out), "--md", str(md)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| b (1) | 300 [300, 300] | 400 [400, 400] | 0 of 4 | 0.50 | 0.50 |" in md.read_text()
