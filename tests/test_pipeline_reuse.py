"""`--reuse-pretrained`: a run whose pretraining inputs equal another's takes that run's
stage B checkpoint (the same arrays its own stage B writes) and finetunes from it; any
difference in what stage B reads, or a source without a finished stage B, means pretraining
here as usual, with a note."""

from __future__ import annotations

import json

import numpy as np
import pytest
from checkpoint_arrays import checkpoint_arrays

import cli


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Smoke datasets of a training track and of both held-out tracks on the ODE, so that
    finetuning on either is a slot already."""
    root = tmp_path_factory.mktemp("reuse") / "data"
    argv = ["build-buffer", "--preset", "smoke", "--run-dir", str(root),
            "--buffer.ode_tracks", "oval", "redwood"]  # fmt: skip
    assert cli.main(argv) == 0
    return sorted(str(p) for p in (root / "datasets").iterdir())


def _flags(data, run_dir, track, *extra):
    return ["--preset", "smoke", "--run-dir", str(run_dir), "--buffer.sim_tracks",
            "--buffer.ode_tracks", "--buffer.datasets", *data, "--finetune.track", track,
            *extra]  # fmt: skip


def _pretrain(flags, *extra):
    """build-buffer (external datasets only: instant) then pretrain; pretrain's exit code."""
    assert cli.main(["build-buffer", *flags]) == 0
    return cli.main(["pretrain", *flags, *extra])


def _arrays(run_dir):
    return checkpoint_arrays(run_dir / "checkpoints" / "pretrained")


@pytest.fixture(scope="module")
def pretrained_source(data, tmp_path_factory):
    a = tmp_path_factory.mktemp("reuse-source") / "a"
    assert _pretrain(_flags(data, a, "redwood")) == 0
    return a


def test_reused_checkpoint_equals_own_pretraining_and_finetunes(
    data, pretrained_source, tmp_path, capsys
):
    a, b, c = pretrained_source, tmp_path / "b", tmp_path / "c"
    # its own stage B, keeping snapshots (`--keep-every`), which change nothing: c's
    # pretrained arrays equal a's (no snapshots) below, as the reused ones do
    assert _pretrain(_flags(data, c, "oval"), "--keep-every", "20") == 0
    snapshots = sorted(p.stem for p in (c / "checkpoints").glob("pretrain-step-*.json"))
    assert snapshots == ["pretrain-step-000020", "pretrain-step-000040"]
    assert not list((a / "checkpoints").glob("pretrain-step-*"))
    np.testing.assert_equal(_arrays(c), _arrays(a))
    capsys.readouterr()
    assert cli.main(["run", *_flags(data, b, "oval"), "--reuse-pretrained", str(a)]) == 0
    assert "taken from" in capsys.readouterr().out
    own, reused = _arrays(c), _arrays(b)
    assert own.keys() == reused.keys()
    for k in own:
        np.testing.assert_array_equal(own[k], reused[k], err_msg=k)
    meta = json.loads((b / "checkpoints" / "pretrained.json").read_text())
    assert meta["reused_from"] == str(a.resolve())
    assert len(list((b / "episodes").glob("finetune-*.json"))) == 2  # finetuned from it
    lines = [json.loads(x) for x in (b / "metrics.jsonl").read_text().splitlines()]
    pre = [x for x in lines if x["stage"] == "pretrain"]
    assert pre and all(x["reused_from"] == str(a.resolve()) for x in pre)
    assert not any(k.startswith("probe/rest") for x in pre for k in x)  # a's task's probes
    assert any(x["stage"] == "finetune" for x in lines)


def _refusal_note(data, source, run_dir, track, *extra):
    """The note `adopt_pretrained` gives for `run_dir` (its buffer built, no stage B run)."""
    from pia.pipeline.reuse import adopt_pretrained
    from pia.pipeline.rundir import RunDir

    assert cli.main(["build-buffer", *_flags(data, run_dir, track, *extra)]) == 0
    run = RunDir(run_dir)
    notes: list[str] = []
    assert adopt_pretrained(run, run.load_config(), source, log=notes.append) is False
    assert not (run_dir / "checkpoints" / "pretrained.json").exists()
    return notes[0]


@pytest.mark.parametrize(
    "track, extra, why",
    [("oval", ("--seed", "1"), "other pretraining inputs (config.seed: 0 -> 1)"),
     ("oval", ("--agent.discount", "0.9"), "config.agent.discount"),
     ("sequoia", (), "track_vocab"),  # finetuning on a track that is no slot: a new slot
     ("oval", ("--pretrain.steps", "30"), "config.pretrain.steps")],
)  # fmt: skip
def test_other_inputs_are_refused(data, pretrained_source, tmp_path, track, extra, why):
    note = _refusal_note(data, pretrained_source, tmp_path / "b", track, *extra)
    assert why in note and note.endswith("pretraining here")


