"""Issue 17, one config tree: RunConfig holds the environment's rules (`env`, pia.env's
EnvConfig), every stage builds its environment from it, and run directories made before the
section existed keep their config digests."""

import dataclasses
import json

import pytest

import cli
from pia.collect import racing_meta
from pia.commands.pipeline import builtin_presets
from pia.env.config import EnvConfig, changed_rules
from pia.env.vector import RacingVectorEnv
from pia.pipeline import flags
from pia.pipeline.config import NO_FLAG, STAGE_ENV_FIELDS, RunConfig
from pia.pipeline.finetune import make_env
from pia.pipeline.rundir import config_digest

RULES = {"env.low_speed_rule": "acgym", "env.reward_alpha_per_m": 0.05,
         "env.random_start_speed_frac": (0.5, 0.7)}  # fmt: skip


def smoke(changes=None) -> RunConfig:
    return flags.apply(builtin_presets()["smoke"], dict(changes or {}))


def test_default_rules_leave_config_json_and_digests_as_before_the_section():
    """config.json and every digest of a run without env changes do not name the section, so
    the committed experiment cells and older run directories resume."""
    for name, cfg in builtin_presets().items():
        blob = cfg.experiment_dict()
        assert "env" not in blob and "lr_scale" not in blob["finetune"], name
        assert RunConfig.from_dict(blob) == cfg  # the section is its default when absent
    changed = smoke(RULES)
    assert changed.experiment_dict()["env"]["low_speed_rule"] == "acgym"
    assert config_digest(changed) != config_digest(smoke())


def test_changed_rules_round_trip_through_config_json():
    cfg = smoke(RULES)
    again = RunConfig.from_dict(json.loads(json.dumps(cfg.experiment_dict())))
    assert again == cfg and again.env.random_start_speed_frac == (0.5, 0.7)


def test_every_stage_environment_carries_the_rules_and_its_own_fields():
    cfg = smoke({**RULES, "finetune.surface": "dusty", "finetune.start": "mixed",
                 "buffer.line_start_fraction": 0.25})  # fmt: skip
    f, b = cfg.finetune, cfg.buffer
    fine = cfg.finetune_env()
    assert (fine.surface, fine.start) == ("dusty", "mixed")
    assert fine.max_episode_steps == f.max_episode_steps
    data = cfg.data_env("mixed", (0.9, 1.0))
    assert (data.surface, data.start) == ("optimal", "mixed")
    assert data.max_episode_steps == b.max_episode_steps
    assert data.mixed_line_prob == 0.25 and data.grip_scale_range == (0.9, 1.0)
    for env_cfg in (fine, data):
        assert env_cfg.low_speed_rule == "acgym" and env_cfg.reward_alpha_per_m == 0.05
        assert env_cfg.random_start_speed_frac == (0.5, 0.7)
    env = make_env(cfg)  # what finetuning, evaluation, the baselines and SAC scratch drive in
    try:
        assert env.unwrapped.core.cfg == fine
    finally:
        env.close()


def test_the_rules_reach_a_run_from_the_command_line(tmp_path):
    run_dir = tmp_path / "r"
    argv = ["build-buffer", "--preset", "smoke", "--run-dir", str(run_dir),
            "--env.low_speed_rule", "acgym", "--buffer.episodes", "1", "--buffer.num_envs", "1",
            "--buffer.max_episode_steps", "20"]  # fmt: skip
    assert cli.main(argv) == 0
    blob = json.loads((run_dir / "config.json").read_text())
    assert blob["env"]["low_speed_rule"] == "acgym"
    manifests = sorted((run_dir / "datasets").glob("*/manifest.json"))
    assert manifests
    for path in manifests:  # each generated dataset records the rules it was driven under
        meta = json.loads(path.read_text())["meta"]
        assert meta["extra"]["env_rules"] == {"low_speed_rule": "acgym"}


def test_a_dataset_under_default_rules_records_nothing_new():
    env = RacingVectorEnv(num_envs=1, track="oval")
    try:
        assert "env_rules" not in racing_meta(env, "ode", "test", 0).extra
    finally:
        env.close()
    assert changed_rules(EnvConfig()) == {}
    assert changed_rules(EnvConfig(wheels_out_limit=4)) == {"wheels_out_limit": 4}


@pytest.mark.parametrize("name", sorted(STAGE_ENV_FIELDS))
def test_stage_fields_have_no_env_flag_and_are_refused_in_config_json(name, capsys):
    assert f"env.{name}" in NO_FLAG
    with pytest.raises(SystemExit) as stop:  # argparse's own refusal
        cli.main(["build-buffer", "--preset", "smoke", f"--env.{name}", "x"])
    assert stop.value.code == 2 and "unrecognized arguments" in capsys.readouterr().err
    values = {"surface": "green", "start": "random", "mixed_line_prob": 0.2,
              "max_episode_steps": 99, "grip_scale_range": [0.9, 1.0],
              "actions": {"relative": True, "steer_rate_deg": 10.0, "pedal_rate": 0.48,
                          "steer_lock_deg": 240.0}}  # fmt: skip
    blob = smoke().experiment_dict()
    blob["env"] = {**json.loads(json.dumps(dataclasses.asdict(EnvConfig()))), name: values[name]}
    with pytest.raises(ValueError, match=rf"env\.{name} .*each stage sets it"):
        RunConfig.from_dict(blob)


def test_a_bad_rule_in_config_json_names_its_place():
    blob = smoke().experiment_dict()
    blob["env"] = {"wheels_out_limit": 7}
    with pytest.raises(ValueError, match=r"config\.env: wheels_out_limit must be in 1\.\.4"):
        RunConfig.from_dict(blob)


def test_an_experiments_rules_reach_its_dataset_cells(tmp_path):
    """An experiment's --env.* flags change how its datasets are driven: its dataset cells
    carry them (and so get their own ids), as they carry its --buffer.* flags."""
    from dataclasses import replace

    from pia.experiments.definitions import EXPERIMENTS
    from pia.experiments.plan import make_plan

    plain = make_plan(EXPERIMENTS["tiny"], tmp_path / "a", seeds=1)
    ruled = make_plan(replace(EXPERIMENTS["tiny"], flags=("--env.low_speed_rule", "acgym")),
                      tmp_path / "b", seeds=1)  # fmt: skip
    data = [c for c in ruled.cells if c.kind == "dataset"]
    assert data and all("--env.low_speed_rule" in c.argv for c in data)
    ids = {c.id for c in plain.cells if c.kind == "dataset"}
    assert ids.isdisjoint({c.id for c in data})
