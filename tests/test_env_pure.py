"""The env core as pure functions (pia.env.core: `reset` / `step` over frozen `EnvParams`
and an `EnvState`): inputs are never written, a copied state stepped twice gives the same
result, the same seeds give the same state, the wrappers are these functions, and the car
the env places and tests for wheels out is the dynamics' own."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pia.dynamics.gearbox import start_gear
from pia.dynamics.ode import OdeDynamics
from pia.env import core as pure
from pia.env.config import EnvConfig
from pia.env.core import RacingCore, ResetNeeded
from pia.env.racing import RacingEnv, make_core
from pia.params import F3
from pia.track import circle_track
from tests.test_env_core import R_M, ArcCar, CircleTrack

LONG_CAR = dataclasses.replace(F3, lf_m=3.5, lr_m=0.5, final_drive=2.0)
"""Not the F3: the front axle further ahead, the rear one closer (the wheels), a longer
final drive (the start gear)."""


class CarArc(ArcCar):
    """The exact arc car of test_env_core, carrying a car's parameters as dynamics do."""

    def __init__(self, speed_mps: float, curvature_1pm: float, params=F3):
        super().__init__(speed_mps, curvature_1pm)
        self.params = params


@pytest.fixture(scope="module")
def circle():
    return circle_track(100.0, 12.0)


def fake_params(n=3, v=20.0, k=1.0 / R_M, car=F3, **cfg) -> pure.EnvParams:
    return pure.make_params(CircleTrack(), CarArc(v, k, car), n, EnvConfig(**cfg))


def assert_states_equal(a: pure.EnvState, b: pure.EnvState) -> None:
    for name in pure.EnvState._fields[:-1]:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert (a.tel is None) == (b.tel is None)
    if a.tel is not None:
        for name, value in vars(a.tel).items():
            np.testing.assert_array_equal(value, getattr(b.tel, name), err_msg=f"tel.{name}")


def drive(params, state, steps, rng):
    """`steps` pure steps with random actions (cars that end are reset, as autoreset)."""
    for _ in range(steps):
        state, *_, term, trunc, _ = pure.step(params, state, rng.uniform(-1, 1, (3, 3)))
        if (term | trunc).any():
            state, _, _ = pure.reset(params, state, np.flatnonzero(term | trunc))
    return state


@pytest.mark.parametrize("start", ["line", "random", "mixed"])
def test_step_and_reset_write_nothing_they_are_given(circle, start):
    params = pure.make_params(
        circle, OdeDynamics(), 3, EnvConfig(start=start, max_episode_steps=30)
    )
    state, _, _ = pure.reset(params, [5, 6, 7])
    state = drive(params, state, 20, np.random.default_rng(0))
    action = np.array([[0.5, 1.0, -1.0], [-1.0, 0.2, -1.0], [0.0, -1.0, 1.0]])
    ends = 0
    for _ in range(15):  # across a time-limit end: frozen cars, a partial reset
        before, a0 = pure.copy_state(state), action.copy()
        new, *_, term, trunc, _ = pure.step(params, state, action)
        assert_states_equal(state, before)
        np.testing.assert_array_equal(action, a0)
        if (term | trunc).any():
            ends += 1
            done = np.flatnonzero(term | trunc)
            before = pure.copy_state(new)
            after, _, _ = pure.reset(params, new, done)
            assert_states_equal(new, before)  # the reset wrote nothing either
            keep = np.setdiff1d(np.arange(3), done)
            np.testing.assert_array_equal(after.dyn[keep], new.dyn[keep])  # others as they were
            new = after
        state = new
    assert ends > 0
    # the params are frozen: read-only tables, no attribute can be set
    assert not params.raceline.xy.flags.writeable and not params.grid_xy.flags.writeable
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.cfg = EnvConfig()


def test_a_copied_state_stepped_twice_gives_the_same_result(circle):
    params = pure.make_params(circle, OdeDynamics(), 3, EnvConfig(start="random"))
    state = drive(params, pure.reset(params, [1, 2, 3])[0], 10, np.random.default_rng(1))
    a = np.random.default_rng(2).uniform(-1, 1, (3, 3))
    one = pure.step(params, pure.copy_state(state), a)
    two = pure.step(params, pure.copy_state(state), a)
    again = pure.step(params, state, a)  # and the original, after both
    assert_states_equal(one[0], two[0])
    assert_states_equal(one[0], again[0])
    for x, y in zip(one[1:5], two[1:5], strict=True):
        np.testing.assert_array_equal(x, y)
    for k in one[5]:
        np.testing.assert_array_equal(one[5][k], two[5][k], err_msg=k)


@pytest.mark.parametrize("start", ["random", "mixed"])
def test_reset_with_the_same_seeds_gives_the_same_state(start):
    params = fake_params(start=start, grip_scale_range=(0.8, 1.2))
    a, obs_a, _ = pure.reset(params, [3, 4, 5])
    b, obs_b, _ = pure.reset(params, pure.make_key([3, 4, 5]))  # the key the seeds make
    assert_states_equal(a, b)
    np.testing.assert_array_equal(obs_a, obs_b)
    c, _, _ = pure.reset(params, [3, 4, 6])
    assert c.s_m[2] != a.s_m[2] and c.s_m[0] == a.s_m[0]  # seeds are per car
    # the next episode continues each car's generator: other starts, the same for a twin
    a2, _, _ = pure.reset(params, a)
    b2, _, _ = pure.reset(params, b)
    assert_states_equal(a2, b2)
    assert all(not np.array_equal(a2.key[i], a.key[i]) for i in range(3))
    assert (a2.grip_scale != a.grip_scale).all()
    # randomness is data: the key is numpy's generator state, drawn as numpy draws
    gen = np.random.default_rng(3)
    n_u = 3 if start == "mixed" else 2
    gen.random(n_u)
    assert pure.generator(a.key[0, pure.START_RNG]).bit_generator.state == gen.bit_generator.state


