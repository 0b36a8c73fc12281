"""RacingEnv / RacingVectorEnv on real pia.track geometry with the ODE: gymnasium API,
observation channels by hand on a circle and on a straight, vector == single, autoreset."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pia  # noqa: F401  (registers pia/Racing-v0)
from pia.env import observation as ob
from pia.env.racing import RacingEnv
from pia.env.vector import RacingVectorEnv, episode_infos
from pia.params import F3
from pia.track import circle_track, stadium_track

R_M, W_M = 100.0, 12.0


@pytest.fixture(scope="module")
def circle():
    return circle_track(R_M, W_M)


@pytest.fixture(scope="module")
def stadium():
    return stadium_track(600.0, 60.0, W_M)


def test_check_env_passes(circle):
    env = gymnasium.make("pia/Racing-v0", track=circle, dynamics="ode", max_episode_steps=50)
    check_env(env.unwrapped, skip_render_check=True)


def test_reset_observation_on_circle_by_hand(circle):
    env = RacingEnv(track=circle)
    obs, info = env.reset(seed=0)
    assert obs.shape == (125,) and obs.dtype == np.float32
    st = env.core.state
    x, y, yaw = st.tel.x_m[0], st.tel.y_m[0], st.tel.yaw_rad[0]
    r0 = np.hypot(x, y)
    # at rest in the grid slot (on the centreline), heading along the circle (anticlockwise)
    assert np.hypot(st.tel.vx_mps[0], st.tel.vy_mps[0]) == 0.0
    assert r0 == pytest.approx(R_M, abs=1e-6)
    assert np.cos(yaw - (np.arctan2(y, x) + np.pi / 2)) == pytest.approx(1.0, abs=1e-6)
    r_line = float(np.mean(np.hypot(*circle.raceline.xy.T)))  # the racing line: a circle too
    # gap: ACGym's signed offset from the racing line, negative = left (the inside here)
    assert obs[1] * 10.0 == pytest.approx(-(r_line - r0), abs=0.05)
    assert obs[6] == pytest.approx(2 / 8)  # 1st gear, AC counting
    inner, outer = R_M - W_M / 2, R_M + W_M / 2
    rays = obs[14:25].astype(np.float64) * 200
    tol = 0.05  # m: the track's clearance grid (1 m cells) and regula falsi
    assert rays[0] == pytest.approx(outer - r0, abs=tol)  # -90 deg: right = outside
    assert rays[10] == pytest.approx(r0 - inner, abs=tol)  # +90 deg: left = inside
    # ahead: meets the outer border at phi = acos(r0 / outer), where the corridor's chords
    # (within 0.025 m of the border, pia.track.corridor) put the hit up to 0.025 / sin(phi) off
    tol_ahead = tol + 0.025 / np.sin(np.arccos(r0 / outer))
    assert rays[5] == pytest.approx(np.sqrt(outer**2 - r0**2), abs=tol_ahead)
    # +72 deg: towards the inner border, hits it (closest root of |p + t d| = inner)
    phi = yaw + np.deg2rad(72.0)
    p, d = np.array([x, y]), np.array([np.cos(phi), np.sin(phi)])
    b, c = p @ d, p @ p - inner**2
    assert rays[9] == pytest.approx(-b - np.sqrt(b * b - c), abs=tol)
    # curvature ahead: the racing line is a circle of radius r_line (left turn: positive)
    # rtol 3e-3: the track's racing-line spline has a 0.14 % curvature ripple at its seam
    np.testing.assert_allclose(obs[26:38] * 0.1, 1.0 / r_line, rtol=3e-3)
    assert obs[25] == 0.0
    np.testing.assert_array_equal(obs[38:47], 0.0)
    np.testing.assert_array_equal(obs[47:50], 0.0)  # centred, pedals released
    np.testing.assert_array_equal(obs[50:], 0.0)
    assert info["reason"] == "" and info["lap_count"] == 0 and info["grip"] == 1.0


def test_straight_channels_by_hand(stadium):
    """On the long straight the borders are lines y = +-W/2: rays at angle a to the left
    hit at (W/2 - y) / sin(a); gap is minus the offset from the racing line."""
    env = RacingEnv(track=stadium)
    obs, _ = env.reset(seed=0)
    st = env.core.state
    x, y, yaw = st.tel.x_m[0], st.tel.y_m[0], st.tel.yaw_rad[0]
    assert yaw == pytest.approx(0.0, abs=1e-3) and abs(x) < 1.0  # start: mid lower straight
    rays = obs[14:25].astype(np.float64) * 200
    for j, a in enumerate(ob.RAY_ANGLES_RAD):
        if abs(a) < 1e-9:
            continue  # ahead: > 200 m of straight
        wall = (W_M / 2 - y) if a > 0 else (W_M / 2 + y)
        expected = min(wall / abs(np.sin(a + yaw)), 200.0)
        if expected < 150:  # shallow rays reach the curve: not a straight-line formula
            assert rays[j] == pytest.approx(expected, abs=0.05), f"ray {j} at {np.rad2deg(a)}"
    assert rays[5] == pytest.approx(200.0)
    proj = stadium.project(np.array([[x, y]]), None)
    assert obs[1] * 10 == pytest.approx(-proj.raceline_offset_m[0], abs=1e-5)
    # drive straight ahead at full throttle for 1 s: speed, gear, rpm channels consistent
    for _ in range(25):
        obs, r, term, trunc, info = env.step(np.array([0.0, 1.0, -1.0]))
    tel = env.core.state.tel
    assert obs[0] * 80 == pytest.approx(np.hypot(tel.vx_mps[0], tel.vy_mps[0]), rel=1e-6)
    # from rest, 1 s, pedal ramping over 5 steps; the ODE has no launch clutch, so it pulls
    # from idle torque (~100 N m): about 0.5 g, below the 1.2 g rear traction limit
    assert 3.0 < obs[0] * 80 < 12.0
    gear = round(obs[6] * 8) - 1
    tau = F3.gear_ratios[gear - 1] * F3.final_drive
    rpm = tel.vx_mps[0] * tau / F3.wheel_radius_m * 60 / (2 * np.pi)
    assert obs[3] * 1e4 == pytest.approx(max(rpm, F3.rpm_min), rel=1e-3)
    assert obs[5] * 5 > 0.3  # longitudinal acceleration, g
    assert abs(obs[4] * 5) < 0.05  # no lateral acceleration on a straight
    # straight ahead: forward velocity = speed; lateral velocity, yaw rate, slip angles and
    # the force-feedback proxy ~ 0 (no steering)
    assert obs[8] * 80 == pytest.approx(obs[0] * 80, abs=1e-3)
    assert abs(obs[9] * 20) < 1e-2 and abs(obs[7] * np.pi) < 1e-2
    np.testing.assert_allclose(obs[10:14] * 25, 0.0, atol=0.1)
    assert abs(obs[2]) < 0.02
    np.testing.assert_allclose(obs[47:50], [0.0, 1.0, 0.0])  # full throttle held, no brake
    assert r == pytest.approx(3.6 * obs[0] * 80 * (1 - abs(obs[1] * 10) / 12) / 300, rel=1e-5)
    assert info["distance_m"] == pytest.approx(info["progress_m"], rel=1e-3)  # straight


def test_vector_env_equals_single_envs(circle):
    n, steps = 3, 60
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1, 1, (steps, n, 3))
    actions[:, :, 1] = np.abs(actions[:, :, 1])
    venv = RacingVectorEnv(n, track=circle, start="random")
    vobs, _ = venv.reset(seed=100)
    singles = [RacingEnv(track=circle, start="random") for _ in range(n)]
    sobs = [e.reset(seed=100 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    for t in range(steps):
        vo, vr, vterm, vtrunc, _ = venv.step(actions[t])
        for i, e in enumerate(singles):
            if e.core.state.reason[0] != 0:  # NextStep autoreset in the vector env
                so, _ = e.reset()
                sr, st_, str_ = 0.0, False, False
            else:
                so, sr, st_, str_, _ = e.step(actions[t, i])
            np.testing.assert_array_equal(vo[i], so, err_msg=f"obs of car {i} at step {t}")
            assert (vr[i], vterm[i], vtrunc[i]) == (sr, st_, str_), f"car {i} step {t}"


def test_make_vec_and_next_step_autoreset(circle):
    env = gymnasium.make_vec(
        "pia/Racing-v0", num_envs=2, vectorization_mode="vector_entry_point", track=circle,
        max_episode_steps=5,
    )  # fmt: skip
    obs0, _ = env.reset(seed=3)
    a = np.tile([0.0, 1.0, -1.0], (2, 1))
    for _ in range(4):
        _, _, _, trunc, _ = env.step(a)
        assert not trunc.any()
    _, _, _, trunc, infos = env.step(a)
    assert trunc.all() and list(infos["reason"]) == ["time_limit"] * 2
    rows = episode_infos(infos, trunc)
    assert len(rows) == 2 and rows[0]["episode_steps"] == 5 and rows[0]["distance_m"] > 0
    obs, r, term, trunc, infos = env.step(a)  # the autoreset step
    np.testing.assert_array_equal(obs, obs0)
    np.testing.assert_array_equal(r, 0.0)
    assert not term.any() and not trunc.any() and (infos["episode_steps"] == 0).all()


def test_same_step_autoreset_keeps_final_obs(circle):
    env = RacingVectorEnv(2, track=circle, max_episode_steps=3, autoreset_mode="SameStep")
    obs0, _ = env.reset(seed=1)
    a = np.tile([0.0, 1.0, -1.0], (2, 1))
    for _ in range(3):
        obs, r, term, trunc, infos = env.step(a)
    assert trunc.all()
    np.testing.assert_array_equal(obs, obs0)  # already reset
    assert infos["final_obs"][0, 0] > 0  # the last observation: moving
    assert list(infos["final_info"]["reason"]) == ["time_limit"] * 2


def test_random_action_episodes_stay_finite(circle):
    env = RacingVectorEnv(4, track=circle, start="random")
    env.reset(seed=11)
    env.action_space.seed(11)
    for _ in range(150):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r))


def test_bad_inputs_raise(circle):
    env = RacingEnv(track=circle)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="surface"):
        RacingEnv(track=circle, surface="wet")
    with pytest.raises(ValueError, match="start"):
        RacingEnv(track=circle, start="pit")
    with pytest.raises(TypeError, match="unknown environment option"):
        RacingEnv(track=circle, reward_alfa=0.1)
    with pytest.raises(ValueError, match="unknown track"):
        RacingEnv(track="no-such-track")


def test_extra_info_and_unwrapped_core(circle):
    env = gymnasium.make("pia/Racing-v0", track=circle, extra_info={"track_id": 4})
    _, info = env.reset(seed=0)
    assert info["track_id"] == 4 and env.unwrapped.core.n == 1


def test_render_rgb_array(circle):
    pytest.importorskip("matplotlib")
    env = RacingEnv(track=circle, render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (480, 480, 3) and img.dtype == np.uint8
    assert img.std() > 5  # not a blank canvas


def test_wheel_test_shortcut_equals_full_contains(stadium):
    """Cars far inside skip track.contains: the wheel count must equal the full test."""
    from pia.env.core import wheel_positions

    n = 6
    env = RacingVectorEnv(n, track=stadium, start="random")
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    checked_near = 0
    for _ in range(50):
        a = np.stack([rng.uniform(-1, 1, n), np.ones(n), -np.ones(n)], -1)
        _, _, term, trunc, _ = env.step(a)
        st = env.core.state
        wheels = wheel_positions(st.tel.x_m, st.tel.y_m, st.tel.yaw_rad, F3.lf_m, F3.lr_m, 1.55)
        full = (~stadium.contains(wheels, st.s_m)).sum(axis=1)
        live = (st.reason == 0) | term | trunc  # cars observed this step, crashes included
        np.testing.assert_array_equal(st.wheels_out[live], full[live])
        checked_near += int((full[live] > 0).sum())
    assert checked_near > 0  # the scenario did bring wheels over a border


def test_ode_crash_and_low_speed_scenarios(circle):
    # full right lock at full throttle on an anticlockwise circle: off the outside
    env = RacingEnv(track=circle, relative_actions=False)
    env.reset(seed=0)
    for _ in range(400):
        obs, r, term, trunc, info = env.step(np.array([-1.0, 1.0, -1.0]))
        if term or trunc:
            break
    assert term and info["reason"] == "crash" and info["wheels_out"] >= 3 and obs[25] == 1.0
    # brake held from rest: armed after the 5 s grace, ended after 2 more seconds
    env = RacingEnv(track=circle, relative_actions=False)
    env.reset(seed=0)
    term = trunc = False
    while not (term or trunc):
        _, _, term, trunc, info = env.step(np.array([0.0, -1.0, 1.0]))
    assert term and info["reason"] == "low_speed" and info["episode_steps"] == 125 + 51
