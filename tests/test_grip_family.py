"""Issue 19, the grip-parameterised ODE family (data side): `buffer.ode_grip_range` draws a
grip scale per episode of the ODE datasets (EnvConfig.grip_scale_range in the env core),
the store records it per episode (`episode_grip`), the observation does not show it, and
with the default (1, 1) everything is as before (the goldens of test_env_golden.py)."""

import json

import numpy as np
import pytest

import cli
from pia.env.config import EnvConfig
from pia.env.racing import make_core
from pia.pipeline.config import BufferConfig, RunConfig
from pia.store import Dataset, DatasetMeta, DatasetWriter, subsample
from pia.store.schema import DatasetError

RANGE = (0.8, 1.05)
SMALL = ["--preset", "smoke", "--buffer.num_envs", "2", "--buffer.max_episode_steps", "40"]


# -- configuration ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "value, message",
    [
        ((1.05, 0.8), "--buffer.ode_grip_range 1.05 0.8: must be LO HI with LO <= HI"),
        ((0.3, 1.0), "--buffer.ode_grip_range entry 0.3: must be a finite number in [0.5, 1.2]"),
        ((0.9, 1.5), "in [0.5, 1.2]"),
        ((float("nan"), 1.0), "finite"),
        ((0.9,), "must be 2 numbers"),
        ((0.9, "1"), "must be a number"),
        ([0.9, 1.0], "must be 2 numbers"),
    ],
)
def test_bad_grip_ranges_are_refused_naming_the_flag(value, message):
    with pytest.raises(ValueError, match="--buffer.ode_grip_range") as err:
        BufferConfig(ode_grip_range=value)
    assert message in str(err.value)


def test_the_range_flag_parses_two_numbers_and_round_trips_through_json(tmp_path, capsys):
    import argparse

    from pia.pipeline import flags

    parser = argparse.ArgumentParser()
    flags.add_flags(parser, RunConfig)
    args = parser.parse_args(["--buffer.ode_grip_range", "0.8", "1.05"])
    cfg = flags.apply(RunConfig(), flags.overrides(args))
    assert cfg.buffer.ode_grip_range == RANGE
    assert RunConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert RunConfig().buffer.ode_grip_range == (1.0, 1.0)  # off by default


def test_tuples_of_floats_are_validated_by_their_annotation():
    from dataclasses import dataclass

    from pia.pipeline.checks import param, tuple_arity, validate

    assert (tuple_arity("tuple[float, float]"), tuple_arity("tuple[float, ...]")) == (2, None)

    @dataclass(frozen=True)
    class Section:
        pair: tuple[float, float] = param((1.0, 2.0), lo=0)
        many: tuple[float, ...] = param((), lo=0)

    validate(Section(many=(1, 2.5, 3)), "s")
    with pytest.raises(ValueError, match="--s.pair \\(1.0, 2.0, 3.0\\): must be 2 numbers"):
        validate(Section(pair=(1.0, 2.0, 3.0)), "s")
    with pytest.raises(ValueError, match="--s.many entry -1: must be a finite number >= 0"):
        validate(Section(many=(1.0, -1)), "s")


@pytest.mark.parametrize(
    "value", [(0.0, 1.0), (1.1, 1.0), (float("inf"), float("inf")), ("a", 1.0), (True, 1.0), 1.0]
)
def test_bad_env_grip_scale_ranges_are_refused(value):
    with pytest.raises(ValueError, match="grip_scale_range"):
        EnvConfig(grip_scale_range=value)


# -- the env core ----------------------------------------------------------------------------
def family_core(n=4, start="random", grip=RANGE, seeds=(0, 1, 2, 3)):
    core = make_core(n, "oval", "ode", None, None, start=start, grip_scale_range=grip)
    core.seed(list(seeds[:n]))
    return core