def test_reset_keeps_the_session_and_refuses_a_partial_first_reset():
    params = fake_params(n=2, v=40.0, surface="green")
    state = pure.restore_session(params, pure.init(params, [0, 1]), np.array([3, 4]))
    state, _, _ = pure.reset(params, state)
    assert state.session_laps.tolist() == [3, 4]  # the track's rubber outlives episodes
    with pytest.raises(RuntimeError, match="reset all cars before a partial reset"):
        pure.reset(params, pure.init(params), [1])
    with pytest.raises(ResetNeeded, match="before calling reset"):
        pure.step(params, pure.init(params), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="need 2 seeds"):
        pure.init(params, [1, 2, 3])


def test_the_wrappers_are_the_pure_functions(circle):
    params = pure.make_params(circle, OdeDynamics(), 1, EnvConfig(start="random"))
    env = RacingEnv(track=circle, start="random")
    obs, info = env.reset(seed=9)
    state, pobs, pinfo = pure.reset(params, 9)
    np.testing.assert_array_equal(obs, pobs[0].astype(np.float32))
    assert info == pure.car_info(pinfo, 0)
    for a in np.random.default_rng(3).uniform(-1, 1, (10, 3)):
        obs, r, term, trunc, info = env.step(a)
        state, pobs, pr, pterm, ptrunc, pinfo = pure.step(params, state, a[None])
        np.testing.assert_array_equal(obs, pobs[0].astype(np.float32))
        assert (r, term, trunc) == (pr[0], pterm[0], ptrunc[0])
        assert info == pure.car_info(pinfo, 0)
    assert_states_equal(env.core.state, state)


def test_the_env_car_is_the_dynamics_car(circle):
    dyn = OdeDynamics(params=LONG_CAR)
    assert make_core(1, circle, dyn, None, None).car is LONG_CAR
    env = RacingEnv(track=circle, dynamics=dyn, start="flying")
    obs, _ = env.reset(seed=0)
    assert env.core.params.car is LONG_CAR
    speed = np.hypot(env.core.state.tel.vx_mps, env.core.state.tel.vy_mps)
    gear = int(start_gear(LONG_CAR, speed)[0])
    assert gear != int(start_gear(F3, speed)[0])  # the flying start tells the cars apart
    assert env.core.state.gear[0] == gear and obs[6] == pytest.approx((gear + 1) / 8)
    assert RacingEnv(track=circle).core.car is F3  # the default ODE carries F3
    assert RacingCore(CircleTrack(), ArcCar(1.0, 0.0), 1).car is F3  # no params: F3


def test_the_wheels_out_test_uses_the_dynamics_car():
    """Straight off the circle (test_env_core's crash): the long car's front wheels reach
    the border first, and at its crash step the F3's wheels would still be inside."""

    def crash_step(car):
        params = fake_params(n=1, v=25.0, k=0.0, car=car)
        state, _, _ = pure.reset(params, [0])
        for t in range(1, 200):
            state, _, _, term, _, info = pure.step(params, state, np.zeros((1, 3)))
            if term[0]:
                assert info["reason"][0] == "crash"
                return t, state
        raise AssertionError("no crash")

    t_long, state = crash_step(LONG_CAR)
    t_f3, _ = crash_step(F3)
    assert t_long < t_f3
    tel = state.tel

    def out(car):
        w = pure.wheel_positions(tel.x_m, tel.y_m, tel.yaw_rad, car.lf_m, car.lr_m, 1.55)
        return int((np.hypot(*w[0].T) > R_M + 5.0).sum())

    assert state.wheels_out[0] == out(LONG_CAR) >= 3 > out(F3)


def test_the_periodic_lookups_are_numpys_periodic_interp(circle):
    """Track.widths_at and the reference driver build np.interp's periodic table once
    (pia.track.curves.PeriodicInterp, a single-car hot spot): the same values, bit for bit,
    across laps, at the nodes, at the seam, negative and non-finite arclengths."""
    from pia.env.driver import ReferenceDriver
    from pia.track.curves import PeriodicInterp

    length = circle.length_m
    x = np.concatenate([
        np.random.default_rng(0).uniform(-3 * length, 3 * length, 20_000),
        circle.s_m, circle.s_m + length, -circle.s_m,
        [0.0, -0.0, length, np.nextafter(length, 0.0), 1e-300, np.nan, np.inf],
    ])  # fmt: skip
    with np.errstate(invalid="ignore"):  # inf mod L is NaN, for numpy as for these
        wl, wr = circle.widths_at(x)
        np.testing.assert_array_equal(
            wl, np.interp(x, circle.s_m, circle.width_left_m, period=length)
        )
        np.testing.assert_array_equal(
            wr, np.interp(x, circle.s_m, circle.width_right_m, period=length)
        )
        driver = ReferenceDriver(circle)
        rl = circle.raceline
        expected = np.interp(x % rl.length_m, rl.s_m, driver.v_ref_mps, period=rl.length_m)
        np.testing.assert_array_equal(driver.target_speed(x), expected)
        shuffled = np.random.default_rng(1).permutation(len(rl.s_m))  # any order of the nodes
        table = PeriodicInterp(rl.s_m[shuffled], (rl.xy[shuffled, 0],), rl.length_m)
        np.testing.assert_array_equal(
            table(x)[0], np.interp(x, rl.s_m[shuffled], rl.xy[shuffled, 0], period=rl.length_m)
        )
