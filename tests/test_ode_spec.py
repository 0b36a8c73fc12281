"""The fast layer of the Appendix C ODE equals its spec, equation by equation.

Spec: pia/dynamics/ode_spec.py (C.1 -> C.7 as the paper writes them, plain NumPy). Fast
layer: pia/dynamics/ode.py with _bicycle.py and _car.py (axle-stacked, in-place, skip flags,
folded constants, a grid lookup for Table 5), which the environment runs. The spec is the
reference: a failure names the equation, the quantity, the car and both values.

Tolerance: |fast - spec| <= atol(unit) + RTOL |spec| per quantity (RTOL, ATOL below).
Reason: both are float64 evaluations of the same formulas; they differ only in rounding,
because the fast layer evaluates in another operation order (multiplies by a folded 1/m and
1/I_z, precomputes per-period products such as tau / R_w 60 / 2pi and 1/2 rho S C_L eta, sums
the RK4 stages in place) and looks Table 5 up by grid arithmetic instead of np.interp. Each
quantity then differs by a few ulp of its operands. Measured maxima (2026-12-15, seeds 0-4
of every draw and car below): tyre angle and slip angles bit-identical; forces 1.1e-11 N on
forces up to 3.9e4 N (worst against its tolerance: 1.8e-12 N on an F_xr of 5.7 N, the
cancellation of a 1.7 kN drive force against the brake); rpm 2.7e-12; xdot 5.7e-14 m/s^2;
after one period 5.7e-14 m, 4.4e-16 rad, 1.4e-14 m/s; after 100 periods 6e-13 m and m/s.
The tolerances sit >= 58x above these; a 1e-9 relative change of one coefficient in either
layer exceeds them and is named (`test_a_perturbed_coefficient_is_caught_and_named`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pia.dynamics import _bicycle, gearbox, ode, ode_spec
from pia.dynamics._car import STATE_FIELDS
from pia.params import F3, Pacejka

RTOL = 1e-12
"""Relative part of every tolerance, -."""

ATOL = {"rad": 1e-13, "-": 1e-13, "N": 1e-10, "rpm": 1e-9, "m/s": 1e-11, "m/s^2": 1e-11,
        "rad/s": 1e-12, "rad/s^2": 1e-11, "m": 1e-11}  # fmt: skip
"""Absolute part per unit."""

STAGES = (
    ("delta", "C.2 tyre angle delta = delta_cmd / steer_ratio", "rad"),
    ("alpha_f", "C.2 slip angle alpha_f", "rad"),
    ("alpha_r", "C.2 slip angle alpha_r", "rad"),
    ("w", "C.1 low-speed blend weight w (decision 7)", "-"),
    ("F_zf", "C.3 normal load F_zf", "N"),
    ("F_zr", "C.3 normal load F_zr", "N"),
    ("F_yf_raw", "C.4 lateral force F_yf (raw)", "N"),
    ("F_yr_raw", "C.4 lateral force F_yr (raw)", "N"),
    ("gear", "C.5 gear g = round(G), clipped", "-"),
    ("tau", "C.5 overall ratio tau", "-"),
    ("rpm", "C.5 engine speed rpm", "rpm"),
    ("F_eng", "C.5 drive force F_eng = T(rpm) D tau / R_w", "N"),
    ("F_drag", "C.6 drag F_drag", "N"),
    ("F_xf_raw", "C.6 brake demand F_xf", "N"),
    ("F_xr_raw", "C.6 drive/brake demand F_xr", "N"),
    ("F_xf_lim", "C.6 capacity limit on F_xf", "N"),
    ("F_xr_lim", "C.6 capacity limit on F_xr", "N"),
    ("F_xf", "C.7 friction ellipse, front F_x", "N"),
    ("F_yf", "C.7 friction ellipse, front F_y", "N"),
    ("F_xr", "C.7 friction ellipse, rear F_x", "N"),
    ("F_yr", "C.7 friction ellipse, rear F_y", "N"),
)
"""(quantity of ode_spec.Forces, where in Appendix C, unit), in evaluation order."""

XDOT = tuple(zip(("Xdot", "Ydot", "psidot", "vxdot", "vydot", "rdot"),
                 ("C.1 kinematics",) * 3 + ("C.1 equations of motion (+ decision 7 terms)",) * 3,
                 ("m/s", "m/s", "rad/s", "m/s^2", "m/s^2", "rad/s^2"), strict=True))  # fmt: skip
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")

ROLLOUT_ATOL = np.array([1e-9, 1e-9, 1e-11, 1e-10, 1e-10, 1e-11])
"""Rollouts (100 periods): m, m, rad, m/s, m/s, rad/s. Wider than one step because the
per-step rounding differences are carried and grown by the dynamics (measured max 3e-13 m);
still 1e3 x below a 1e-9 relative coefficient change."""

OTHER_CAR = dataclasses.replace(
    F3, drag_coeff=1.1, downforce_coeff=2.7, front_downforce_split=0.45,
    tire_front=Pacejka(12.0, 1.5, 1.35, 0.2, 0.001, 0.0),
    tire_rear=Pacejka(18.0, 1.1, 1.55, -0.3, 0.0, 0.002),
    torque_map_nm=tuple(0.9 * t for t in F3.torque_map_nm), long_capacity_rear=1.4,
)  # fmt: skip
"""E, S_h, S_v non-zero on both axles: the fast layer's skip flags are all off."""