def test_each_reset_draws_a_seeded_grip_scale_in_the_range():
    core = family_core()
    core.reset()
    first = core.grip_scale()
    assert ((first >= RANGE[0]) & (first <= RANGE[1])).all() and len(set(first)) == 4
    np.testing.assert_array_equal(core.grip(), first)  # optimal surface: grip 1 x scale
    core.reset(np.array([2]))  # only car 2 starts a new episode: only its grip changes
    again = core.grip_scale()
    assert again[2] != first[2] and np.array_equal(np.delete(again, 2), np.delete(first, 2))
    twin = family_core()
    twin.reset()
    np.testing.assert_array_equal(twin.grip_scale(), first)  # same seeds, same grips
    np.testing.assert_array_equal(twin.state.obs, family_core().reset())


def test_the_grip_stream_leaves_the_start_poses_as_without_the_family():
    with_family, nominal = family_core(), family_core(grip=(1.0, 1.0))
    for _ in range(3):  # a few resets: the start-pose draws stay aligned
        with_family.reset()
        nominal.reset()
        np.testing.assert_array_equal(with_family.state.su_start_m, nominal.state.su_start_m)
        np.testing.assert_array_equal(with_family.state.dyn, nominal.state.dyn)
    assert (nominal.grip_scale() == 1.0).all()


def test_vector_env_car_i_draws_the_grip_of_a_single_env_seeded_with_seed_plus_i():
    import gymnasium

    vec = gymnasium.make_vec("pia/Racing-v0", num_envs=3, vectorization_mode="vector_entry_point",
                             track="oval", grip_scale_range=RANGE)  # fmt: skip
    obs, _ = vec.reset(seed=5)
    for i in range(3):
        single = gymnasium.make("pia/Racing-v0", track="oval", grip_scale_range=RANGE)
        single_obs, info = single.reset(seed=5 + i)
        assert info["grip"] == vec.unwrapped.core.grip_scale()[i]
        assert single.observation_space.shape == (125,)  # the grip is not observed
        np.testing.assert_array_equal(single_obs, obs[i])
    assert vec.single_observation_space.shape == (125,)


class SpyDynamics:
    """The ODE, recording the grip of every step call."""

    def __init__(self):
        from pia.dynamics.registry import make_dynamics

        self.inner, self.grips = make_dynamics("ode"), []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def step(self, state, control, grip):
        self.grips.append(np.array(grip))
        return self.inner.step(state, control, grip)


def test_the_dynamics_step_with_the_surface_grip_times_the_scale():
    spy = SpyDynamics()
    cfg = EnvConfig(surface="dusty", start="random", grip_scale_range=RANGE)
    core = make_core(4, "oval", spy, None, cfg, queries="reference")  # the spec's step call
    core.seed([0, 1, 2, 3])
    core.reset()
    core.step(np.zeros((4, 3)))
    np.testing.assert_array_equal(spy.grips[-1], 0.86 * core.grip_scale())  # B.2's dusty
    assert len(set(spy.grips[-1])) == 4
    # the fast layer (the fused step) runs the same grips: the same states to rounding
    fast = make_core(4, "oval", "ode", None, cfg)
    assert fast.params.fused_step is not None
    fast.seed([0, 1, 2, 3])
    fast.reset()
    fast.step(np.zeros((4, 3)))
    for _ in range(20):
        core.step(np.full((4, 3), 0.5))
        fast.step(np.full((4, 3), 0.5))
    np.testing.assert_allclose(fast.state.dyn, core.state.dyn, atol=1e-9, rtol=0)


def test_low_grip_lowers_the_peak_lateral_acceleration_in_proportion():
    """Physics, not plumbing: the same steering input at a flying start saturates the tyres;
    the peak |a_y| scales with the grip (the ODE's D x grip, Table 4) to within 5 %."""
    peak = {}
    for g in (0.7, 1.0):
        core = make_core(1, "oval", "ode", None, None, start="flying", grip_scale_range=(g, g))
        core.reset()
        ay = []
        for _ in range(20):
            core.step(np.array([[0.3, 0.0, -1.0]]))
            ay.append(abs(core.state.tel.ay_g[0]))
        peak[g] = max(ay)
    assert peak[0.7] / peak[1.0] == pytest.approx(0.7, rel=0.05), peak


