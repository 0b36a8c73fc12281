"""Pipeline configuration: presets, flags generated from the dataclasses, run-dir guards."""

import argparse

import pytest

from pia.pipeline import flags
from pia.pipeline.config import BufferConfig, RunConfig, presets
from pia.pipeline.rundir import RunDir

TRAIN = [f"train{i}" for i in range(15)]
TEST = ["testA", "testB", "testC"]


def test_presets_round_trip_through_json():
    for name, cfg in presets(TRAIN, TEST).items():
        assert RunConfig.from_dict(cfg.to_dict()) == cfg, name


def test_presets_follow_the_paper_setting():
    table = presets(TRAIN, TEST)
    assert table["ode"].finetune.dynamics == "ode" and not table["ode"].buffer.sim_tracks
    for cfg in (c for name, c in table.items() if name != "ode"):  # ode: the ODE-only check
        assert set(cfg.buffer.sim_tracks) <= set(TRAIN)  # simulator data on training tracks
        assert set(cfg.buffer.ode_tracks) <= set(TEST)  # ODE data of held-out tracks
        assert cfg.finetune.track in TEST and cfg.finetune.dynamics == "target"
    assert table["paper"].agent.preset == "paper" and table["paper"].agent.batch_size == 1024
    assert table["paper"].finetune.max_episode_steps == 15000


def test_learning_presets_run_the_cpu_model_and_tiny_only_the_smoke_test():
    """Issue 14: `tiny` is the test model; every preset that learns runs `cpu` (enc 32 /
    MLP 64 / latent 32) or larger, with Table 18's proportions of elites (N / 8) and policy
    trajectories (N x 24 / 512), and the racing presets' FOWM baseline at the agent's widths."""
    table = presets(TRAIN, TEST)
    assert table["smoke"].agent.preset == "tiny"
    for name in ("default", "mini", "ode"):
        agent = table[name].agent
        cfg = agent.tdmpc2(num_tracks=2, num_sources=2)
        assert agent.preset == "cpu", name
        assert (cfg.enc_dim, cfg.mlp_dim, cfg.latent_dim) == (32, 64, 32), name
        assert (cfg.num_samples, cfg.iterations, cfg.batch_size) == (256, 4, 256), name
        assert (cfg.num_elites, cfg.num_pi_trajs) == (32, 12), name
    for name in ("default", "mini"):
        fowm = table[name].fowm
        assert (fowm.enc_dim, fowm.mlp_dim, fowm.latent_dim) == (32, 64, 32), name


def test_standing_start_presets_pick_elites_at_temperature_5_and_the_others_as_table_18():
    """Issue 14 (reference/pipeline.md, "A sharper elite pick"): `default` and `mini` plan
    with MPPI temperature 5; `paper` and `ode` (the rolling-start check) keep Table 18's 0.5."""
    table = presets(TRAIN, TEST)
    for name, want in (("default", 5.0), ("mini", 5.0), ("paper", 0.5), ("ode", 0.5)):
        assert table[name].agent.tdmpc2(num_tracks=2, num_sources=2).temperature == want, name


def test_rolling_start_preset_weights_the_termination_head_at_a_tenth():
    """Issue 14 (reference/tdmpc2.md, "Each choice alone"): `ode` keeps the termination head
    on, with its BCE at 0.1; the standing-start presets and `paper` keep [T]'s 1."""
    table = presets(TRAIN, TEST)
    for name, want in (("default", 1.0), ("mini", 1.0), ("paper", 1.0), ("ode", 0.1)):
        cfg = table[name].agent.tdmpc2(num_tracks=2, num_sources=2)
        assert cfg.episodic and cfg.termination_coef == want, name


def test_unknown_config_key_is_named():
    blob = RunConfig().to_dict()
    blob["buffer"]["episods"] = 3
    with pytest.raises(ValueError, match="episods"):
        RunConfig.from_dict(blob)


def test_bad_values_are_refused_with_the_field_name():
    with pytest.raises(ValueError, match="buffer.generator"):
        BufferConfig(generator="ppo")
    with pytest.raises(ValueError, match="ode_fraction"):
        BufferConfig(ode_fraction=0.0)


def test_flags_come_from_the_dataclass_fields_with_their_docstrings():
    parser = argparse.ArgumentParser()
    flags.add_flags(parser, RunConfig)
    helps = {a.dest: a.help for a in parser._actions}
    assert "Gradient updates" in helps["cfg:pretrain.steps"]
    args = parser.parse_args(["--pretrain.steps", "7", "--buffer.ode_tracks", "x", "y"])
    cfg = flags.apply(RunConfig(), flags.overrides(args))
    assert cfg.pretrain.steps == 7 and cfg.buffer.ode_tracks == ("x", "y")
    assert cfg.finetune == RunConfig().finetune


