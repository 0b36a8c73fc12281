"""bench/fork_finetune.py: a fork of a pretrained run under other finetuning or planning
options resumes at finetuning (the run's checks accept it as the run those flags make), and
a change to anything pretraining reads is refused. bench/zero_shot_variants.py, on the same
pretrained run: its episode at the run's own horizon is the run's first finetuning episode."""

from __future__ import annotations

import json

import pytest
from bench_scripts import load_bench

import cli


def _fork_module():
    return load_bench("fork_finetune")


def test_fork_finetunes_without_pretraining_again(tmp_path, capsys):
    fork = _fork_module()
    src, dst = tmp_path / "src", tmp_path / "dst"
    assert cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(src)]) == 0
    assert cli.main(["pretrain", "--preset", "smoke", "--run-dir", str(src)]) == 0
    zero_shot = load_bench("zero_shot_variants")
    capsys.readouterr()
    zero_shot.main([str(src), "--horizons", "3", "1"])
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["horizon"], r["trained_horizon"]) for r in rows] == [(3, 3), (1, 3)]
    with pytest.raises(SystemExit, match="not a horizon"):
        zero_shot.main([str(src), "--horizons", "0"])
    # "1" for a float field: recorded as 1.0, as the command line's flag digests it
    fork.fork(src, dst, ["finetune.actor=prior", "agent.max_std=1", "agent.prior_mean=true"])
    meta = json.loads((dst / "checkpoints" / "pretrained.json").read_text())
    assert meta["config"]["max_std"] == 1.0 and meta["config"]["prior_mean"] is True
    assert isinstance(json.loads((dst / "config.json").read_text())["agent"]["max_std"], float)
    flags = ["--preset", "smoke", "--run-dir", str(dst), "--finetune.actor", "prior",
             "--agent.max_std", "1", "--agent.prior_mean", "true"]  # fmt: skip
    assert cli.main(["finetune", *flags]) == 0
    assert len(list((dst / "episodes").glob("finetune-*.json"))) == 2
    stages = {json.loads(x)["stage"] for x in (dst / "metrics.jsonl").read_text().splitlines()}
    assert stages >= {"pretrain", "finetune"}
    assert cli.main(["finetune", "--preset", "smoke", "--run-dir", str(dst)]) != 0  # old flags
    assert "another configuration" in capsys.readouterr().err
    # the source's own first finetuning episode is the one zero_shot_variants drove at H 3
    assert cli.main(["finetune", "--preset", "smoke", "--run-dir", str(src)]) == 0
    first = json.loads((src / "episodes" / "finetune-0000.json").read_text())
    ours = (first["episode_steps"], round(first["distance_m"], 1))
    assert ours == (rows[0]["steps"], rows[0]["distance_m"])


@pytest.mark.parametrize("change", ["agent.discount=0.9", "buffer.episodes=3", "seed=1", "x"])
def test_fork_refuses_changes_pretraining_reads(tmp_path, change):
    with pytest.raises(ValueError, match="pretraining reads|expected section.field"):
        _fork_module().parse_change(change)