def test_the_default_draws_nothing_and_steps_on_the_surface_grip():
    core = family_core(grip=(1.0, 1.0))
    before = [r.bit_generator.state for r in core.grip_rngs]
    core.reset()
    assert [r.bit_generator.state for r in core.grip_rngs] == before  # nothing drawn
    np.testing.assert_array_equal(core.grip(), np.ones(4))
    assert not EnvConfig().grip_family and EnvConfig(grip_scale_range=(0.9, 0.9)).grip_family


# -- the store -------------------------------------------------------------------------------
def meta(**changes):
    fields = dict(obs_layout="test-4", obs_dim=4, act_dim=2, action_semantics="test",
                  track_id="t", source_id="ode")  # fmt: skip
    return DatasetMeta(**{**fields, **changes})


def write(path, grips=(0.9, 1.0, 0.85), **changes):
    rng = np.random.default_rng(0)
    with DatasetWriter(path, meta(**changes), durable=False) as w:
        for g in grips:
            params = {"grip": g} if w.meta.episode_params else None
            w.add_episode(rng.standard_normal((6, 4)), rng.uniform(-1, 1, (5, 2)),
                          rng.standard_normal(5), False, True, params=params)  # fmt: skip
    return path


def test_the_store_records_and_reads_the_grip_per_episode(tmp_path):
    ds = Dataset.open(write(tmp_path / "d", episode_params=("grip",)), verify=True)
    np.testing.assert_array_equal(ds.episode_param("grip"), [0.9, 1.0, 0.85])
    view = subsample(ds, 2 / 3, seed=0)
    np.testing.assert_array_equal(
        view.episode_param("grip"), ds.episode_param("grip")[view.episode_idx]
    )
    manifest = json.loads((tmp_path / "d" / "manifest.json").read_text())
    assert manifest["meta"]["episode_params"] == ["grip"]
    assert "episode_grip" in [f["name"] for f in manifest["fields"]]
    with pytest.raises(KeyError, match="known are"):
        ds.episode_param("mass")


def test_a_dataset_without_the_field_reads_as_nominal_grip_and_its_format_is_unchanged(tmp_path):
    path = write(tmp_path / "old")
    manifest = json.loads((path / "manifest.json").read_text())
    assert "episode_params" not in manifest["meta"]  # as every manifest before the field
    assert not (path / "episode_grip.npy").exists()
    np.testing.assert_array_equal(Dataset.open(path).episode_param("grip"), np.ones(3))


@pytest.mark.parametrize(
    "params, message",
    [
        (None, "params: got \\[\\], the dataset records \\['grip'\\]"),
        ({"grip": 0.9, "mass": 1.0}, "got \\['grip', 'mass'\\]"),
        ({"grip": float("nan")}, "params\\['grip'\\]: nan must be a finite number > 0"),
        ({"grip": 0.0}, "must be a finite number > 0"),
        ({"grip": True}, "must be a finite number > 0"),
    ],
)
def test_the_writer_refuses_missing_unexpected_or_bad_grips(tmp_path, params, message):
    path = write(tmp_path / "d", episode_params=("grip",))
    with DatasetWriter(path, meta(episode_params=("grip",)), durable=False) as w:
        with pytest.raises(DatasetError, match=message):
            w.add_episode(np.zeros((3, 4)), np.zeros((2, 2)), np.zeros(2), False, True, params)
    assert Dataset.open(path).num_episodes == 3  # nothing written
    with pytest.raises(DatasetError, match="params: got \\['grip'\\], the dataset records \\[\\]"):
        with DatasetWriter(tmp_path / "plain", meta(), durable=False) as w:
            w.add_episode(np.zeros((3, 4)), np.zeros((2, 2)), np.zeros(2), False, True, {"grip": 1})