def test_unfinished_or_missing_source_is_refused(data, tmp_path):
    a = tmp_path / "a"
    assert cli.main(["build-buffer", *_flags(data, a, "redwood")]) == 0  # no stage B yet
    assert "no finished pretraining" in _refusal_note(data, a, tmp_path / "b", "oval")
    assert "not a directory" in _refusal_note(data, tmp_path / "none", tmp_path / "c", "oval")


def test_planning_only_fields_reuse_and_reach_the_checkpoint(data, pretrained_source, tmp_path):
    """agent.prior_mean / agent.max_std shape MPPI only: the checkpoint is taken, and its
    agent config (what finetuning plans with) carries this run's values, not the source's."""
    a, b = pretrained_source, tmp_path / "b"
    planning = ("--agent.prior_mean", "true", "--agent.max_std", "0.1")
    assert _pretrain(_flags(data, b, "oval", *planning), "--reuse-pretrained", str(a)) == 0
    src, own = _arrays(a), _arrays(b)
    for k in src:
        np.testing.assert_array_equal(src[k], own[k], err_msg=k)
    meta = json.loads((b / "checkpoints" / "pretrained.json").read_text())
    source_meta = json.loads((a / "checkpoints" / "pretrained.json").read_text())
    assert meta["reused_from"] == str(a.resolve())
    assert (meta["config"]["prior_mean"], meta["config"]["max_std"]) == (True, 0.1)
    assert (source_meta["config"]["prior_mean"], source_meta["config"]["max_std"]) == (False, 2.0)
    rest = {k: v for k, v in meta["config"].items() if k not in ("prior_mean", "max_std")}
    assert rest == {k: source_meta["config"][k] for k in rest}
    from pia.pipeline.rundir import RunDir

    agent_json = json.loads((RunDir(b, "pia").stage_root / "agent.json").read_text())
    assert agent_json == meta["config"]


def test_planning_only_fields_do_not_change_pretraining(data, pretrained_source, tmp_path):
    """Stage B of its own (no reuse) with every field of PLANNING_ONLY changed writes the
    arrays of the source's: what makes taking its checkpoint a cache, not a change."""
    from pia.pipeline.reuse import PLANNING_ONLY

    changed = {"prior_mean": "true", "max_std": "0.1", "min_std": "0.02", "temperature": "1.0",
               "num_samples": "64", "iterations": "2", "num_elites": "8", "num_pi_trajs": "4",
               "uncertainty": "none", "uncertainty_coef": "0.1"}  # fmt: skip
    assert set(changed) == set(PLANNING_ONLY)
    b = tmp_path / "b"
    planning = [x for name, v in changed.items() for x in (f"--agent.{name}", v)]
    assert _pretrain(_flags(data, b, "redwood", *planning)) == 0
    src, own = _arrays(pretrained_source), _arrays(b)
    assert src.keys() == own.keys()
    for k in src:
        np.testing.assert_array_equal(src[k], own[k], err_msg=k)
    meta = json.loads((b / "checkpoints" / "pretrained.json").read_text())
    assert "reused_from" not in meta and meta["config"]["uncertainty"] == "none"


def test_read_by_pretraining_is_one_definition():
    from pia.pipeline.reuse import read_by_pretraining

    assert not read_by_pretraining("finetune", "episodes")
    assert not read_by_pretraining("agent", "max_std")
    assert not read_by_pretraining("agent", "uncertainty")
    assert read_by_pretraining("agent", "discount") and read_by_pretraining("buffer", "size")


def test_ode_signal_mask_reaches_stage_b(data, pretrained_source, tmp_path):
    """`--buffer.ode_signal geometry` (Table 10's ODE G only) is read by stage B: its
    weights differ from the unmasked run's, and the source's checkpoint is not taken."""
    b = tmp_path / "b"
    note = _refusal_note(data, pretrained_source, b, "redwood", "--buffer.ode_signal", "geometry")
    assert "config.buffer.ode_signal" in note
    assert (
        cli.main(["pretrain", *_flags(data, b, "redwood", "--buffer.ode_signal", "geometry")]) == 0
    )
    src, own = _arrays(pretrained_source), _arrays(b)
    assert any(not np.array_equal(src[k], own[k]) for k in src)
