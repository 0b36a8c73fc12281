"""Issue 13: every configuration field is validated when the configuration is built, so a bad
flag stops the command before any work and before config.json is written, naming the flag."""

import dataclasses
from dataclasses import dataclass

import pytest

import cli
from pia.pipeline.config import NO_FLAG, AgentConfig, BufferConfig, RunConfig

BAD = [
    ("--name", [""], "empty"),
    ("--seed", ["-1"], "[0, 1_000_000]"),
    ("--seed", ["1000001"], "[0, 1_000_000]"),
    ("--buffer.sim_tracks", ["nowhere"], "not a loadable track"),
    ("--buffer.ode_tracks", ["redwood", "redwood"], "repeats"),
    ("--buffer.ode_dynamics", ["warp"], "choose one of"),
    ("--buffer.ode_signal", ["rays"], "choose one of"),
    ("--buffer.ode_params", ["no/such/params.json"], "not a readable parameter file"),
    ("--buffer.ode_grip_range", ["1.05", "0.8"], "must be LO HI with LO <= HI"),
    ("--buffer.ode_grip_range", ["0.3", "1.0"], "entry 0.3: must be a finite number in [0.5, 1.2]"),
    ("--buffer.ode_grip_range", ["0.9", "nan"], "finite"),
    ("--buffer.generator", ["ppo"], "choose one of"),
    ("--buffer.episodes", ["0"], ">= 1"),
    ("--buffer.num_envs", ["0"], ">= 1"),
    ("--buffer.max_episode_steps", ["-3"], ">= 1"),
    ("--buffer.max_episode_steps", ["2"], "shorter than the planning horizon 3"),
    ("--buffer.driver_noise", ["-0.1"], ">= 0"),
    ("--buffer.driver_lookahead_floor_m", ["nan"], ">= 0"),
    ("--buffer.random_action_prob", ["1.5"], "in [0, 1]"),
    ("--buffer.burst_prob", ["-0.01"], "in [0, 1]"),
    ("--buffer.burst_steps", ["0"], ">= 1"),
    ("--buffer.line_start_fraction", ["2"], "in [0, 1]"),
    ("--buffer.sac_steps", ["0"], ">= 1"),
    ("--buffer.sim_fraction", ["0"], "in (0, 1]"),
    ("--buffer.ode_fraction", ["1.01"], "in (0, 1]"),
    ("--buffer.ode_fraction", ["0.1"], "keeps no episode"),  # 0.1 of 2 episodes
    ("--buffer.datasets", ["data:2"], "fraction must be in (0, 1]"),
    ("--buffer.datasets", ["data:half"], "not a fraction"),
    ("--agent.preset", ["huge"], "choose one of ['cpu', 'paper', 'small', 'tiny']"),
    ("--agent.uncertainty", ["bayes"], "choose one of"),
    ("--agent.task_conditioning", ["some"], "choose one of"),
    ("--agent.batch_size", ["0"], ">= 1"),
    ("--agent.num_samples", ["0"], ">= 1"),
    ("--agent.iterations", ["0"], ">= 1"),
    ("--agent.discount", ["1"], "in (0, 1)"),
    ("--agent.num_elites", ["-1"], ">= 0"),
    ("--agent.num_pi_trajs", ["-2"], ">= -1"),
    ("--agent.episodic", ["maybe"], "must be true or false"),
    ("--agent.termination_detach", ["maybe"], "must be true or false"),
    ("--agent.entropy_form", ["bell"], "choose one of"),
    ("--agent.bc_coef", ["-0.5"], ">= 0"),
    ("--agent.bc_coef", ["nan"], "finite"),
    ("--agent.max_std", ["0"], "> 0"),
    ("--agent.max_std", ["0.01"], "min_std"),
    ("--agent.prior_mean", ["often"], "must be true or false"),
    ("--agent.enc_dim", ["0"], ">= 1"),
    ("--agent.mlp_dim", ["0"], ">= 1"),
    ("--agent.latent_dim", ["0"], ">= 1"),
    ("--agent.latent_dim", ["12"], "the TD-MPC2 config refuses"),  # not a multiple of 8
    ("--agent.num_enc_layers", ["0"], ">= 1"),
    ("--agent.num_q", ["1"], ">= 2"),
    ("--agent.dropout", ["1"], "in [0, 1)"),
    ("--agent.simnorm_dim", ["0"], ">= 1"),
    ("--agent.num_bins", ["1"], ">= 2"),
    ("--agent.vmin", ["nan"], "finite"),
    ("--agent.vmax", ["inf"], "finite"),
    ("--agent.log_std_min", ["nan"], "finite"),
    ("--agent.log_std_max", ["inf"], "finite"),
    ("--agent.horizon", ["0"], ">= 1"),
    ("--agent.min_std", ["0"], "> 0"),
    ("--agent.temperature", ["0"], "> 0"),
    ("--agent.uncertainty_coef", ["-1"], ">= 0"),
    ("--agent.lr", ["0"], "> 0"),
    ("--agent.enc_lr", ["-0.0001"], "> 0"),
    ("--agent.grad_clip_norm", ["0"], "> 0"),
    ("--agent.consistency_coef", ["-1"], ">= 0"),
    ("--agent.reward_coef", ["-1"], ">= 0"),
    ("--agent.value_coef", ["-1"], ">= 0"),
    ("--agent.rho", ["0"], "in (0, 1]"),
    ("--agent.entropy_coef", ["-1"], ">= 0"),
    ("--agent.termination_coef", ["-1"], ">= 0"),
    ("--agent.tau", ["1.5"], "in (0, 1]"),
    ("--agent.scale_tau", ["0"], "in (0, 1]"),
    ("--pretrain.steps", ["-5"], ">= 1"),
    ("--pretrain.steps", ["0"], ">= 1"),
    ("--pretrain.checkpoint_every", ["0"], ">= 1"),
    ("--pretrain.log_every", ["0"], ">= 1"),
    ("--finetune.track", ["nowhere"], "not a loadable track"),
    ("--finetune.track", [""], "empty"),
    ("--finetune.surface", ["ice"], "choose one of ['dusty', 'green', 'optimal']"),
    ("--finetune.dynamics", ["warp"], "choose one of ['ode', 'ode_simplified', 'target']"),
    ("--finetune.episodes", ["0"], ">= 1"),
    ("--finetune.max_episode_steps", ["0"], ">= 1"),
    ("--finetune.max_episode_steps", ["2"], "shorter than the planning horizon 3"),
    ("--finetune.updates_per_step", ["-1"], ">= 0"),
    ("--finetune.updates_per_step", ["nan"], ">= 0"),
    ("--finetune.online_fraction", ["2"], "2.0: must be a finite number in (0, 1)"),
    ("--finetune.online_fraction", ["1"], "in (0, 1)"),
    ("--finetune.lr_scale", ["0"], "in (0, 1]"),
    ("--finetune.lr_scale", ["1.5"], "in (0, 1]"),
    ("--finetune.online_ramp_steps", ["-1"], ">= 0"),
    ("--finetune.eval_episodes", ["0"], ">= 1"),
    ("--finetune.start", ["pits"], "choose one of"),
    ("--finetune.actor", ["mppi"], "choose one of"),
    (
        "--method",
        ["dqn"],
        "choose one of ['pia', 'pia-ac', 'fowm', 'iql', 'sac', 'tdmpc2-scratch', 'sac-ode']",
    ),
    ("--fowm.preset", ["huge"], "choose one of ['default', 'paper', 'tiny']"),
    ("--fowm.mlp_dim", ["0"], ">= 1"),
    ("--fowm.enc_dim", ["0"], ">= 1"),
    ("--fowm.latent_dim", ["0"], ">= 1"),
    ("--fowm.batch_size", ["0"], ">= 1"),
    ("--fowm.num_samples", ["0"], ">= 1"),
    ("--fowm.num_elites", ["0"], ">= 1"),
    ("--fowm.num_elites", ["1000"], "the FOWM config refuses"),  # > population 32 + 3
    ("--fowm.iterations", ["0"], ">= 1"),
    ("--fowm.discount", ["1"], "in (0, 1)"),
    ("--fowm.uncertainty_coef", ["-1"], ">= 0"),
    ("--fowm.task_conditioning", ["some"], "choose one of"),
    ("--fowm.steps", ["0"], ">= 1"),
    ("--iql.preset", ["huge"], "choose one of ['default', 'paper', 'tiny']"),
    ("--iql.batch_size", ["0"], ">= 1"),
    ("--iql.gamma", ["0"], "in (0, 1)"),
    ("--iql.expectile", ["1"], "in (0, 1)"),
    ("--iql.temperature", ["-1"], ">= 0"),
    ("--iql.steps", ["0"], ">= 1"),
    ("--sac.preset", ["huge"], "choose one of ['paper', 'smoke', 'tiny']"),
    ("--sac.batch_size", ["0"], ">= 1"),
    ("--sac.start_steps", ["-1"], ">= 0"),
    ("--sac.utd_ratio", ["-0.5"], ">= 0"),
    ("--sac.warm_start_steps", ["0"], ">= 1"),
    ("--env.green_lap_gain", ["0"], "green_lap_gain must be > 0"),
    ("--env.reward_alpha_per_m", ["nan"], "must be finite and >= 0"),
    ("--env.low_speed_rule", ["fia"], "choose one of ['acgym', 'paper']"),
    ("--env.low_speed_grace_s", ["-1"], "must be finite and >= 0"),
    ("--env.wheels_out_limit", ["5"], "must be in 1..4"),
    ("--env.track_width_m", ["0"], "track_width_m must be > 0"),
    ("--env.random_start_speed_frac", ["0.8", "0.4"], "0 <= lo <= hi"),
]


