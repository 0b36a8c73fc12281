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


def test_fork_at_pretraining_is_the_run_its_flags_make(tmp_path):
    """--pretrain-again takes only the datasets: pretraining the fork with a changed agent
    field gives the arrays a fresh run with that flag gives, and no dataset is generated."""
    import numpy as np

    fork = _fork_module()
    src, dst, fresh = tmp_path / "src", tmp_path / "dst", tmp_path / "fresh"
    assert cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(src)]) == 0
    with pytest.raises(FileNotFoundError, match="no pretrained checkpoint"):
        fork.fork(src, tmp_path / "early", ["agent.max_std=1"])  # at finetuning: needs one
    fork.fork(src, dst, ["agent.discount=0.9", "pretrain.steps=30"], pretrain_again=True)
    assert not (dst / "checkpoints" / "pretrained.json").exists()
    links = sorted(p.name for p in (dst / "datasets").iterdir())
    assert links and all((dst / "datasets" / n).is_symlink() for n in links)
    flags = ["--preset", "smoke", "--agent.discount", "0.9", "--pretrain.steps", "30"]
    assert cli.main(["pretrain", *flags, "--run-dir", str(dst)]) == 0
    assert sorted(p.name for p in (dst / "datasets").iterdir()) == links  # none generated
    assert cli.main(["build-buffer", *flags, "--run-dir", str(fresh)]) == 0
    assert cli.main(["pretrain", *flags, "--run-dir", str(fresh)]) == 0
    prints = [[d["fingerprint"] for d in json.loads((r / "buffer.json").read_text())["datasets"]]
              for r in (src, fresh)]  # fmt: skip
    assert prints[0] == prints[1]
    a, b = (np.load(r / "checkpoints" / "pretrained.npz", allow_pickle=False) for r in (dst, fresh))
    assert sorted(a.files) == sorted(b.files)
    assert all(np.array_equal(a[k], b[k]) for k in a.files)
    assert cli.main(["pretrain", "--preset", "smoke", "--run-dir", str(dst)]) != 0  # old flags


@pytest.mark.parametrize("change", ["buffer.episodes=3", "env.car_width_m=2", "seed=1"])
def test_fork_at_pretraining_refuses_what_the_datasets_depend_on(change):
    with pytest.raises(ValueError, match="datasets depend on|expected section.field"):
        _fork_module().parse_change(change, pretrain_again=True)