ODD_CAR = dataclasses.replace(
    F3, tire_front=Pacejka(14.0, 1.4, 1.3, 0.3, 0.0, 0.0),
    tire_rear=Pacejka(16.0, 1.0, 1.7, 0.0, 0.0, 0.0), mass_kg=640.0, lf_m=1.5, lr_m=1.3,
    torque_map_rpm=(0, 500, 1000, 1500, 2000, 2600, 3000, 3500, 4000, 4500, 5000, 5500, 6000,
                    6500, 7000, 7500),
)  # fmt: skip
"""E on the front axle only, and a non-uniform torque map (the fast layer's np.interp path)."""

CARS = {"F3": F3, "other": OTHER_CAR, "odd": ODD_CAR}


def draw(seed: int, n: int, regime: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random states, controls and grip.

    regime "mixed": standstill (1/8 exactly at rest), crawling and reversing (v_x -3..4 m/s),
    racing (4..90 m/s, past the rpm limit), sliding (|v_y| up to 12 m/s, |r| up to 3 rad/s) and
    spinning backwards; steering beyond full lock; pedals -0.3..1.3 and gears -1..8,
    fractional (clipped and rounded by both); grip 0.3..2.
    "fast": every car above the 3 m/s blend (the fast layer skips the blend terms then).
    "rest": every car at or near standstill, brakes on or off.
    """
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 6))
    x[:, :2] = rng.uniform(-300, 300, (n, 2))
    x[:, 2] = rng.uniform(-4, 4, n)
    q = n // 4
    if regime == "mixed":
        x[:, 3] = np.concatenate([rng.uniform(-3, 4, q), rng.uniform(4, 90, n - 2 * q),
                                  rng.uniform(-15, 0, q)])  # fmt: skip
        x[:, 4] = np.where(rng.uniform(size=n) < 0.3, rng.uniform(-12, 12, n), rng.normal(0, 1, n))
        x[:, 5] = np.where(rng.uniform(size=n) < 0.3, rng.uniform(-3, 3, n), rng.normal(0, 0.3, n))
        x[: n // 8, 3:] = 0.0
    elif regime == "fast":
        x[:, 3] = rng.uniform(3.5, 85, n)
        x[:, 4] = rng.normal(0, 2, n)
        x[:, 5] = rng.normal(0, 0.5, n)
    else:
        x[:, 3] = np.where(rng.uniform(size=n) < 0.5, 0.0, rng.uniform(-0.5, 1.5, n))
        x[:, 4] = rng.normal(0, 0.3, n) * (x[:, 3] != 0)
        x[:, 5] = rng.normal(0, 0.2, n) * (x[:, 3] != 0)
    steer = np.where(rng.uniform(size=n) < 0.2, rng.choice([-8.0, 8.0], n), rng.uniform(-12, 12, n))
    throttle = rng.uniform(-0.3, 1.3, n)
    brake = rng.uniform(-0.3, 1.3, n) * (rng.uniform(size=n) < 0.5)
    u = np.stack([steer, throttle, brake, rng.uniform(-1, 8, n)], axis=-1)
    u[: n // 3, 3] = np.rint(u[: n // 3, 3])
    return x, u, rng.uniform(0.3, 2.0, n)


def fast_stages(x: np.ndarray, u: np.ndarray, car, grip) -> dict[str, np.ndarray]:
    """The quantities of ode_spec.Forces as the fast layer computes them."""
    xt, c, k = _bicycle.prepare(x, u, car, grip)
    vx = xt[3]
    slip = _bicycle.slip_angles(xt, c, k)
    fz = ode.normal_loads(vx, k, vx.ndim)
    fy_raw = fz * ode.pacejka(
        slip.alpha_rad, ode.tyre_columns((k.tire_front, k.tire_rear), vx.ndim), c.peak
    )
    rpm = _bicycle.rpm_at_speed(vx, c.rpm_per_mps, k)
    lon = _bicycle.longitudinal_forces(vx, c, k)
    fx_lim = _bicycle.capacity_clip(lon.fx_n, c.long_cap * fz)
    f = ode.forces(xt, c, k)
    w = np.ones(vx.shape) if f.slip.dynamic_weight is None else f.slip.dynamic_weight
    return {
        "delta": c.delta_rad, "alpha_f": slip.alpha_rad[0], "alpha_r": slip.alpha_rad[1], "w": w,
        "F_zf": fz[0], "F_zr": fz[1], "F_yf_raw": fy_raw[0], "F_yr_raw": fy_raw[1],
        "gear": c.gear, "tau": c.tau, "rpm": rpm,
        "F_eng": _bicycle.engine_torque(rpm, k) * c.drive_gain, "F_drag": lon.drag_n,
        "F_xf_raw": lon.fx_n[0], "F_xr_raw": lon.fx_n[1],
        "F_xf_lim": fx_lim[0], "F_xr_lim": fx_lim[1],
        "F_xf": f.fx_n[0], "F_yf": f.fy_n[0], "F_xr": f.fx_n[1], "F_yr": f.fy_n[1],
    }  # fmt: skip


def mismatch(fast: np.ndarray, spec: np.ndarray, unit: str) -> np.ndarray:
    """Boolean mask of the elements out of tolerance (NaN counts as out)."""
    return ~(np.abs(fast - spec) <= ATOL[unit] + RTOL * np.abs(spec))


def report(what: str, where: str, unit: str, fast, spec, bad) -> str:
    """A failure message: the equation, the quantity, the first bad index, both values."""
    i = tuple(int(j) for j in np.argwhere(bad)[0])
    err = np.abs(fast - spec)
    return (
        f"fast != spec in {where} ({what}) for {int(bad.sum())} of {bad.size} cars; "
        f"first at batch index {i}: fast {float(fast[i])!r}, spec {float(spec[i])!r} "
        f"(|diff| {err[i]:.3g} {unit}, tol "
        f"{ATOL[unit]:.0e} + {RTOL:.0e} |spec|); max |diff| {np.nanmax(err):.3g} {unit}"
    )


def first_disagreement(x, u, car, grip) -> str | None:
    """The first equation (in evaluation order C.2 -> C.7, then C.1) whose output differs
    between the layers beyond tolerance at (x, u), as a message; None if all agree."""
    xs, us, car_, gs = ode_spec._checked(x, u, car, grip)
    spec = ode_spec.forces(xs, us, car_, gs)
    fast = fast_stages(x, u, car, grip)
    for name, where, unit in STAGES:
        a, b = np.asarray(fast[name], dtype=np.float64), np.asarray(getattr(spec, name), np.float64)
        bad = mismatch(a, b, unit)
        if bad.any():
            return report(f"ode_spec.Forces.{name}", where, unit, a, b, bad)
    a, b = ode.derivatives(x, u, car, grip), ode_spec.derivatives(x, u, car, grip)
    for j, (name, where, unit) in enumerate(XDOT):
        bad = mismatch(a[..., j], b[..., j], unit)
        if bad.any():
            return report(f"derivatives, {name}", where, unit, a[..., j], b[..., j], bad)
    return None


def step_disagreement(x, u, car, grip, fast=None, spec=None, atol=None, label="one step"):
    """None if the states after one period (or the given ones) agree; else a message naming
    the state field, the car and the first equation that differs at (x, u)."""
    fast = ode.step(x, u, car, grip) if fast is None else fast
    spec = ode_spec.step(x, u, car, grip) if spec is None else spec
    if atol is None:
        atol = np.array([ATOL[unit] for unit in STATE_UNITS])
    err = np.abs(fast - spec)
    bad = ~(err <= atol + RTOL * np.abs(spec))
    if not bad.any():
        return None
    i, j = (int(k) for k in np.argwhere(bad)[0])
    cause = first_disagreement(x, u, car, grip) or (
        "every equation agrees at the start state of this period: the difference is rounding "
        "grown by the dynamics (RK4 stage sums, stop guard)")  # fmt: skip
    return (f"{label}: state field {STATE_FIELDS[j]} of car {i}: fast {float(fast[i, j])!r}, "
            f"spec {float(spec[i, j])!r} (|diff| {err[i, j]:.3g} {STATE_UNITS[j]} > tol "
            f"{atol[j]:.0e}); max per field {err.max(axis=0)}. Where: {cause}")  # fmt: skip


@pytest.mark.parametrize("regime", ["mixed", "fast", "rest"])
@pytest.mark.parametrize("car", sorted(CARS))
def test_every_equation_and_xdot_equal_spec(car, regime):
    x, u, g = draw(1, 600, regime)
    msg = first_disagreement(x, u, CARS[car], g)
    assert msg is None, msg


@pytest.mark.parametrize("regime", ["mixed", "fast", "rest"])
@pytest.mark.parametrize("car", sorted(CARS))
def test_one_step_equals_spec(car, regime):
    x, u, g = draw(2, 600, regime)
    msg = step_disagreement(x, u, CARS[car], g)
    assert msg is None, msg


@pytest.mark.parametrize("car", ["F3", "other"])
def test_100_period_rollout_equals_spec(car):
    """Closed-loop gearbox (C.5 rpm rule), steering and pedals redrawn every period, some
    cars at rest, some sliding; both layers from the same start, compared every period."""
    p = CARS[car]
    x, u, g = draw(3, 128, "mixed")
    rng = np.random.default_rng(4)
    gear = np.clip(np.rint(u[:, 3]), 1, 6).astype(np.int64)
    xf = xs = x
    for t in range(100):
        gear = gearbox.shift(gear, ode.engine_rpm(xs[:, 3], gear, p), u[:, 1])
        u = np.stack([u[:, 0] + rng.normal(0, 0.5, len(g)), u[:, 1], u[:, 2], gear], -1)
        x0 = xs
        xf, xs = ode.step(xf, u, p, g), ode_spec.step(xs, u, p, g)
        msg = step_disagreement(x0, u, p, g, xf, xs, ROLLOUT_ATOL, f"period {t + 1}")
        assert msg is None, msg


def test_one_car_and_nested_batches_equal_spec():
    x, u, g = draw(5, 24, "mixed")
    for i in (0, 5, 17):  # at rest, crawling/reversing, racing
        spec, fast = (m.step(x[i], u[i], None, float(g[i])) for m in (ode_spec, ode))
        np.testing.assert_allclose(spec, fast, rtol=RTOL, atol=1e-11)
        assert ode_spec.derivatives(x[i], u[i]).shape == (6,)
    nested = ode_spec.step(x.reshape(2, 3, 4, 6), u.reshape(2, 3, 4, 4), None, 1.1)
    np.testing.assert_allclose(
        nested.reshape(24, 6), ode.step(x, u, None, 1.1), rtol=RTOL, atol=1e-11
    )


def test_engine_rpm_equals_spec():
    vx = np.linspace(-5.0, 90.0, 200)
    gear = np.resize([-1, 0, 1, 2.5, 3.5, 4, 5, 6, 7, 9], 200)
    for car in CARS.values():
        spec, fast = (m.engine_rpm(vx, gear, car) for m in (ode_spec, ode))
        np.testing.assert_allclose(spec, fast, rtol=RTOL, atol=ATOL["rpm"])


@pytest.mark.parametrize("regime", ["mixed", "rest"])
def test_telemetry_equals_spec(regime):
    x, u, g = draw(6, 200, regime)
    fast = ode.OdeDynamics(OTHER_CAR).telemetry(x, u, g)
    spec = ode_spec.SpecOdeDynamics(OTHER_CAR).telemetry(x, u, g)
    for field in dataclasses.fields(fast):
        a, b = getattr(fast, field.name), getattr(spec, field.name)
        assert a.shape == b.shape, field.name
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=field.name)


def test_spec_dynamics_is_the_same_model():
    fast, spec = ode.OdeDynamics(OTHER_CAR), ode_spec.SpecOdeDynamics(OTHER_CAR)
    assert spec.params_digest() == fast.params_digest() and spec.state_dim == 6
    args = (np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.array([0.1, 0.2]), np.array([40.0, 0.0]))
    np.testing.assert_array_equal(spec.initial_state(*args), fast.initial_state(*args))
    x, u, g = draw(7, 50, "mixed")
    np.testing.assert_allclose(spec.step(x, u, g), fast.step(x, u, g), rtol=RTOL, atol=1e-11)


def test_spec_rejects_what_the_fast_layer_rejects():
    x, u = np.zeros((3, 6)), np.zeros((3, 4))
    bad_x, bad_u = x.copy(), u.copy()
    bad_x[2, 4], bad_u[1, 1] = np.nan, np.inf
    fast_x = x.copy()
    fast_x[1, 3] = 400.0
    cases = [(bad_x, u, 1.0), (x, bad_u, 1.0), (fast_x, u, 1.0), (x, u, 0.0),
             (x, np.zeros((2, 4)), 1.0), (x, np.zeros((3, 3)), 1.0)]  # fmt: skip
    for args in cases:
        with pytest.raises(ValueError) as fast_err:
            ode.step(*args[:2], None, args[2])
        with pytest.raises(ValueError) as spec_err:
            ode_spec.step(*args[:2], None, args[2])
        assert str(spec_err.value) == str(fast_err.value)


@pytest.mark.parametrize(
    "change, where",
    [
        ({"downforce_coeff": F3.downforce_coeff * (1 + 1e-9)}, "C.3 normal load F_zf"),
        (
            {"tire_rear": dataclasses.replace(F3.tire_rear, E=-0.5 * (1 + 1e-9))},
            "C.4 lateral force F_yr",
        ),
        ({"final_drive": F3.final_drive * (1 + 1e-9)}, "C.5 overall ratio"),
        ({"brake_rear_n": F3.brake_rear_n * (1 + 1e-9)}, "C.6 drive/brake demand F_xr"),
        ({"yaw_inertia_kgm2": F3.yaw_inertia_kgm2 * (1 + 1e-9)}, "C.1 equations of motion"),
    ],
    ids=["C.3", "C.4", "C.5", "C.6", "C.1"],
)
def test_a_perturbed_coefficient_is_caught_and_named(change, where, monkeypatch):
    """The comparison can fail: a spec whose car differs by 1e-9 relative in one coefficient
    is caught, and the message names the equation where the layers part."""
    perturbed = dataclasses.replace(F3, **change)
    real_forces, real_xdot = ode_spec.forces, ode_spec.xdot
    monkeypatch.setattr(ode_spec, "forces", lambda x, u, car, g: real_forces(x, u, perturbed, g))
    monkeypatch.setattr(ode_spec, "xdot", lambda x, u, car, g: real_xdot(x, u, perturbed, g))
    x, u, g = draw(8, 400, "mixed")
    u[:, 1:3] = np.clip(u[:, 1:3], 0.2, 1.0)  # every pedal in use
    msg = step_disagreement(x, u, F3, g)
    assert msg is not None and f"Where: fast != spec in {where}" in msg, msg


def test_the_env_runs_on_the_spec_as_on_the_fast_layer():
    """RacingCore on SpecOdeDynamics drives like the default ("ode", fast): same rewards and
    terminations, car states within ROLLOUT_ATOL, observations within 1e-6 (the track rays
    are float32: a state differing by rounding may move a ray by one float32 ulp, ~1e-7
    relative; measured max 9e-15)."""
    from pia.env.racing import make_core

    cores = [make_core(4, "oval", d, None, None, start="random")
             for d in ("ode", ode_spec.SpecOdeDynamics())]  # fmt: skip
    assert isinstance(cores[0].dynamics, ode.OdeDynamics)
    for core in cores:
        core.seed([0, 1, 2, 3])
        core.reset()
    rng = np.random.default_rng(0)
    for t in range(50):
        a = rng.uniform(-1, 1, (4, 3))
        (obs_f, rew_f, term_f, trunc_f), (obs_s, rew_s, term_s, trunc_s) = (
            c.step(a) for c in cores
        )
        np.testing.assert_allclose(obs_s, obs_f, rtol=0, atol=1e-6, err_msg=f"obs, step {t}")
        np.testing.assert_allclose(rew_s, rew_f, rtol=1e-12, atol=1e-9, err_msg=f"reward, step {t}")
        np.testing.assert_array_equal(term_s, term_f)
        np.testing.assert_array_equal(trunc_s, trunc_f)
        fast, spec = cores[0].state.dyn, cores[1].state.dyn
        err = np.abs(spec - fast)
        assert (err <= ROLLOUT_ATOL + RTOL * np.abs(spec)).all(), f"car state, step {t}: {err}"
        done = np.flatnonzero(term_f | trunc_f)
        for core in cores if done.size else ():
            core.reset(done)
