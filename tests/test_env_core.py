"""The batched racing core on hand-computable inputs: an analytic circular track and an
exact constant-curvature car (both fakes of the Track / Dynamics protocols, defined here so
every expected number is a closed-form formula)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pia.dynamics.protocol import CONTROL_DT_S, Telemetry
from pia.env import observation as ob
from pia.env.config import EnvConfig
from pia.env.core import RacingCore, reward, wheel_positions
from pia.params import F3
from pia.track import Projection

R_M, HALF_W_M = 50.0, 5.0


class CircleTrack:
    """Counter-clockwise circle of centre radius R, borders at R +- w; start at (R, 0)."""

    def __init__(self, radius_m: float = R_M, half_width_m: float = HALF_W_M):
        self.r, self.w = radius_m, half_width_m
        self.name = "fake-circle"
        self.length_m = 2 * np.pi * radius_m
        m = int(np.ceil(self.length_m))
        s = np.linspace(0.0, self.length_m, m, endpoint=False)
        th = s / radius_m
        xy = radius_m * np.stack([np.cos(th), np.sin(th)], -1)
        self.raceline = SimpleNamespace(
            xy=xy, s_m=s, curvature_1pm=np.full(m, 1.0 / radius_m), length_m=self.length_m
        )
        self.left_border_xy = (radius_m - half_width_m) / radius_m * xy
        self.right_border_xy = (radius_m + half_width_m) / radius_m * xy
        self.start_xy = np.array([radius_m, 0.0])
        self.start_heading_rad = np.pi / 2

    def project(self, xy, s_hint_m=None):
        th = np.mod(np.arctan2(xy[:, 1], xy[:, 0]), 2 * np.pi)
        s = th * self.r
        off = self.r - np.hypot(xy[:, 0], xy[:, 1])  # positive = left (inside)
        return Projection(s_m=s, center_offset_m=off, raceline_s_m=s, raceline_offset_m=off)

    def ray_distances(self, xy, yaw_rad, angles_rad, max_range_m=200.0, s_hint_m=None):
        ang = yaw_rad[:, None] + angles_rad[None]  # (N, K)
        d = np.stack([np.cos(ang), np.sin(ang)], -1)  # (N, K, 2)
        p = xy[:, None, :]
        best = np.full(ang.shape, max_range_m)
        for rad in (self.r - self.w, self.r + self.w):  # |p + t d| = rad
            b = np.sum(p * d, -1)
            c = np.sum(p * p, -1) - rad**2
            disc = b**2 - c
            for sign in (-1.0, 1.0):
                t = -b + sign * np.sqrt(np.maximum(disc, 0.0))
                ok = (disc >= 0) & (t > 1e-9)
                best = np.where(ok, np.minimum(best, t), best)
        return best

    def raceline_curvature_ahead(self, raceline_s_m, distances_m):
        return np.full((len(raceline_s_m), len(distances_m)), 1.0 / self.r)

    def contains(self, points, s_hint_m=None):
        rad = np.hypot(points[..., 0], points[..., 1])
        return (rad >= self.r - self.w) & (rad <= self.r + self.w)


class ArcCar:
    """Drives at a fixed speed on a fixed curvature, integrated exactly; ignores control
    except for reporting it. State [x, y, yaw, v, k]."""

    name, state_dim = "arc", 5

    def __init__(self, speed_mps: float, curvature_1pm: float):
        self.v, self.k = speed_mps, curvature_1pm

    def initial_state(self, x_m, y_m, yaw_rad, speed_mps):
        n = len(x_m)
        return np.stack([x_m, y_m, yaw_rad, np.full(n, self.v), np.full(n, self.k)], -1)

    def step(self, state, control, grip):
        x, y, yaw, v, k = state.T
        ds = v * CONTROL_DT_S
        if self.k == 0.0:
            nx, ny, nyaw = x + ds * np.cos(yaw), y + ds * np.sin(yaw), yaw
        else:
            nyaw = yaw + k * ds
            nx = x + (np.sin(nyaw) - np.sin(yaw)) / k
            ny = y - (np.cos(nyaw) - np.cos(yaw)) / k
        return np.stack([nx, ny, nyaw, v, k], -1)

    def telemetry(self, state, control, grip):
        x, y, yaw, v, k = state.T
        n = len(x)
        return Telemetry(
            x_m=x, y_m=y, yaw_rad=yaw, vx_mps=v, vy_mps=np.zeros(n), yaw_rate_radps=v * k,
            ax_g=np.zeros(n), ay_g=v**2 * k / 9.81, rpm=np.full(n, 5000.0), gear=control[:, 3],
            slip_angle_deg=np.tile([1.0, 1.0, -2.0, -2.0], (n, 1)),
            force_feedback=np.full(n, 0.25), steer_wheel_deg=np.rad2deg(control[:, 0]),
        )  # fmt: skip

    def params_digest(self):
        return "arc"


def core_on_circle(v=20.0, k=1.0 / R_M, n=1, **cfg):
    return RacingCore(CircleTrack(), ArcCar(v, k), n, EnvConfig(**cfg))


def steps_until_done(core, max_steps):
    """Steps taken until car 0 terminates or truncates (max_steps if it never does)."""
    for t in range(1, max_steps + 1):
        _, _, term, trunc = core.step(np.zeros((1, 3)))
        if term[0] or trunc[0]:
            return t
    return max_steps


def test_lap_time_on_circle_is_two_pi_r_over_v():
    v = 17.3  # a lap is not a whole number of steps: interpolation matters
    core = core_on_circle(v=v)
    core.reset()
    expected = 2 * np.pi * R_M / v
    for _ in range(int(3 * expected / CONTROL_DT_S) + 2):
        core.step(np.zeros((1, 3)))
    info = core.info(0)
    assert info["lap_count"] == 3
    np.testing.assert_allclose(info["lap_times_s"], expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(info["best_lap_s"], expected, atol=1e-9)
    steps = info["episode_steps"]
    chord_m = 2 * R_M * np.sin(v * CONTROL_DT_S / (2 * R_M))  # distance = sum of chords
    np.testing.assert_allclose(info["distance_m"], chord_m * steps, rtol=1e-9)


def test_observation_channels_on_circle_by_hand():
    v = 20.0
    core = core_on_circle(v=v)
    core.reset()
    obs, r, term, trunc = core.step(np.array([[1.0, 1.0, -1.0]]))
    o = obs[0]
    lay = {c.name: c.index for c in ob.LAYOUT}
    assert o[lay["speed"]] == pytest.approx(v / 80)
    assert o[lay["gap"]] == pytest.approx(0.0, abs=1e-9)  # on the racing line
    assert o[lay["LastFF"]] == pytest.approx(0.25)
    assert o[lay["RPM"]] == pytest.approx(0.5)
    assert o[lay["accelX"]] == pytest.approx(v**2 / R_M / 9.81 / 5)  # lateral, g / 5
    assert o[lay["accelY"]] == 0.0
    assert o[lay["actualGear"]] == pytest.approx((1 + 1) / 8)  # 1st gear = AC 2
    assert o[lay["angular_velocity_y"]] == pytest.approx(v / R_M / np.pi)
    assert o[lay["local_velocity_x"]] == pytest.approx(v / 80)
    assert o[lay["local_velocity_y"]] == 0.0
    np.testing.assert_allclose(o[10:14], np.array([1, 1, -2, -2]) / 25)
    # rays from the centre line of the circle, heading tangent: left (+90) hits the inner
    # border at w, right (-90) the outer at w, ahead the outer at sqrt((R+w)^2 - R^2)
    assert o[14] * 200 == pytest.approx(HALF_W_M)
    assert o[24] * 200 == pytest.approx(HALF_W_M)
    assert o[19] * 200 == pytest.approx(np.sqrt((R_M + HALF_W_M) ** 2 - R_M**2))
    assert o[25] == 0.0
    np.testing.assert_allclose(o[26:38], (1 / R_M) / 0.1)
    # reported controls at t: steer 36 deg / 450, pedal -1 + 0.48 -> 0.24, brake 0
    np.testing.assert_allclose(o[47:50], [36.0 / 450, 0.24, 0.0], atol=1e-12)
    assert np.all(o[38:47] == 0.0) and np.all(o[50:] == 0.0)  # history < 3 steps
    assert r[0] == pytest.approx(3.6 * v / 300)
    assert not term[0] and not trunc[0]


def test_history_blocks_fill_after_three_steps_in_acgym_order():
    core = core_on_circle()
    obs0 = core.reset().copy()
    seen = [obs0[0]]
    for a in ([1.0, 1.0, 0.0], [-0.5, 0.5, 0.0], [0.25, -1.0, 1.0]):
        seen.append(core.step(np.array([a]))[0][0].copy())
    o3 = seen[3]
    for k, past in zip((3, 2, 1), seen[:3], strict=True):  # frames of t-3, t-2, t-1
        np.testing.assert_array_equal(o3[50 + (3 - k) * 25 : 75 + (3 - k) * 25], past[:25])
    # controls grouped per channel, t-3..t-1: steer block, then throttle, then brake
    np.testing.assert_array_equal(o3[38:41], [seen[j][47] for j in range(3)])
    np.testing.assert_array_equal(o3[41:44], [seen[j][48] for j in range(3)])
    np.testing.assert_array_equal(o3[44:47], [seen[j][49] for j in range(3)])
    assert np.all(seen[2][50:] == 0.0) and np.any(o3[50:] != 0.0)


def test_gap_sign_is_negative_on_the_left():
    core = core_on_circle(k=1.0 / (R_M - 2.0))  # the arc car sits 2 m inside = left
    core.reset()
    core.state.dyn[:, :2] = [[R_M - 2.0, 0.0]]
    obs = core.step(np.zeros((1, 3)))[0]
    assert obs[0, 1] * 10 == pytest.approx(-2.0, abs=1e-6)
    assert core.state.gap_m[0] == pytest.approx(-2.0, abs=1e-6)


def test_crash_when_three_wheels_leave_the_circle():
    core = core_on_circle(v=25.0, k=0.0)  # straight ahead: leaves the outer border
    core.reset()
    t = steps_until_done(core, 200) - 1
    assert core.info(0)["reason"] == "crash"
    st = core.state
    wheels = wheel_positions(st.tel.x_m, st.tel.y_m, st.tel.yaw_rad, F3.lf_m, F3.lr_m, 1.55)
    rad = np.hypot(*wheels[0].T)
    assert (rad > R_M + HALF_W_M).sum() >= 3
    # the step before, fewer than 3 wheels were out: distance to the outer border by hand
    travel = 25.0 * CONTROL_DT_S * (t + 1)
    assert np.hypot(R_M, travel + F3.lf_m) > R_M + HALF_W_M


@pytest.mark.parametrize(
    ("rule", "grace_s", "expected_steps"),
    [("paper", 5.0, 125 + 51), ("acgym", 5.0, 125 + 251), ("paper", 0.0, 51)],
)
def test_low_speed_termination_after_grace(rule, grace_s, expected_steps):
    core = core_on_circle(v=0.0, low_speed_rule=rule, low_speed_grace_s=grace_s)
    core.reset()
    t = steps_until_done(core, 1000)
    assert core.info(0)["reason"] == "low_speed"
    # armed after the grace steps; counter must exceed the duration (2 s = 50 steps)
    assert t == expected_steps


def test_moving_car_is_not_low_speed_and_truncates_at_time_limit():
    core = core_on_circle(v=10.0, max_episode_steps=40)
    core.reset()
    for _ in range(40):
        _, _, term, trunc = core.step(np.zeros((1, 3)))
    assert trunc[0] and not term[0] and core.info(0)["reason"] == "time_limit"


def test_green_surface_gains_grip_per_lap():
    core = core_on_circle(v=40.0, surface="green", green_lap_gain=1.0)  # 1 % per lap
    core.reset()
    assert core.grip()[0] == pytest.approx(0.94)
    for _ in range(int(2 * 2 * np.pi * R_M / 40.0 / CONTROL_DT_S) + 2):
        core.step(np.zeros((1, 3)))
    assert core.info(0)["lap_count"] == 2
    assert core.grip()[0] == pytest.approx(0.96)


def test_reward_formula_and_sign():
    np.testing.assert_allclose(reward(np.array([25.0]), np.array([-3.0]), 1 / 12), [0.225])
    assert reward(np.array([10.0]), np.array([24.0]), 1 / 12)[0] < 0  # unclipped (ACGym)


def test_random_start_is_seeded_and_on_the_line():
    a = core_on_circle(n=3, start="random")
    b = core_on_circle(n=3, start="random")
    a.seed([1, 2, 3])
    b.seed([1, 2, 3])
    np.testing.assert_array_equal(a.reset(), b.reset())
    assert np.all(np.abs(a.state.gap_m) < 0.05)  # raceline grid chord error on R = 50 m
    assert len(set(np.round(a.state.s_m, 6))) == 3
    info = a.info(0)
    assert info["lap_count"] == 0 and not a.state.timing[0]


@pytest.mark.parametrize("prob", [0.0, 0.5, 1.0])
def test_mixed_start_puts_a_seeded_share_at_rest_on_the_line(prob):
    core = core_on_circle(n=64, start="mixed", mixed_line_prob=prob)
    core.seed(list(range(64)))
    _, _, speed, on_line = core.start_poses(np.arange(64))
    np.testing.assert_array_equal(speed == 0.0, on_line)  # on the line = at rest
    core.seed(list(range(64)))
    core.reset()
    # the same draws again: the cars on the line are timed from t = 0, at s = 0
    np.testing.assert_array_equal(core.state.timing, on_line)
    np.testing.assert_allclose(core.state.s_m[on_line], 0.0, atol=1e-6)
    n = int(on_line.sum())
    assert {0.0: n == 0, 1.0: n == 64, 0.5: 20 <= n <= 44}[prob]
    again = core_on_circle(n=64, start="mixed", mixed_line_prob=prob)
    again.seed(list(range(64)))
    np.testing.assert_array_equal(again.reset(), core.state.obs)


def test_mixed_line_prob_is_validated():
    with pytest.raises(ValueError, match="mixed_line_prob"):
        EnvConfig(start="mixed", mixed_line_prob=1.5)


def test_bucketed_pads_to_powers_of_two_and_cuts_back():
    from pia.env.core import bucket_size, bucketed

    assert [bucket_size(k) for k in (1, 2, 3, 5, 1000, 1024)] == [1, 2, 4, 8, 1024, 1024]
    seen = []

    def fn(a, b, scale):
        seen.append(a.shape[0])
        return a * scale + b[:, None]

    a, b = np.arange(10.0).reshape(5, 2), np.arange(5.0)
    np.testing.assert_array_equal(bucketed(fn, (a, b), 2.0), a * 2.0 + b[:, None])
    assert seen == [8]
    core = core_on_circle(n=3)  # 3 cars: dynamics and geometry see batches of 4
    core.reset()
    core.step(np.zeros((3, 3)))
    assert core.state.obs.shape == (3, 125) and np.all(np.isfinite(core.state.obs))
