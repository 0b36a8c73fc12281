"""The green surface (Table 2, Appendix B.2): grip belongs to the session, carries across
episode resets, rises 1 % per `green_lap_gain` laps (Assetto Corsa's LAP_GAIN, 132 by
default), and a resumed finetuning run restores it from its episode summaries."""

import json

import numpy as np
import pytest

import cli
from pia.env.config import EnvConfig
from pia.pipeline import finetune as finetune_mod
from pia.pipeline.rundir import RunDir
from tests.test_env_core import CONTROL_DT_S, R_M, core_on_circle


def drive_laps(core, laps: int, v: float = 40.0) -> None:
    """Step car 0 on the test circle at speed v for `laps` laps (plus two steps)."""
    for _ in range(int(laps * 2 * np.pi * R_M / v / CONTROL_DT_S) + 2):
        core.step(np.zeros((1, 3)))


def test_default_rate_is_assetto_corsas_lap_gain():
    assert EnvConfig().green_lap_gain == 132.0
    core = core_on_circle(v=40.0, surface="green")
    core.reset()
    assert core.grip()[0] == pytest.approx(0.94, abs=1e-15)
    drive_laps(core, 2)
    assert core.info(0)["lap_count"] == 2
    assert core.info(0)["session_laps"] == 2
    # +1 % per 132 laps: two laps add 0.02/132, not the old 2 %
    assert core.grip()[0] == pytest.approx(0.94 + 0.02 / 132, abs=1e-12)


def test_grip_carries_over_resets_and_caps_at_one():
    core = core_on_circle(v=40.0, surface="green", green_lap_gain=1.0)  # 1 % per lap
    core.reset()
    drive_laps(core, 2)
    assert core.grip()[0] == pytest.approx(0.96)
    core.reset()  # a new episode: the car restarts, the track keeps its rubber
    assert core.info(0)["lap_count"] == 0
    assert core.grip()[0] == pytest.approx(0.96)
    drive_laps(core, 1)
    assert core.session_laps().tolist() == [3]
    assert core.grip()[0] == pytest.approx(0.97)
    core.restore_session(500)
    assert core.grip()[0] == 1.0


def test_other_surfaces_ignore_the_session():
    for surface, grip in (("optimal", 1.0), ("dusty", 0.86)):
        core = core_on_circle(v=40.0, surface=surface, green_lap_gain=1.0)
        core.reset()
        drive_laps(core, 2)
        assert core.info(0)["session_laps"] == 2
        assert core.grip()[0] == pytest.approx(grip)


def test_restore_session_refuses_bad_counts():
    core = core_on_circle(n=2, surface="green")
    core.restore_session(np.array([3, 4]))
    assert core.session_laps().tolist() == [3, 4]
    for bad in (-1, 2.5, np.array([1, -2])):
        with pytest.raises(ValueError, match="session laps"):
            core.restore_session(bad)
    with pytest.raises(ValueError, match="green_lap_gain"):
        EnvConfig(green_lap_gain=0.0)


def test_session_laps_from_summaries(tmp_path):
    run = RunDir(tmp_path)
    run.episodes.mkdir(parents=True)
    assert finetune_mod.session_laps(run, 0, "green") == 0
    (run.episodes / "finetune-0000.json").write_text(json.dumps({"session_laps": 7}))
    assert finetune_mod.session_laps(run, 1, "green") == 7
    (run.episodes / "finetune-0000.json").write_text(json.dumps({"reason": "crash"}))
    assert finetune_mod.session_laps(run, 1, "optimal") == 0  # older summaries: no grip state
    with pytest.raises(ValueError, match="session_laps"):
        finetune_mod.session_laps(run, 1, "green")


TINY = ["--preset", "smoke", "--finetune.surface", "green", "--buffer.episodes", "1",
        "--buffer.num_envs", "1", "--pretrain.steps", "4", "--pretrain.checkpoint_every", "2",
        "--finetune.max_episode_steps", "30", "--finetune.updates_per_step", "0.05"]  # fmt: skip


@pytest.mark.slow  # a smoke pipeline run (~30 s); CI time
def test_resumed_finetuning_restores_the_session_grip(tmp_path, monkeypatch):
    """Episode 0 'drives 5 laps' (added to the session after the real episode), the run is
    cut at the start of episode 1, and the resumed run (a new env) starts episode 1 on the
    grip of 5 session laps, as the uninterrupted run did."""
    args = [*TINY, "--run-dir", str(tmp_path / "run")]
    assert cli.main(["build-buffer", *args]) == 0
    assert cli.main(["pretrain", *args]) == 0
    real, seen = finetune_mod.run_episode, []

    def episode(env, *a, **k):
        seen.append(int(env.core.session_laps()[0]))
        if len(seen) == 2:
            raise KeyboardInterrupt  # cut at the start of episode 1
        state, trans, summary = real(env, *a, **k)
        env.core.restore_session(env.core.session_laps() + 5)
        return state, trans, {**summary, "session_laps": int(env.core.session_laps()[0])}

    monkeypatch.setattr(finetune_mod, "run_episode", episode)
    with pytest.raises(KeyboardInterrupt):
        cli.main(["finetune", *args])
    assert seen == [0, 5]  # within a run the env carries the session
    assert cli.main(["finetune", *args]) == 0
    assert seen == [0, 5, 5]  # the resumed run restored it from the summary of episode 0
