"""`--keep-every` (snapshots of the planner's pretraining, checkpoints/pretrain-step-NNNNNN):
impossible requests are refused by name before any work. What the snapshots hold, across an
interruption, is checked in tests/test_pipeline_smoke.py; that they change nothing, in
tests/test_pipeline_reuse.py (the same pretraining with and without them)."""

import pytest

import cli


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
