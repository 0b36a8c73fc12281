"""The smoke preset end to end (issue 9): artefacts, consistent metrics, and resumption
after an interruption in pretraining and in finetuning."""

import json
import math

import numpy as np
import pytest
from checkpoint_arrays import checkpoint_arrays

import cli
from pia.pipeline import finetune as finetune_mod


def _lines(run_dir, stage):
    path = run_dir / "metrics.jsonl"
    return [json.loads(x) for x in path.read_text().splitlines() if f'"{stage}"' in x]


def test_bad_configuration_names_the_problem(tmp_path, capsys):
    code = cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(tmp_path / "r"),
                     "--finetune.track", "nowhere"])  # fmt: skip
    assert code == 2
    assert "nowhere" in capsys.readouterr().err


def test_pretrain_without_buffer_says_what_to_run(tmp_path, capsys):
    assert cli.main(["pretrain", "--preset", "smoke", "--run-dir", str(tmp_path / "r")]) == 2
    assert "build-buffer" in capsys.readouterr().err


def test_smoke_pipeline_end_to_end_and_resume(tmp_path, interrupt):
    from pia.tdmpc2 import agent

    run_dir = tmp_path / "run"
    args = ["--preset", "smoke", "--run-dir", str(run_dir)]
    assert cli.main(["build-buffer", *args]) == 0

    # Interrupt pretraining after its first checkpoint (step 20 of 40) ...
    restore = interrupt(agent, "update", 25)
    with pytest.raises(KeyboardInterrupt):
        cli.main(["pretrain", *args, "--keep-every", "10"])
    restore()
    ckpts = run_dir / "checkpoints"
    kept = sorted(p.stem for p in ckpts.glob("pretrain-step-*.json"))
    assert kept == ["pretrain-step-000010", "pretrain-step-000020"]
    # the snapshot of the step the resume point was written at is that state
    latest = checkpoint_arrays(ckpts / "pretrain-latest")
    np.testing.assert_equal(checkpoint_arrays(ckpts / "pretrain-step-000020"), latest)

    # ... and finetuning during its second episode.
    assert cli.main(["pretrain", *args, "--keep-every", "10"]) == 0
    steps = [m["step"] for m in _lines(run_dir, "pretrain")]
    # step 0: the probes of the initial agent; resumed at 20: nothing redone, nothing skipped
    assert steps == [0, 10, 20, 30, 40], steps
    # snapshots (`--keep-every`) go on after the resume; the last is the stage's output
    kept = sorted(p.stem for p in ckpts.glob("pretrain-step-*.json"))
    assert kept == [f"pretrain-step-{s:06d}" for s in (10, 20, 30, 40)]
    final = checkpoint_arrays(ckpts / "pretrained")
    np.testing.assert_equal(checkpoint_arrays(ckpts / "pretrain-step-000040"), final)
    meta = json.loads((ckpts / "pretrain-step-000030.json").read_text())
    assert meta["stage"] == "pretrain-snapshot"
    assert {"config_sha256", "buffer_sha256", "track_vocab"} <= set(meta)
    assert int(agent.load(ckpts / "pretrain-step-000030")[0].step) == 30
    restore = interrupt(finetune_mod, "run_episode", 2)  # during its second episode
    with pytest.raises(KeyboardInterrupt):
        cli.main(["finetune", *args])
    restore()
    first = (run_dir / "episodes" / "finetune-0000.json").read_text()

    # `run` resumes: stages A and B are complete, C continues at episode 1, then the report.
    assert cli.main(["run", *args]) == 0
    assert (run_dir / "episodes" / "finetune-0000.json").read_text() == first
    assert [m["step"] for m in _lines(run_dir, "pretrain")] == [0, 10, 20, 30, 40]
    summaries = sorted((run_dir / "episodes").glob("finetune-*.json"))
    assert len(summaries) == 2
    from pia.store import Dataset

    online = Dataset.open(run_dir / "datasets" / "online-redwood")
    assert online.num_episodes == 2

    for name in ("config.json", "buffer.json", "metrics.jsonl", "checkpoints/pretrained.npz",
                 "checkpoints/finetune-latest.npz", "report/appendix_e.md",
                 "report/appendix_e.csv", "report/learning_curves.png",
                 "report/failure_locations.png"):  # fmt: skip
        assert (run_dir / name).exists(), name
    from pia.env.metrics import episode_metrics

    rows = [json.loads(p.read_text()) for p in summaries]
    m = episode_metrics(rows)
    assert m["episodes"] == 2
    assert m["failures"] == m["crashes"] + m["low_speed"]
    for key in ("best_reward", "failures", "miles_per_failure", "total_miles"):
        assert math.isfinite(m[key]), key
    for line in _lines(run_dir, "pretrain"):
        assert all(math.isfinite(v) for k, v in line.items() if k.startswith("train/"))
    # one namespace per metric key (finetuning logged train/train/... before issue 13)
    for stage in ("pretrain", "finetune"):
        keys = {k for line in _lines(run_dir, stage) for k in line}
        assert "train/wm_loss" in keys and not any(k.count("/") > 1 for k in keys), keys
    # issue 14's diagnostics: probes at every pretraining log line and after each episode's
    # updates, prior saturation in the update metrics, the resolved agent config on disk
    probe_keys = {"probe/rest_q_straight", "probe/rest_straight_margin", "probe/data_q_spread",
                  "probe/data_dyn_r2", "probe/data_dyn_mse"}  # fmt: skip
    for line in _lines(run_dir, "pretrain"):
        assert probe_keys <= set(line), line
    assert any(probe_keys <= set(line) for line in _lines(run_dir, "finetune"))
    assert any("train/pi_saturation_a0" in line for line in _lines(run_dir, "finetune"))
    ckpt = json.loads((run_dir / "checkpoints" / "pretrained.json").read_text())
    assert json.loads((run_dir / "agent.json").read_text()) == ckpt["config"]
    # each checkpoint records what it was made from (checked when a stage resumes)
    for name in ("pretrained", "finetune-latest"):
        meta = json.loads((run_dir / "checkpoints" / f"{name}.json").read_text())
        assert {"config_sha256", "buffer_sha256", "track_vocab"} <= set(meta), name
    table = (run_dir / "report" / "appendix_e.md").read_text()
    assert "Best Lap (s)" in table and "Miles per Failure" in table
    # smoke episodes are far shorter than a lap: the report says best lap cannot be measured
    assert "Note: the reference driver times no lap of redwood" in table
    # the baseline rows drive the agent's episodes' starts (seeds), one episode each
    baselines = json.loads((run_dir / "baselines.json").read_text())
    assert set(baselines) == {"random policy", "reference driver"}
    assert all(len(eps) == 2 for eps in baselines.values())
    assert "random policy (same task)" in table and "reference driver (same task)" in table
    assert "| PIA-MBRL-ODE (smoke, redwood, optimal) |" in table  # Table 7's row name
