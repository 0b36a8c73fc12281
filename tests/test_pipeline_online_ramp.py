"""`finetune.online_ramp_steps`: the share of a finetuning batch from B_online grows with
B_online (issue 14); 0 is Algorithm 1's fixed share and leaves every digest as before."""

import json

import pytest

from pia.commands.pipeline import builtin_presets
from pia.pipeline.finetune import online_share
from pia.pipeline.flags import apply
from pia.pipeline.rundir import config_digest


def test_no_ramp_is_the_fixed_share():
    assert online_share(0.5, 0, 1) == 0.5
    assert online_share(0.5, 0, 10**6) == 0.5


def test_the_share_grows_to_the_fixed_one():
    shares = [online_share(0.5, 10_000, n) for n in (100, 2_500, 10_000, 100_000)]
    assert shares == sorted(shares) and shares[-1] < 0.5
    assert shares[2] == pytest.approx(0.25)  # half of online_fraction at R transitions
    assert shares[1] == pytest.approx(0.5 * 2_500 / 12_500)
    assert online_share(0.5, 10_000, 0) > 0  # never 0: the sampler takes one sample anyway


def test_the_default_leaves_config_json_and_digests_as_before():
    for name, cfg in builtin_presets().items():
        assert "online_ramp_steps" not in cfg.experiment_dict()["finetune"], name
    base = builtin_presets()["smoke"]
    ramped = apply(base, {"finetune.online_ramp_steps": 10_000})
    assert json.loads(json.dumps(ramped.experiment_dict()))["finetune"]["online_ramp_steps"] == (
        10_000
    )
    assert config_digest(ramped) != config_digest(base)


@pytest.mark.slow  # a whole smoke run (~1-4 min): the unit tests above hold the formula
def test_a_run_with_a_ramp_samples_and_logs_the_growing_share(tmp_path):
    """End to end (smoke preset): each episode's updates draw the share online_share gives
    for B_online's transitions then, and metrics.jsonl says which."""
    import cli
    from pia.pipeline.finetune import finetune_summaries
    from pia.pipeline.rundir import RunDir

    run_dir = tmp_path / "r"
    argv = ["run", "--preset", "smoke", "--run-dir", str(run_dir), "--finetune.episodes", "2",
            "--finetune.online_ramp_steps", "1000"]  # fmt: skip
    assert cli.main(argv) == 0
    lines = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    logged = [x["finetune/online_share"] for x in lines if "finetune/online_share" in x]
    steps = [s["episode_steps"] for s in finetune_summaries(RunDir(run_dir))]
    want = [online_share(0.5, 1000, sum(steps[: k + 1])) for k in range(len(steps))]
    assert logged == pytest.approx(want) and logged[0] < logged[1] < 0.5
