"""`--keep-every`: snapshots of the planner's pretraining (checkpoints/pretrain-step-NNNNNN),
kept across an interruption, equal to the state at that step, and without effect on the
result; bad values and methods without such a pretraining are refused by name."""

import json
import shutil

import numpy as np
import pytest

import cli


def _arrays(path) -> dict[str, np.ndarray]:
    with np.load(path.with_suffix(".npz"), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _same(a, b) -> bool:
    x, y = _arrays(a), _arrays(b)
    return x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)


def test_snapshots_survive_an_interruption_and_change_nothing(tmp_path, interrupt):
    from pia.tdmpc2 import agent

    run_dir, plain_dir = tmp_path / "kept", tmp_path / "plain"
    args = ["--preset", "smoke", "--run-dir", str(run_dir)]
    assert cli.main(["build-buffer", *args]) == 0
    shutil.copytree(run_dir, plain_dir)

    restore = interrupt(agent, "update", 25)  # after the checkpoint at 20 (of 40)
    with pytest.raises(KeyboardInterrupt):
        cli.main(["pretrain", *args, "--keep-every", "10"])
    restore()
    ckpts = run_dir / "checkpoints"
    assert sorted(p.name for p in ckpts.glob("pretrain-step-*.json")) == [
        "pretrain-step-000010.json", "pretrain-step-000020.json"]  # fmt: skip
    # the snapshot of the step the resume point was written at is that state
    assert _same(ckpts / "pretrain-step-000020", ckpts / "pretrain-latest")
    assert cli.main(["pretrain", *args, "--keep-every", "10"]) == 0
    kept = sorted(p.stem for p in ckpts.glob("pretrain-step-*.json"))
    assert kept == [f"pretrain-step-{s:06d}" for s in (10, 20, 30, 40)]
    assert _same(ckpts / "pretrain-step-000040", ckpts / "pretrained")
    meta = json.loads((ckpts / "pretrain-step-000030.json").read_text())
    assert meta["stage"] == "pretrain-snapshot"
    assert {"config_sha256", "buffer_sha256", "track_vocab"} <= set(meta)
    state, _ = agent.load(ckpts / "pretrain-step-000030")
    assert int(state.step) == 30

    # the same pretraining without snapshots ends in the same agent, bit for bit
    assert cli.main(["pretrain", "--preset", "smoke", "--run-dir", str(plain_dir)]) == 0
    assert not list((plain_dir / "checkpoints").glob("pretrain-step-*"))
    assert _same(plain_dir / "checkpoints" / "pretrained", ckpts / "pretrained")
    # a finished stage B keeps nothing more and says so
    assert cli.main(["pretrain", *args, "--keep-every", "5"]) == 0
    assert len(list(ckpts.glob("pretrain-step-*.json"))) == 4


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--keep-every", "-1"], "--keep-every -1"),
        (["--keep-every", "10", "--method", "sac"], "--method sac has no pretraining"),
        (["--keep-every", "10", "--reuse-pretrained", "elsewhere"], "--reuse-pretrained"),
    ],
)
def test_impossible_keep_every_is_refused_before_work(tmp_path, capsys, extra, words):
    run_dir = tmp_path / "r"
    code = cli.main(["run", "--preset", "smoke", "--run-dir", str(run_dir), *extra])
    assert code == 2
    assert words in capsys.readouterr().err
    assert not run_dir.exists()  # nothing written