def test_run_dir_refuses_a_different_config(tmp_path):
    run = RunDir(tmp_path / "run")
    cfg = presets(TRAIN, TEST)["smoke"]
    run.prepare(cfg)
    run.prepare(cfg)  # same config: resume
    other = flags.apply(cfg, {"pretrain.steps": 99})
    with pytest.raises(ValueError, match="pretrain.steps"):
        run.prepare(other)


def test_finetune_start_is_validated_and_reaches_the_env():
    from pia.pipeline.config import FinetuneConfig
    from pia.pipeline.finetune import make_env

    with pytest.raises(ValueError, match="finetune.start"):
        FinetuneConfig(start="pits")
    cfg = RunConfig(finetune=FinetuneConfig(track="oval", dynamics="ode", start="mixed"))
    env = make_env(cfg)
    assert env.core.cfg.start == "mixed"
    env.close()


def test_fields_added_later_leave_earlier_run_directories_resumable(tmp_path):
    """A field of ADDED_FIELDS at its 'as before' value is not in config.json or the
    digests, so a run directory written before the field existed resumes; any other value
    is recorded (and is another configuration)."""
    import dataclasses

    from pia.pipeline.config import ADDED_FIELDS, RunConfig
    from pia.pipeline.rundir import RunDir, config_digest

    cfg = RunConfig()
    for (section, name), before in ADDED_FIELDS.items():
        field = {f.name: f for f in dataclasses.fields(getattr(cfg, section))}[name]
        assert (
            list(field.default) == before if isinstance(before, list) else field.default == before
        )
        assert name not in cfg.experiment_dict()[section]
    old = cfg.experiment_dict()  # what a config.json of the code before the fields holds
    run = RunDir(tmp_path / "run")
    run.prepare(cfg)
    (run.config_path).write_text(__import__("json").dumps(old))
    run.check(cfg)  # resumes
    assert RunConfig.from_dict(old) == cfg and config_digest(
        RunConfig.from_dict(old)
    ) == config_digest(cfg)
    grip = dataclasses.replace(
        cfg, buffer=dataclasses.replace(cfg.buffer, ode_grip_range=(0.8, 1.05))
    )
    assert list(grip.experiment_dict()["buffer"]["ode_grip_range"]) == [0.8, 1.05]
    assert config_digest(grip) != config_digest(cfg)
    with pytest.raises(ValueError, match="ode_grip_range"):
        run.check(grip)


def test_ode_signal_masks_the_other_group_of_the_ode_samples():
    """Appendix F.4: 'geometry' (ODE G only) hides the dynamics channels of ODE samples,
    'dynamics' (ODE D only) the geometry channels; the two groups partition the 125."""
    import numpy as np

    from pia.env.observation import DYNAMICS_INDICES, GEOMETRY_INDICES, LAYOUT, OBS_DIM
    from pia.pipeline.buffer import obs_masks

    def masks(value):
        return obs_masks(flags.apply(RunConfig(), {"buffer.ode_signal": value}))

    assert masks("all") == {}
    np.testing.assert_array_equal(masks("geometry")["ode"], DYNAMICS_INDICES)
    np.testing.assert_array_equal(masks("dynamics")["ode"], GEOMETRY_INDICES)
    assert sorted([*GEOMETRY_INDICES, *DYNAMICS_INDICES]) == list(range(OBS_DIM))
    rays = [c.index for c in LAYOUT if c.name.startswith("ray_")]
    assert set(rays) <= set(GEOMETRY_INDICES) and 0 in DYNAMICS_INDICES  # speed: dynamics
    with pytest.raises(ValueError, match="ode_signal"):
        flags.apply(RunConfig(), {"buffer.ode_signal": "rays"})


def test_a_finetuning_cap_below_the_tracks_floor_is_warned_about_before_work():
    """`cli.py run --finetune.track redwood` keeps the default preset's 100 s episodes, in
    which the reference driver itself times no lap of redwood (101.6 s from rest): the run
    says so, with the flag that fixes it, before any work; the oval, a long enough cap and a
    track without a known floor say nothing."""
    from dataclasses import replace

    from pia.commands.pipeline import builtin_presets, episode_cap_warning

    base = builtin_presets()["default"]

    def warning(**kw):
        return episode_cap_warning(replace(base, finetune=replace(base.finetune, **kw)))

    assert base.finetune.track == "oval" and warning() == ""
    text = warning(track="redwood")
    assert "--finetune.max_episode_steps 2500 (100 s)" in text
    assert "redwood's 150 s floor" in text and "--finetune.max_episode_steps 3750" in text
    assert "4500" in warning(track="sequoia")
    assert warning(track="redwood", max_episode_steps=3750) == ""
    assert warning(track="alder", max_episode_steps=10) == ""
