"""bench/fork_finetune.py: a fork of a pretrained run under other finetuning or planning
options resumes at finetuning (the run's checks accept it as the run those flags make), and
a change to anything pretraining reads is refused."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

import cli

ROOT = Path(__file__).resolve().parents[1]


def _fork_module():
    spec = importlib.util.spec_from_file_location(
        "fork_finetune", ROOT / "bench" / "fork_finetune.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fork_finetunes_without_pretraining_again(tmp_path, capsys):
    fork = _fork_module()
    src, dst = tmp_path / "src", tmp_path / "dst"
    assert cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(src)]) == 0
    assert cli.main(["pretrain", "--preset", "smoke", "--run-dir", str(src)]) == 0
    fork.fork(src, dst, ["finetune.actor=prior", "agent.max_std=0.5", "agent.prior_mean=true"])
    meta = json.loads((dst / "checkpoints" / "pretrained.json").read_text())
    assert meta["config"]["max_std"] == 0.5 and meta["config"]["prior_mean"] is True
    flags = ["--preset", "smoke", "--run-dir", str(dst), "--finetune.actor", "prior",
             "--agent.max_std", "0.5", "--agent.prior_mean", "true"]  # fmt: skip
    assert cli.main(["finetune", *flags]) == 0
    assert len(list((dst / "episodes").glob("finetune-*.json"))) == 2
    stages = {json.loads(x)["stage"] for x in (dst / "metrics.jsonl").read_text().splitlines()}
    assert stages >= {"pretrain", "finetune"}
    assert cli.main(["finetune", "--preset", "smoke", "--run-dir", str(dst)]) != 0  # old flags
    assert "another configuration" in capsys.readouterr().err


@pytest.mark.parametrize("change", ["agent.discount=0.9", "buffer.episodes=3", "seed=1", "x"])
def test_fork_refuses_changes_pretraining_reads(tmp_path, change):
    with pytest.raises(ValueError, match="pretraining reads|expected section.field"):
        _fork_module().parse_change(change)
