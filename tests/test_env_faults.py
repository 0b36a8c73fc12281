"""Bad input to the environment fails fast with an error naming the call or the argument,
and gymnasium's time limit (make's max_episode_steps, a spec's, a TimeLimit by hand, make_vec
sync or vector_entry_point) truncates with reason 'time_limit'."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import pia  # noqa: F401  (registers pia/Racing-v0)
from pia.env.config import EnvConfig
from pia.env.core import RacingCore
from pia.env.metrics import episode_metrics
from pia.env.racing import RacingEnv
from pia.env.vector import RacingVectorEnv
from pia.track import circle_track

GO = np.array([0.0, 1.0, -1.0])  # full throttle, no brake


@pytest.fixture(scope="module")
def circle():
    return circle_track(100.0, 12.0)


def run_single(env, steps: int):
    env.reset(seed=0)
    for k in range(1, steps + 1):
        _, _, term, trunc, info = env.step(GO)
        if term or trunc:
            return k, trunc, info
    return steps, False, info


@pytest.mark.parametrize("limit", [5, 20_000])
def test_make_max_episode_steps_says_time_limit(circle, limit):
    # gymnasium >= 1.0 keeps the kwarg for its TimeLimit only: the reason used to be ''.
    env = gymnasium.make("pia/Racing-v0", track=circle, max_episode_steps=limit)
    assert isinstance(env, gymnasium.wrappers.TimeLimit)
    env.reset(seed=0)
    assert env.unwrapped.core.cfg.max_episode_steps == limit  # honoured by the core too
    if limit == 5:
        k, trunc, info = run_single(env, 10)
        assert (k, trunc, info["reason"], info["episode_steps"]) == (5, True, "time_limit", 5)
        assert episode_metrics([info])["failures"] == 0.0


def test_time_limit_by_hand_and_from_a_spec(circle):
    k, trunc, info = run_single(gymnasium.wrappers.TimeLimit(RacingEnv(track=circle), 4), 10)
    assert (k, trunc, info["reason"]) == (4, True, "time_limit")
    gymnasium.register(id="pia/TestLimit7-v0", entry_point="pia.env.racing:RacingEnv",
                       max_episode_steps=7)  # fmt: skip
    try:
        k, trunc, info = run_single(gymnasium.make("pia/TestLimit7-v0", track=circle), 10)
    finally:
        del gymnasium.registry["pia/TestLimit7-v0"]
    assert (k, trunc, info["reason"]) == (7, True, "time_limit")


@pytest.mark.parametrize("mode", ["sync", "vector_entry_point"])
def test_make_vec_time_limit(circle, mode):
    env = gymnasium.make_vec(
        "pia/Racing-v0", num_envs=2, vectorization_mode=mode, track=circle, max_episode_steps=3
    )
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, trunc, infos = env.step(np.tile(GO, (2, 1)))
    assert trunc.all() and list(infos["reason"]) == ["time_limit"] * 2


def test_step_before_reset_names_reset(circle):
    # Used to be AttributeError: 'NoneType' object has no attribute 'x_m'.
    with pytest.raises(ResetNeeded, match=r"step\(\) before calling env.reset\(\)"):
        RacingEnv(track=circle).step(GO)
    with pytest.raises(ResetNeeded, match=r"before calling reset\(\)"):
        RacingVectorEnv(2, track=circle).step(np.tile(GO, (2, 1)))
    core = RacingCore(circle, RacingEnv(track=circle).core.dynamics, 1)
    with pytest.raises(ResetNeeded, match="reset"):
        core.step(GO[None])
    with pytest.raises(ResetNeeded, match=r"render\(\) before"):
        RacingEnv(track=circle, render_mode="rgb_array").render()


def test_step_after_the_end_needs_reset(circle):
    env = RacingEnv(track=circle, max_episode_steps=2)
    run_single(env, 2)
    with pytest.raises(ResetNeeded, match="episode has ended"):
        env.step(GO)
    with pytest.raises(RuntimeError):  # still a RuntimeError, as before
        env.step(GO)


def test_out_of_range_actions_are_clipped(circle):
    a, b = RacingEnv(track=circle), RacingEnv(track=circle)
    a.reset(seed=0), b.reset(seed=0)
    for _ in range(3):
        oa = a.step(np.array([5.0, 1e9, -7.0]))[0]
        ob = b.step(np.array([1.0, 1.0, -1.0]))[0]
    np.testing.assert_array_equal(oa, ob)


@pytest.mark.parametrize(
    ("action", "error", "message"),
    [
        ([0.0, np.nan, 0.0], ValueError, "non-finite action nan at car 0, channel 1"),
        ([np.inf, 0.0, 0.0], ValueError, "non-finite action inf at car 0, channel 0"),
        ([0.0, 0.0], ValueError, r"shape \(3,\) \[steer, throttle, brake\], got \(2,\)"),
        ([[0.0, 0.0, 0.0]], ValueError, r"shape \(3,\) .* got \(1, 3\)"),
        ("go", ValueError, "action must be numeric"),
        (None, ValueError, r"shape \(3,\) .* got \(\)"),
    ],
)
def test_bad_actions_are_named(circle, action, error, message):
    env = RacingEnv(track=circle)
    env.reset(seed=0)
    with pytest.raises(error, match=message):
        env.step(action)


def test_bad_vector_actions_and_seeds(circle):
    env = RacingVectorEnv(2, track=circle)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 3\), got \(3,\)"):
        env.step(GO)
    with pytest.raises(ValueError, match="non-finite action nan at car 1"):
        env.step(np.array([GO, [np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="seed of env 1 must be an int >= 0"):
        env.reset(seed=[0, -1])
    with pytest.raises(ValueError, match="need 2 seeds, got 3"):
        env.reset(seed=[0, 1, 2])


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"surface": "wet"}, ValueError, "surface 'wet': choose one of"),
        ({"start": "pit"}, ValueError, "start 'pit': choose one of"),
        ({"low_speed_rule": "fia"}, ValueError, "low_speed_rule 'fia'"),
        ({"reward_alfa": 0.1}, TypeError, r"unknown environment option\(s\) \['reward_alfa'\]"),
        ({"max_episode_steps": "5"}, ValueError, "max_episode_steps must be an int, got '5'"),
        ({"max_episode_steps": 5.5}, ValueError, "max_episode_steps must be an int, got 5.5"),
        ({"max_episode_steps": 0}, ValueError, "max_episode_steps must be >= 1"),
        ({"track_width_m": -1.0}, ValueError, "track_width_m must be finite and >= 0"),
        ({"reward_alpha_per_m": np.nan}, ValueError, "reward_alpha_per_m must be finite"),
        ({"random_start_speed_frac": (0.5, np.nan)}, ValueError, "random_start_speed_frac"),
        ({"random_start_speed_frac": 0.5}, ValueError, r"must be \(lo, hi\), got 0.5"),
        ({"wheels_out_limit": 5}, ValueError, "wheels_out_limit must be in 1..4"),
        ({"config": "fast"}, TypeError, "config must be an EnvConfig, got str"),
        ({"extra_info": 4}, TypeError, "extra_info must be a mapping"),
        ({"track": 5}, TypeError, r"track must be a name, .* got int"),
        ({"track": "no-such-track"}, ValueError, "unknown track 'no-such-track'"),
        ({"dynamics": "nope"}, ValueError, "unknown dynamics 'nope'"),
        ({"dynamics": 3}, TypeError, "dynamics must be a registry name or a Dynamics"),
        ({"render_mode": "human"}, ValueError, "render_mode 'human'"),
    ],
)
def test_bad_env_arguments_are_named(circle, kwargs, error, message):
    kwargs = {"track": circle, **kwargs}
    with pytest.raises(error, match=message):
        RacingEnv(**kwargs)
    if "max_episode_steps" in kwargs:  # make() hands it to gymnasium's TimeLimit, which checks
        error, message = (TypeError, ValueError), "max_episode_steps"
    if kwargs.get("render_mode") is None:  # make() has its own fallback for 'human'
        with pytest.raises(error, match=message):
            gymnasium.make("pia/Racing-v0", **kwargs)


def test_bad_vector_arguments_are_named(circle):
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="num_envs must be an int >= 1"):
            RacingVectorEnv(bad, track=circle)
    with pytest.raises(ValueError, match="autoreset_mode 'Later': choose 'NextStep' or"):
        RacingVectorEnv(2, track=circle, autoreset_mode="Later")
    with pytest.raises(ValueError, match="ActionConfig.pedal_rate must be a number > 0"):
        EnvConfig(actions=pia.env.actions.ActionConfig(pedal_rate=0.0))


def test_bad_tracks_dir_is_named(tmp_path, monkeypatch):
    from pia.track import load_track

    with pytest.raises(FileNotFoundError, match=r"tracks_dir .*nowhere.* no centerlines/"):
        load_track("Monza", tracks_dir=tmp_path / "nowhere")
    monkeypatch.setenv("PIA_TRACKS_DIR", str(tmp_path))
    with pytest.raises(FileNotFoundError, match=r"\$PIA_TRACKS_DIR .* no centerlines/"):
        load_track("Monza")
    with pytest.raises(TypeError, match="track name must be a str or a path, got NoneType"):
        load_track(None)