def config_flags(cls=RunConfig, prefix="") -> set[str]:
    out = set()
    for f in dataclasses.fields(cls):
        if f"{prefix}{f.name}" in NO_FLAG:
            continue  # set by the stages (RunConfig's STAGE_ENV_FIELDS): no flag
        if dataclasses.is_dataclass(f.default_factory):
            out |= config_flags(f.default_factory, f"{prefix}{f.name}.")
        else:
            out.add(f"--{prefix}{f.name}")
    return out


def test_every_field_of_the_run_config_has_a_bad_value_case():
    """A field added to any section (agent included) fails here until it is covered."""
    missing = config_flags() - {flag for flag, _, _ in BAD}
    assert not missing, f"add bad-value cases for {sorted(missing)}"


@pytest.mark.parametrize("flag, values, message", BAD, ids=[f"{f}={v}" for f, v, _ in BAD])
@pytest.mark.parametrize("command", ["build-buffer", "run"])
def test_bad_flag_stops_before_any_work_naming_the_flag(tmp_path, capsys, command, flag, values,
                                                        message):  # fmt: skip
    run_dir = tmp_path / "r"
    assert cli.main([command, "--preset", "smoke", "--run-dir", str(run_dir), flag, *values]) == 2
    err = capsys.readouterr().err
    assert flag in err and message in err, err
    assert not run_dir.exists()  # no config.json froze the bad value: the corrected rerun works


