"""bench/start_lock.py: the step at which an episode's reported steering reaches lock, read
from a run's online buffer beside its episode summaries."""

from __future__ import annotations

import json

import numpy as np
from bench_scripts import load_bench

from pia.store import DatasetMeta, DatasetWriter


def _episode(steer_per_step: float, length: int = 40) -> np.ndarray:
    """Observations (length + 1, 125) whose reported steering ramps by steer_per_step."""
    obs = np.zeros((length + 1, 125), np.float32)
    obs[:, 47] = np.clip(steer_per_step * np.arange(length + 1), -240 / 450, 240 / 450)
    return obs


def test_lock_step_is_the_first_step_at_lock():
    m = load_bench("start_lock")
    assert m.lock_step(_episode(-0.08), 60, 0.01) == 7  # 7 * 0.08 = 0.56 >= 0.533 - 0.01
    assert m.lock_step(_episode(0.01), 60, 0.01) == -1  # 0.40 after 40 steps
    assert m.lock_step(_episode(-0.08), 5, 0.01) == -1  # outside the window


def test_runs_table_pairs_buffer_episodes_with_their_summaries(tmp_path, capsys):
    m = load_bench("start_lock")
    run = tmp_path / "run"
    meta = DatasetMeta(obs_layout="acgym-125-v1", obs_dim=125, act_dim=3,
                       action_semantics="acgym-delta-v1", track_id="oval", source_id="target",
                       dynamics="target", policy="planner")  # fmt: skip
    ends = [(-0.08, 25.0, 0, "crash"), (0.01, 6000.0, 1, "time_limit")]
    with DatasetWriter(run / "datasets" / "online-oval", meta, durable=False) as w:
        for steer, *_ in ends:
            w.add_episode(_episode(steer), np.zeros((40, 3)), np.zeros(40),
                          terminated=False, truncated=True)  # fmt: skip
    (run / "episodes").mkdir()
    for k, (_, dist, laps, reason) in enumerate(ends):
        summary = {"distance_m": dist, "lap_count": laps, "reason": reason}
        (run / "episodes" / f"finetune-{k:04d}.json").write_text(json.dumps(summary))
    rows = m.online_rows(run, 60, 0.01)
    assert [(r["lock_step"], r["laps"]) for r in rows] == [(7, 0), (-1, 1)]
    m.main([str(run), "--json", str(tmp_path / "rows.json")])
    out = capsys.readouterr().out
    assert json.loads((tmp_path / "rows.json").read_text())["episodes"] == rows
    assert "| at lock in the first 60 steps | 1 | 0 | 25 | 1.00 |" in out
    assert "| not at lock | 1 | 1 | 6000 | 0.00 |" in out


def test_a_group_no_episode_falls_in_prints_dashes(recwarn):
    """No episode at lock: that row shows n 0 and dashes, without a mean-of-empty warning."""
    m = load_bench("start_lock")
    rows = [{"distance_m": 40.0, "laps": 0}, {"distance_m": 300.0, "laps": 1}]
    assert m.summary([], "at lock") == "| at lock | 0 | - | - | - |"
    assert m.summary(rows, "not at lock") == "| not at lock | 2 | 1 | 170 | 0.50 |"
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
