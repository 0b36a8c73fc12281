"""CLI smoke tests on tiny budgets: `cli.py sac train` (with resume) and `sac generate`."""

import json

import pytest

import cli
from pia.store import Dataset


def test_sac_train_then_resume_on_pendulum(tmp_path, capsys):
    out = tmp_path / "run"
    base = ["sac", "train", "--env", "Pendulum-v1", "--preset", "tiny", "--out", str(out),
            "--train.log_interval", "50"]  # fmt: skip
    assert cli.main([*base, "--steps", "120"]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert first["env_steps"] == 120 and first["updates"] == 120 - 50 + 1
    assert cli.main([*base, "--steps", "200", "--resume"]) == 0
    second = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert second["env_steps"] == 200 and second["updates"] == 200 - 50 + 1
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert any(r["kind"] == "train" for r in rows)


def test_sac_train_refuses_unknown_preset(tmp_path):
    with pytest.raises(SystemExit):
        cli.main(["sac", "train", "--preset", "huge", "--out", str(tmp_path)])


@pytest.mark.slow
def test_sac_generate_writes_a_racing_dataset(tmp_path, capsys):
    path = tmp_path / "oval_ode"
    argv = ["sac", "generate", str(path), "--track", "oval", "--preset", "tiny", "--steps", "80",
            "--num-envs", "2", "--max-episode-steps", "20", "--source", "ode"]  # fmt: skip
    assert cli.main(argv) == 0
    stats = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    ds = Dataset.open(path)
    assert ds.meta.track_id == "oval" and ds.meta.source_id == "ode" and ds.meta.policy == "sac"
    assert ds.meta.obs_dim == 125 and ds.meta.act_dim == 3 and ds.meta.dynamics == "ode"
    assert ds.num_episodes == stats["episodes"] >= 4
    assert ds.num_transitions == stats["transitions"]
    assert all(ds.episode(i)["obs"].shape[1] == 125 for i in range(ds.num_episodes))