def test_a_detached_termination_head_without_a_head_is_refused(tmp_path, capsys):
    run_dir = tmp_path / "r"
    argv = ["run", "--preset", "smoke", "--run-dir", str(run_dir), "--agent.episodic", "false",
            "--agent.termination_detach", "true"]  # fmt: skip
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "--agent.termination_detach" in err and "needs episodic" in err, err
    assert not run_dir.exists()


def test_the_value_reported_is_the_value_given(capsys):
    code = cli.main(["build-buffer", "--preset", "smoke", "--finetune.online_fraction", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "--finetune.online_fraction 2.0" in err and "-1.0" not in err


def test_config_json_with_wrong_types_is_refused_naming_the_field():
    blob = RunConfig().to_dict()
    blob["pretrain"]["steps"] = "many"
    with pytest.raises(ValueError, match="--pretrain.steps 'many': must be an integer"):
        RunConfig.from_dict(blob)
    blob = RunConfig().to_dict()
    blob["buffer"]["sim_tracks"] = "oval"
    with pytest.raises(ValueError, match="--buffer.sim_tracks 'oval': must be a list"):
        RunConfig.from_dict(blob)
    blob = RunConfig().to_dict()
    blob["agent"] = [1, 2]
    with pytest.raises(ValueError, match="config.agent: expected an object"):
        RunConfig.from_dict(blob)
    with pytest.raises(ValueError, match="--seed True: must be an integer"):
        RunConfig(seed=True)


def test_a_field_without_a_rule_is_a_programming_error():
    from pia.pipeline.checks import param, validate

    @dataclass(frozen=True)
    class Section:
        checked: int = param(1, lo=1)
        unchecked: int = 2

    with pytest.raises(TypeError, match="Section.unchecked has no validation rule"):
        validate(Section(), "section")
    with pytest.raises(ValueError, match="--section.checked 0: must be an integer >= 1"):
        validate(Section(checked=0), "section")


def test_every_agent_field_reaches_the_tdmpc2_config():
    """AgentConfig fields are copied by name onto TDMPC2Config: a new one needs no more code."""
    agent = AgentConfig(preset="tiny", batch_size=7, num_samples=40, iterations=3,
                        discount=0.9, uncertainty="fowm", task_conditioning="none")  # fmt: skip
    tcfg = agent.tdmpc2(num_tracks=4, num_sources=2)
    from pia.pipeline.config import PRESET_FIELDS
    from pia.tdmpc2.config import preset

    derived = {"num_elites", "num_pi_trajs"}  # their defaults mean "Table 18's proportion"
    for f in dataclasses.fields(AgentConfig):
        if f.name not in derived | {"preset"} | set(PRESET_FIELDS):
            assert getattr(tcfg, f.name) == getattr(agent, f.name), f.name
    tiny = preset("tiny")
    other = {"enc_dim": 24, "mlp_dim": 48, "latent_dim": 32, "num_enc_layers": 3, "num_q": 3,
             "dropout": 0.25, "simnorm_dim": 4, "num_bins": 51, "vmin": -5.0, "vmax": 5.0,
             "log_std_min": -5.0, "log_std_max": 1.0, "horizon": 5, "min_std": 0.1,
             "temperature": 1.0, "uncertainty_coef": 0.01, "lr": 1e-4, "enc_lr": 1e-4,
             "grad_clip_norm": 10.0, "consistency_coef": 20.0, "reward_coef": 0.2,
             "value_coef": 0.2, "rho": 0.7, "entropy_coef": 1e-4, "termination_coef": 0.5,
             "tau": 0.05, "scale_tau": 0.05}  # fmt: skip
    assert set(other) == set(PRESET_FIELDS)
    agent_fields = {f.name for f in dataclasses.fields(AgentConfig)} - {"preset"}
    slots = {"num_tracks", "num_sources"}  # the experiment's one-hot slots, derived
    assert {f.name for f in dataclasses.fields(tiny)} == agent_fields | slots  # all reachable
    for name, value in other.items():  # None keeps the preset's value; a given one wins
        assert getattr(tcfg, name) == getattr(tiny, name), name
        assert value != getattr(tiny, name), name
        given = dataclasses.replace(agent, **{name: value}).tdmpc2(4, 2)
        assert getattr(given, name) == value, name
    assert (tcfg.num_tracks, tcfg.enc_dim) == (4, 16)  # the tiny preset's width
    # Table 18's proportions of the population (64 and 24 of 512), not the preset's counts
    assert (tcfg.num_elites, tcfg.num_pi_trajs) == (5, 2)
    given = dataclasses.replace(agent, num_elites=7, num_pi_trajs=0).tdmpc2(4, 2)
    assert (given.num_elites, given.num_pi_trajs) == (7, 0)  # an explicit value wins
    paper = AgentConfig(preset="paper").tdmpc2(4, 2)
    assert (paper.num_elites, paper.num_pi_trajs) == (64, 24)


def test_bool_flags_parse_strictly():
    from pia.pipeline.flags import parse_bool

    assert [parse_bool(t) for t in ("true", "False", "1", "off")] == [True, False, True, False]
    assert parse_bool("yes please") == "yes please"  # refused by validation, naming the flag
    with pytest.raises(ValueError, match="--agent.episodic 'yes please': must be true or false"):
        AgentConfig(episodic="yes please")


def test_a_refused_agent_combination_names_the_agent_flags(monkeypatch):
    from pia.tdmpc2.config import TDMPC2Config

    real = TDMPC2Config.__post_init__

    def stricter(self):  # stands for a cross-field rule of a later TD-MPC2 field
        real(self)
        if self.iterations == 3 and self.num_samples == 40:
            raise ValueError("iterations=3 needs num_samples != 40")

    monkeypatch.setattr(TDMPC2Config, "__post_init__", stricter)
    expected = "--agent.preset 'tiny' with .*--agent.iterations 3.*refuses.*num_samples != 40"
    with pytest.raises(ValueError, match=expected):
        AgentConfig(preset="tiny", num_samples=40, iterations=3)


def test_generated_fraction_that_keeps_no_episode_is_refused():
    with pytest.raises(ValueError, match="--buffer.sim_fraction 0.2 of --buffer.episodes 2"):
        BufferConfig(sim_fraction=0.2, episodes=2)
    BufferConfig(sim_fraction=0.2, episodes=2, generator="sac")  # SAC: episodes not known yet


def test_unknown_preset_and_a_run_dir_that_is_a_file_are_named(tmp_path, capsys):
    assert cli.main(["build-buffer", "--preset", "huge"]) == 2
    assert "--preset 'huge': choose one of" in capsys.readouterr().err
    file = tmp_path / "run"
    file.write_text("not a directory")
    for command in ("build-buffer", "eval", "report"):
        assert cli.main([command, "--preset", "smoke", "--run-dir", str(file)]) == 2
        assert f"--run-dir {file} is a file" in capsys.readouterr().err
    assert file.read_text() == "not a directory"
