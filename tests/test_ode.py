"""Unit and equivalence tests of the Appendix C ODEs: API, conventions, input checking,
batched vs one-by-one, and both the spec (ode_spec) and the fast layer (ode) against a scalar
transcription of C.1-C.7. The behavioural tests run on the spec, the fast layer and F.9;
tests/test_ode_spec.py holds the fast layer equal to the spec equation by equation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pia.dynamics import ode, ode_simplified, ode_spec
from pia.dynamics._car import LOW_SPEED
from pia.dynamics.registry import make_dynamics
from pia.params import F3, SURFACE_GRIP

MODELS = [ode, ode_spec, ode_simplified]


def random_inputs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.zeros((n, 6))
    x[:, 0:2] = rng.uniform(-50.0, 50.0, (n, 2))
    x[:, 2] = rng.uniform(-np.pi, np.pi, n)
    x[:, 3] = rng.uniform(-2.0, 75.0, n)
    x[:, 4] = rng.normal(0.0, 2.0, n)
    x[:, 5] = rng.normal(0.0, 0.5, n)
    u = np.stack(
        [
            rng.uniform(-8.0, 8.0, n),
            rng.uniform(0.0, 1.0, n),
            rng.uniform(0.0, 1.0, n) * (rng.uniform(size=n) < 0.4),
            rng.integers(1, 7, n).astype(np.float64),
        ],
        axis=-1,
    )
    return x, u


def scalar_full_ode(x, u, grip=1.0, p=F3):
    """C.1-C.7 for one car in plain Python, written from the appendix (with the issue's
    conventions and our documented regularisation, reference/ode.md), as an independent check
    of the vectorised spec and fast layer. Only valid for vx >= slip floor (no low-speed
    blend there)."""
    _, _, psi, vx, vy, r = (float(v) for v in x)
    delta = float(u[0]) / p.steer_ratio
    thr, brk, gear = float(u[1]), float(u[2]), int(round(float(u[3])))
    assert vx >= LOW_SPEED.slip_floor_mps and math.hypot(vx, vy) >= LOW_SPEED.kin_hi_mps
    # C.2 (restoring signs)
    a_f = delta - math.atan2(vy + r * p.lf_m, vx)
    a_r = -math.atan2(vy - r * p.lr_m, vx)
    # C.3
    wb = p.lf_m + p.lr_m
    q = 0.5 * p.air_density_kgpm3 * vx * vx * p.ref_area_m2
    fzf = max(0.0, p.mass_kg * p.gravity_mps2 * p.lr_m / wb + q * p.downforce_coeff * 0.413)
    fzr = max(0.0, p.mass_kg * p.gravity_mps2 * p.lf_m / wb + q * p.downforce_coeff * 0.587)

    # C.4 (E inside the sine)
    def mf(a, t):
        phi = t.B * (a + t.Sh)
        return t.Sv + t.D * grip * math.sin(t.C * math.atan(phi - t.E * (phi - math.atan(phi))))

    fyf, fyr = fzf * mf(a_f, p.tire_front), fzr * mf(a_r, p.tire_rear)
    # C.5
    tau = p.gear_ratios[gear - 1] * p.final_drive
    rpm = min(max(vx * tau / p.wheel_radius_m * 60 / (2 * math.pi), 1700.0), 7500.0)
    torque = float(np.interp(rpm, p.torque_map_rpm, p.torque_map_nm))
    f_eng = torque * thr * tau / p.wheel_radius_m
    # C.6
    ramp = min(vx / LOW_SPEED.stop_mps, 1.0)
    drag = -q * p.drag_coeff
    fxf = -p.brake_front_n * brk * ramp
    fxr = f_eng - p.brake_rear_n * brk * ramp
    capf, capr = p.long_capacity_front * grip * fzf, p.long_capacity_rear * grip * fzr
    fxf = min(max(fxf, -capf), 0.0)
    fxr = min(max(fxr, -capr), capr)

    # C.7
    def ellipse(fx, fy, capx, capy):
        kx, ky = fx / (capx + LOW_SPEED.eps_n), fy / (capy + LOW_SPEED.eps_n)
        n = math.hypot(kx, ky)
        return (fx / n, fy / n) if n > 1 else (fx, fy)

    fxf, fyf = ellipse(fxf, fyf, capf, p.tire_front.D * grip * fzf)
    fxr, fyr = ellipse(fxr, fyr, capr, p.tire_rear.D * grip * fzr)
    # C.1
    m, sd, cd = p.mass_kg, math.sin(delta), math.cos(delta)
    return np.array(
        [
            vx * math.cos(psi) - vy * math.sin(psi),
            vx * math.sin(psi) + vy * math.cos(psi),
            r,
            (drag + fxr - fyf * sd + fxf * cd + m * vy * r) / m,
            (fyr + fxf * sd + fyf * cd - m * vx * r) / m,
            (-fyr * p.lr_m + (fxf * sd + fyf * cd) * p.lf_m) / p.yaw_inertia_kgm2,
        ]
    )


@pytest.mark.parametrize("model", [ode, ode_spec], ids=lambda m: m.__name__)
def test_derivatives_match_scalar_transcription_of_appendix_c(model):
    rng = np.random.default_rng(7)
    x, u = random_inputs(rng, 300)
    x[:, 3] = rng.uniform(LOW_SPEED.slip_floor_mps, 75.0, 300)
    grip = rng.choice(list(SURFACE_GRIP.values()), 300)
    xdot = model.derivatives(x, u, grip=grip)
    want = np.stack([scalar_full_ode(x[i], u[i], grip[i]) for i in range(300)])
    np.testing.assert_allclose(xdot, want, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize(
    "model, n",
    [
        (ode, 1000),
        (ode_spec, 200),
        (ode_simplified, 200),
        pytest.param(ode_simplified, 1000, marks=pytest.mark.slow),
    ],
    ids=["ode-1000", "ode_spec-200", "ode_simplified-200", "ode_simplified-1000"],
)
def test_batched_equals_one_by_one(model, n):
    rng = np.random.default_rng(11)
    x, u = random_inputs(rng, n)
    grip = rng.choice(list(SURFACE_GRIP.values()), n)
    batched = model.step(x, u, grip=grip)
    single = np.stack([model.step(x[i], u[i], grip=grip[i]) for i in range(n)])
    np.testing.assert_array_equal(batched, single)
    assert batched.shape == (n, 6) and batched.dtype == np.float64


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_any_leading_axes_and_broadcast_grip(model):
    rng = np.random.default_rng(3)
    x, u = random_inputs(rng, 24)
    flat = model.step(x, u, grip=0.94)
    nested = model.step(x.reshape(2, 3, 4, 6), u.reshape(2, 3, 4, 4), grip=np.full(4, 0.94))
    np.testing.assert_array_equal(nested.reshape(24, 6), flat)
    assert model.derivatives(x[0], u[0]).shape == (6,)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
@pytest.mark.parametrize("field, col", [("delta_cmd_rad", 0), ("throttle", 1), ("brake", 2),
                                        ("gear", 3)])  # fmt: skip
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_control_names_the_field(model, field, col, bad):
    x = np.zeros((5, 6))
    x[:, 3] = 20.0
    u = np.tile([0.1, 0.5, 0.0, 3.0], (5, 1))
    u[3, col] = bad
    with pytest.raises(ValueError, match=rf"control field '{field}'.*\(3,\)"):
        model.step(x, u)
    with pytest.raises(ValueError, match=field):
        model.derivatives(x, u)


def test_nonfinite_state_grip_and_bad_shapes_are_rejected():
    x = np.zeros((2, 6))
    x[1, 4] = np.nan
    u = np.zeros((2, 4))
    with pytest.raises(ValueError, match="state field 'vy_mps'"):
        ode.step(x, u)
    fast = np.zeros((3, 6))
    fast[2, 3] = 400.0
    with pytest.raises(ValueError, match=r"'vx_mps' = 400.0 at batch index \(2,\) is outside"):
        ode.step(fast, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="grip"):
        ode.step(np.zeros((2, 6)), u, grip=np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match="grip must lie"):
        ode.step(np.zeros((2, 6)), u, grip=0.0)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 4\)"):
        ode.step(np.zeros((2, 6)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 6\)"):
        ode.step(np.zeros((2, 5)), u)
    with pytest.raises(ValueError, match="do not broadcast"):
        ode.step(np.zeros((2, 6)), np.zeros((3, 4)))


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_out_of_range_controls_are_clipped_as_documented(model):
    x = np.zeros((1, 6))
    x[0, 3] = 30.0
    base = model.step(x, np.array([[0.5, 1.0, 0.0, 6.0]]))
    np.testing.assert_array_equal(model.step(x, np.array([[0.5, 1.7, -0.3, 9.0]])), base)
    np.testing.assert_array_equal(model.step(x, np.array([[0.5, 1.0, 0.0, 5.6]])), base)
    low = model.step(x, np.array([[0.5, 1.0, 0.0, 1.0]]))
    np.testing.assert_array_equal(model.step(x, np.array([[0.5, 1.0, 0.0, -2.0]])), low)
    assert not np.array_equal(low, base)


SPEC_AND_FAST = pytest.mark.parametrize("model", [ode_spec, ode], ids=lambda m: m.__name__)


@SPEC_AND_FAST
def test_slip_signs_restore_and_steering_turns_left(model):
    # positive steering wheel angle: front force to the left, yaw acceleration positive
    x = np.array([0, 0, 0, 30.0, 0, 0])
    xdot = model.derivatives(x, [1.0, 0, 0, 3])
    assert xdot[4] > 0 and xdot[5] > 0
    # a sideways drift to the left is opposed by both axles, no yaw moment sign error
    xdot = model.derivatives([0, 0, 0, 30.0, 1.0, 0], [0.0, 0, 0, 3])
    assert xdot[4] < 0
    # a positive yaw rate is damped (front pushes right, rear left)
    xdot = model.derivatives([0, 0, 0, 30.0, 0, 0.3], [0.0, 0, 0, 3])
    assert xdot[5] < 0


@SPEC_AND_FAST
def test_magic_formula_is_bounded_for_all_slips(model):
    alpha = np.linspace(-np.pi / 2, np.pi / 2, 2001)
    for tire in (F3.tire_front, F3.tire_rear):
        mf = model.magic_formula(alpha, tire, 1.0)
        assert np.abs(mf).max() <= tire.D + 1e-12
        # odd, increasing through zero with slope B C D
        np.testing.assert_allclose(mf, -mf[::-1], atol=1e-12)
        slope = model.magic_formula(np.asarray(1e-7), tire, 1.0) / 1e-7
        assert slope == pytest.approx(tire.B * tire.C * tire.D, rel=1e-6)


@SPEC_AND_FAST
def test_friction_ellipse_keeps_direction_and_caps_the_norm(model):
    rng = np.random.default_rng(5)
    fx, fy = rng.normal(0, 5000, 500), rng.normal(0, 5000, 500)
    cx, cy = np.full(500, 3000.0), np.full(500, 4000.0)
    gx, gy = model.friction_ellipse(fx, fy, cx, cy)
    norm = np.hypot(gx / (cx + 1.0), gy / (cy + 1.0))
    assert norm.max() <= 1.0 + 1e-12
    np.testing.assert_allclose(np.arctan2(gy, gx), np.arctan2(fy, fx), atol=1e-12)
    inside = np.hypot(fx / (cx + 1.0), fy / (cy + 1.0)) <= 1.0
    np.testing.assert_array_equal(gx[inside], fx[inside])


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_grip_scales_lateral_capacity(model):
    # saturated front axle at 40 m/s: lateral force scales with the grip multiplier
    x = np.array([0, 0, 0, 40.0, 0, 0])
    u = [6.0, 0, 0, 4]
    ay = {g: model.derivatives(x, u, grip=g)[4] for g in SURFACE_GRIP.values()}
    assert ay[1.0] > ay[0.94] > ay[0.86] > 0
    assert ay[0.86] / ay[1.0] == pytest.approx(0.86, rel=0.05)


@SPEC_AND_FAST
def test_rpm_follows_c5(model):
    vx = np.array([0.0, 10.0, 30.0, 80.0])
    rpm = model.engine_rpm(vx, np.array([1, 2, 4, 1]))
    tau = np.array([2.75, 2.07, 1.37, 2.75]) * 2.833
    want = np.clip(vx * tau / 0.2785 * 60 / (2 * np.pi), 1700, 7500)
    np.testing.assert_allclose(rpm, want, rtol=1e-12)
    assert rpm[0] == 1700 and rpm[3] == 7500


def test_torque_lookup_equals_linear_interpolation_of_table5():
    from pia.dynamics._bicycle import engine_torque
    from pia.dynamics._car import car_constants

    rpm = np.linspace(0.0, 7500.0, 3001)
    want = np.interp(rpm, F3.torque_map_rpm, F3.torque_map_nm)
    np.testing.assert_allclose(engine_torque(rpm, car_constants(F3)), want, rtol=0, atol=1e-9)


def test_simplified_model_is_linear_below_the_peak():
    k = ode_simplified.cornering_stiffness(F3.tire_front)
    assert k == pytest.approx(14.368 * 1.38 * 1.242)
    alpha = np.array([0.001, 0.01, 0.02])
    fy = ode_simplified.linear_tire(alpha, np.full(3, 2000.0), F3.tire_front, np.ones(3))
    np.testing.assert_allclose(fy, 2000.0 * k * alpha)
    big = ode_simplified.linear_tire(np.array([0.5]), np.array([2000.0]), F3.tire_front, 0.9)
    assert big[0] == pytest.approx(2000.0 * F3.tire_front.D * 0.9)


@pytest.mark.parametrize("name", ["ode", "ode_simplified"])
def test_dynamics_protocol_and_telemetry(name):
    dyn = make_dynamics(name)
    assert dyn.name == name and dyn.state_dim == 6
    s = dyn.initial_state(np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.array([0.1, 0.2]),
                          np.array([40.0, 0.0]))  # fmt: skip
    np.testing.assert_array_equal(s[:, 3], [40.0, 0.0])
    np.testing.assert_array_equal(s[:, 4:], 0.0)
    u = np.array([[1.5, 0.6, 0.0, 4.0], [0.0, 1.0, 0.0, 1.0]])
    grip = np.ones(2)
    for _ in range(25):
        s = dyn.step(s, u, grip)
    tel = dyn.telemetry(s, u, grip)
    for field in ("x_m", "vx_mps", "ax_g", "ay_g", "rpm", "gear", "force_feedback"):
        assert getattr(tel, field).shape == (2,), field
    assert tel.slip_angle_deg.shape == (2, 4)
    np.testing.assert_array_equal(tel.slip_angle_deg[:, 0], tel.slip_angle_deg[:, 1])
    np.testing.assert_array_equal(tel.slip_angle_deg[:, 2], tel.slip_angle_deg[:, 3])
    np.testing.assert_array_equal(tel.gear, [4, 1])
    np.testing.assert_allclose(tel.steer_wheel_deg, np.rad2deg(u[:, 0]))
    # left turn: lateral acceleration, force feedback and yaw rate are positive
    assert tel.ay_g[0] > 0.5 and 0 < tel.force_feedback[0] <= 1 and tel.yaw_rate_radps[0] > 0
    # straight-line launch: longitudinal acceleration positive, no lateral
    assert tel.ax_g[1] > 0.3 and abs(tel.ay_g[1]) < 1e-9
    assert np.all(np.abs(tel.force_feedback) <= 1.0)
    assert dyn.params_digest().startswith(name + ":")


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_standstill_with_steering_stays_at_rest(model):
    x = np.zeros((3, 6))
    u = np.array([[8.0, 0.0, 0.0, 1.0], [-8.0, 0.0, 1.0, 1.0], [0.0, 0.0, 0.0, 3.0]])
    for _ in range(50):
        x = model.step(x, u)
    np.testing.assert_array_equal(x, 0.0)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_brakes_never_drive_the_car_backwards(model):
    rng = np.random.default_rng(9)
    n = 64
    x = np.zeros((n, 6))
    x[:, 3] = rng.uniform(0.0, 25.0, n)
    x[:, 4] = rng.normal(0.0, 0.5, n)
    x[:, 5] = rng.normal(0.0, 0.2, n)
    u = np.stack([rng.uniform(-8, 8, n), np.zeros(n), rng.uniform(0.5, 1.0, n),
                  rng.integers(1, 7, n).astype(float)], -1)  # fmt: skip
    for _ in range(150):
        x = model.step(x, u)
        assert np.all(x[:, 3] >= 0.0), x[:, 3].min()
    np.testing.assert_allclose(x[:, 3:], 0.0, atol=1e-6)  # stopped, not creeping


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_start_from_rest_is_smooth(model):
    x = np.zeros((1, 6))
    vx = []
    for _ in range(50):
        x = model.step(x, np.array([[2.0, 1.0, 0.0, 1.0]]))
        vx.append(x[0, 3])
    assert np.all(np.isfinite(x)) and np.all(np.diff(vx) > 0)
    assert 5.0 < vx[-1] < 15.0  # 2 s at 2.5-7.5 m/s^2