def test_appending_with_another_episode_parameter_list_is_refused(tmp_path):
    path = write(tmp_path / "d")
    with pytest.raises(DatasetError, match="meta field episode_params differs"):
        DatasetWriter(path, meta(episode_params=("grip",)))
    with pytest.raises(ValueError, match="episode_params \\['mass'\\]"):
        meta(episode_params=("mass",))


def drop_checksums(path):
    """Make the dataset one written before checksums (still readable), so that the value
    checks, not the crc32s, meet the damage."""
    manifest = json.loads((path / "manifest.json").read_text())
    del manifest["checksums"], manifest["manifest_crc32"]
    (path / "manifest.json").write_text(json.dumps(manifest))


def poke(file, row, value):
    data = bytearray(file.read_bytes())
    data[128 + 8 * row : 128 + 8 * (row + 1)] = np.float64(value).tobytes()
    file.write_bytes(bytes(data))


@pytest.mark.parametrize("value", [float("nan"), -0.5, float("inf")])
def test_a_damaged_grip_file_is_refused_naming_it(tmp_path, value):
    path = write(tmp_path / "d", episode_params=("grip",))
    file = path / "episode_grip.npy"
    poke(file, 1, value)
    with pytest.raises(DatasetError, match=f"{file}: checksum mismatch"):
        Dataset.open(path)
    drop_checksums(path)
    with pytest.raises(DatasetError, match=f"{file}: episode 1 has grip .*not finite and > 0"):
        Dataset.open(path)


def test_a_short_or_missing_grip_file_is_refused_naming_it(tmp_path):
    from pia.store.schema import npy_header

    path = write(tmp_path / "d", episode_params=("grip",))
    file = path / "episode_grip.npy"
    data = file.read_bytes()
    file.write_bytes(npy_header("<f8", (2,)) + data[128 : 128 + 16])  # 2 of the 3 rows
    with pytest.raises(DatasetError, match=f"{file}: has 2 rows, manifest commits 3"):
        Dataset.open(path)
    file.unlink()
    with pytest.raises(DatasetError, match=f"{file}: missing"):
        Dataset.open(path)


# -- the pipeline ----------------------------------------------------------------------------
def build(run_dir, *extra):
    assert cli.main(["build-buffer", *SMALL, "--run-dir", str(run_dir), *extra]) == 0
    return {e["path"]: e for e in json.loads((run_dir / "buffer.json").read_text())["datasets"]}


def test_ode_datasets_of_a_grip_family_record_varying_grips_in_the_range(tmp_path):
    """Both sources in one run: the ODE dataset draws a grip per episode (in the range,
    varying, recorded in its meta), the target simulator's gets none; the same seed gives
    the same grips and data; another range is refused on resume."""
    extra = ["--buffer.episodes", "6", "--buffer.ode_grip_range", "0.8", "1.05"]
    entries = build(tmp_path / "a", *extra)
    ode = Dataset.open(tmp_path / "a" / "datasets" / "ode-redwood")
    grips = ode.episode_param("grip")
    assert len(grips) == ode.num_episodes >= 6  # (cars that end together all commit)
    assert ((grips >= 0.8) & (grips <= 1.05)).all() and grips.std() > 0.02
    assert len(set(grips)) == len(grips)
    assert ode.meta.episode_params == ("grip",)
    assert ode.meta.extra["grip_scale_range"] == [0.8, 1.05]
    target = Dataset.open(tmp_path / "a" / "datasets" / "target-alder")
    assert target.meta.episode_params == () and "grip_scale_range" not in target.meta.extra
    np.testing.assert_array_equal(target.episode_param("grip"), np.ones(target.num_episodes))

    again = build(tmp_path / "b", *extra)
    assert [e["fingerprint"] for e in again.values()] == [
        e["fingerprint"] for e in entries.values()
    ]
    np.testing.assert_array_equal(
        Dataset.open(tmp_path / "b" / "datasets" / "ode-redwood").episode_param("grip"), grips
    )
    nominal = build(tmp_path / "c", "--buffer.episodes", "6")
    assert nominal["datasets/target-alder"] == entries["datasets/target-alder"]  # untouched
    assert (
        nominal["datasets/ode-redwood"]["fingerprint"]
        != entries["datasets/ode-redwood"]["fingerprint"]
    )

    other = ["--buffer.episodes", "6", "--buffer.ode_grip_range", "0.8", "1.0"]
    code = cli.main(["build-buffer", *SMALL, "--run-dir", str(tmp_path / "a"), *other])
    assert code == 2  # config.json records the range: another one is another experiment


def test_a_recorded_episode_is_a_direct_run_at_its_grip(tmp_path):
    """The driver without noise is deterministic: the dataset's first episode (car 0, a line
    start) equals a direct env run at the grip the store recorded, and not one at grip 1."""
    import gymnasium

    from pia.pipeline.buffer import _driver_policy

    quiet = ["--buffer.driver_noise", "0", "--buffer.random_action_prob", "0",
             "--buffer.burst_prob", "0"]  # fmt: skip
    build(tmp_path / "r", "--buffer.sim_tracks", "--buffer.episodes", "2",
          "--buffer.ode_grip_range", "0.6", "1.0", *quiet)  # fmt: skip
    ds = Dataset.open(tmp_path / "r" / "datasets" / "ode-redwood")
    episode, grip = ds.episode(0), float(ds.episode_param("grip")[0])
    cfg = RunConfig.from_dict(json.loads((tmp_path / "r" / "config.json").read_text())).buffer

    def direct(g):
        env = gymnasium.make_vec("pia/Racing-v0", num_envs=1, track="redwood", start="line",
                                 vectorization_mode="vector_entry_point", max_episode_steps=40,
                                 grip_scale_range=(g, g))  # fmt: skip
        obs, _ = env.reset(seed=0)  # the first dataset of the run, line starts: seed 0
        policy, rng, out = _driver_policy(env.core, cfg), np.random.default_rng(0), [obs[0]]
        for _ in range(len(episode["action"])):
            obs, *_ = env.step(policy(obs, rng))
            out.append(obs[0])
        return np.array(out)

    np.testing.assert_array_equal(direct(grip), episode["obs"])
    assert not np.array_equal(direct(1.0), episode["obs"])


def test_the_sac_generator_records_the_grip_too(tmp_path):
    build(tmp_path / "s", "--buffer.sim_tracks", "--buffer.generator", "sac",
          "--buffer.sac_steps", "60", "--buffer.ode_grip_range", "0.8", "1.05")  # fmt: skip
    ds = Dataset.open(tmp_path / "s" / "datasets" / "ode-redwood")
    grips = ds.episode_param("grip")
    assert ds.meta.episode_params == ("grip",) and ds.num_episodes >= 2
    assert ((grips >= 0.8) & (grips <= 1.05)).all() and len(set(grips)) >= 2


def test_data_info_summarises_the_grip(tmp_path, capsys):
    path = write(tmp_path / "d", episode_params=("grip",))
    assert cli.main(["data", "info", str(path)]) == 0
    assert "grip per episode: mean 0.9167 std 0.06236 min 0.85 max 1" in capsys.readouterr().out
    assert cli.main(["data", "info", str(write(tmp_path / "old"))]) == 0
    assert "per episode" not in capsys.readouterr().out  # unchanged for other datasets


def test_minari_export_refuses_to_drop_the_grip(tmp_path):
    pytest.importorskip("minari")
    from pia.interop.minari import export_minari

    path = write(tmp_path / "d", episode_params=("grip",))
    with pytest.raises(ValueError, match="records \\['grip'\\] per episode.*not exported"):
        export_minari(path, "pia/grip-v0", tmp_path / "m")
