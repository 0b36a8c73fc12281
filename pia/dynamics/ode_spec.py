"""Appendix C, the full vehicle ODE, as a specification: C.1 -> C.7 in the paper's order.

This module is the reference for the ODE. Read it beside Appendix C: one function per
equation block, in the paper's order and notation, each quantity with its unit. It is plain
NumPy: every array is float64 of one batch shape `...` (one car: 0-d), no in-place updates,
no shortcuts. The fast layer (`pia/dynamics/ode.py` on `_bicycle.py` and `_car.py`, which
the environment runs) computes the same numbers 1.3-1.6x faster (bench/bench_ode_spec.py);
tests/test_ode_spec.py holds it equal to this module, equation by equation, at a stated
tolerance (they differ by rounding only), and where the two disagree beyond it, this module
is right.

State x = [X, Y, psi, v_x, v_y, r] (m, m, rad, m/s, m/s, rad/s): CoG position, yaw,
body-frame velocities (v_y positive to the left), yaw rate (positive counter-clockwise).
Control u = [delta_cmd, D, B, G]: steering-wheel angle (rad), throttle and brake in [0, 1],
gear 1..6. `car` is a pia.params.CarParams (Tables 3-5; F3 by default) and `grip` the surface
grip multiplier (decision 10). "Decision n" refers to the numbered list in reference/ode.md:
where the appendix is ambiguous, or unstable as written, that list says what is done here
and why (slip signs, E inside the sine, low-speed regularisation, clipping, ...).

Evaluation order of f(x, u) (`forces`, then `xdot`): controls (decision 8), C.2 slip
angles, C.3 loads, C.4 lateral forces, C.5 drive force, C.6 longitudinal forces and limits,
C.7 friction ellipse, then C.1 with the low-speed blend (decision 7). `step` integrates one
25 Hz control period with two classical RK4 substeps of 20 ms, u held.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pia.dynamics._car import LOW_SPEED, SUBSTEP_DT_S, SUBSTEPS, check_controls, check_state
from pia.dynamics.protocol import Telemetry
from pia.params import F3, CarParams, Pacejka

Array = np.ndarray
"""A float64 array of the batch shape `...` unless a docstring says otherwise."""

# --- C.1 rigid-body kinematics and dynamics (body frame) ------------------------------------


def kinematics(psi: Array, v_x: Array, v_y: Array, r: Array) -> tuple[Array, Array, Array]:
    """C.1 kinematics: Xdot = v_x cos psi - v_y sin psi, Ydot = v_x sin psi + v_y cos psi,
    psidot = r. Returns (Xdot m/s, Ydot m/s, psidot rad/s)."""
    return v_x * np.cos(psi) - v_y * np.sin(psi), v_x * np.sin(psi) + v_y * np.cos(psi), r


def equations_of_motion(
    v_x: Array,
    v_y: Array,
    r: Array,
    delta: Array,
    F_drag: Array,
    F_xf: Array,
    F_yf: Array,
    F_xr: Array,
    F_yr: Array,
    car: CarParams,
) -> tuple[Array, Array, Array]:
    """C.1 equations of motion. Forces in N (front forces in the tyre frame, rotated by the
    tyre angle delta, rad); returns (v_x dot m/s^2, v_y dot m/s^2, r dot rad/s^2):

        v_x dot = (F_drag + F_xr - F_yf sin delta + F_xf cos delta + m v_y r) / m
        v_y dot = (F_yr + F_xf sin delta + F_yf cos delta - m v_x r) / m
        r dot   = (-F_yr l_r + (F_xf sin delta + F_yf cos delta) l_f) / I_z
    """
    m, I_z, l_f, l_r = car.mass_kg, car.yaw_inertia_kgm2, car.lf_m, car.lr_m
    s, c = np.sin(delta), np.cos(delta)
    v_x_dot = (F_drag + F_xr - F_yf * s + F_xf * c + m * v_y * r) / m
    v_y_dot = (F_yr + F_xf * s + F_yf * c - m * v_x * r) / m
    r_dot = (-F_yr * l_r + (F_xf * s + F_yf * c) * l_f) / I_z
    return v_x_dot, v_y_dot, r_dot


def total_accelerations(
    v_x: Array, v_y: Array, r: Array, v_x_dot: Array, v_y_dot: Array
) -> tuple[Array, Array]:
    """C.1 total accelerations: a_x = v_x dot - r v_y, a_y = v_x r + v_y dot, m/s^2."""
    return v_x_dot - r * v_y, v_x * r + v_y_dot


# --- C.2 slip angles ------------------------------------------------------------------------


def tyre_angle(delta_cmd: Array, car: CarParams) -> Array:
    """C.2: steering at the tyre, delta = delta_cmd / steer_ratio, rad. delta_cmd is not
    clipped (decision 8: Table 3 gives no steering lock; the environment applies one)."""
    return delta_cmd / car.steer_ratio


def slip_angles(
    v_x: Array, v_y: Array, r: Array, delta: Array, car: CarParams
) -> tuple[Array, Array]:
    """C.2 slip angles (alpha_f, alpha_r), rad, with restoring signs (decision 1):

        alpha_f = delta - atan2(v_y + r l_f, v_x),   alpha_r = -atan2(v_y - r l_r, v_x),

    so that F_y = +F_z MF(alpha) opposes the slip (the appendix's signs push the car further
    into it). Low-speed regularisation (decision 7): v_x in the denominators is
    max(|v_x|, slip_floor_mps = 4 m/s), and for v_x < 0 (reachable only in a spin) the
    steering term changes sign, as for a wheel rolling backwards.
    """
    v_floor = np.maximum(np.abs(v_x), LOW_SPEED.slip_floor_mps)
    delta_rolling = np.where(v_x >= 0.0, delta, -delta)
    alpha_f = delta_rolling - np.arctan2(v_y + r * car.lf_m, v_floor)
    alpha_r = -np.arctan2(v_y - r * car.lr_m, v_floor)
    return alpha_f, alpha_r


# --- C.3 normal loads: static + aerodynamics ------------------------------------------------


def normal_loads(v_x: Array, car: CarParams) -> tuple[Array, Array]:
    """C.3 axle loads (F_zf, F_zr), N: static loads F_zf0 = m g l_r / w_b, F_zr0 = m g l_f / w_b
    plus downforce 1/2 rho v_x^2 C_L S split eta / (1 - eta), floored at zero. No load
    transfer (decision 9: C.3 is static + aero only; the CoG height h is unused)."""
    m, g, w_b = car.mass_kg, car.gravity_mps2, car.wheelbase_m
    F_zf0 = m * g * car.lr_m / w_b
    F_zr0 = m * g * car.lf_m / w_b
    eta = car.front_downforce_split
    downforce = 0.5 * car.air_density_kgpm3 * v_x**2 * car.downforce_coeff * car.ref_area_m2
    return np.maximum(0.0, F_zf0 + downforce * eta), np.maximum(0.0, F_zr0 + downforce * (1 - eta))


# --- C.4 lateral tyre forces (Pacejka-style) ------------------------------------------------


def magic_formula(alpha: Array, tire: Pacejka, grip: Array) -> Array:
    """C.4 per unit load, F_y^raw / F_z = S_v + D grip sin(C atan(phi - E (phi - atan phi))),
    phi = B (alpha + S_h); alpha in rad, result dimensionless (N per N of load).

    E sits inside the sine (decision 2, the standard Magic Formula): with the rear E = -0.5
    the appendix's E outside the sine grows without bound in phi. Grip multiplies D
    (decision 10).
    """
    B, C, D, E, S_h, S_v = tire.B, tire.C, tire.D, tire.E, tire.Sh, tire.Sv
    phi = B * (alpha + S_h)
    return S_v + D * grip * np.sin(C * np.arctan(phi - E * (phi - np.arctan(phi))))


def lateral_forces(
    alpha_f: Array, alpha_r: Array, F_zf: Array, F_zr: Array, grip: Array, car: CarParams
) -> tuple[Array, Array]:
    """C.4 per axle: (F_yf^raw, F_yr^raw) = F_z MF(alpha), N, before the C.7 ellipse."""
    return (
        F_zf * magic_formula(alpha_f, car.tire_front, grip),
        F_zr * magic_formula(alpha_r, car.tire_rear, grip),
    )


# --- C.5 drivetrain and engine torque -------------------------------------------------------


def engaged_gear(G: Array, car: CarParams) -> Array:
    """C.5: g = round(G), clipped to 1..6 (decision 4; an out-of-range gear is clipped,
    decision 8). int64."""
    return np.clip(np.rint(G), 1, len(car.gear_ratios)).astype(np.int64)


def overall_ratio(g: Array, car: CarParams) -> Array:
    """C.5: tau = gear_ratio[g] final_ratio; gear g in 1..6 uses the g-th of Table 3's six
    ratios (decision 4: the table's "(0-6)" lists six values). Dimensionless."""
    return np.asarray(car.gear_ratios)[g - 1] * car.final_drive


def rpm_from_speed(v_x: Array, tau: Array, car: CarParams) -> Array:
    """C.5: rpm = clip(v_x tau / R_w 60 / 2pi, RPM_min, RPM_max); v_x in m/s."""
    rpm = v_x * tau / car.wheel_radius_m * 60.0 / (2.0 * np.pi)
    return np.clip(rpm, car.rpm_min, car.rpm_max)


def engine_torque(rpm: Array, car: CarParams) -> Array:
    """C.5: full-throttle engine torque T(rpm), N m, linear between the Table 5 breakpoints
    (decision 5; rpm is already clipped to [RPM_min, RPM_max], so above the limiter the
    engine keeps giving T(RPM_max): no fuel cut, as the paper writes)."""
    return np.interp(rpm, car.torque_map_rpm, car.torque_map_nm)


def drive_force(rpm: Array, D: Array, tau: Array, car: CarParams) -> Array:
    """C.5: T_eng = T(rpm) D, F_eng = T_eng tau / R_w, N (at the rear axle)."""
    T_eng = engine_torque(rpm, car) * D
    return T_eng * tau / car.wheel_radius_m


# --- C.6 longitudinal forces and drag -------------------------------------------------------


def drag_force(v_x: Array, car: CarParams) -> Array:
    """C.6: F_drag = -1/2 rho C_D S v_x |v_x|, N. Equal to the appendix's -1/2 rho v_x^2 C_D S
    1[v_x > 0] going forwards; it opposes motion going backwards (decision 7; paper: 0)."""
    return -0.5 * car.air_density_kgpm3 * car.drag_coeff * car.ref_area_m2 * v_x * np.abs(v_x)


def brake_ramp(v_x: Array) -> Array:
    """C.6's 1[v_x > 0], regularised (decision 7): ramp(v_x) = clip(v_x / stop_mps, -1, 1),
    stop_mps = 0.5 m/s. Equal above 0.5 m/s; it makes v_x = 0 a resting point, so braking
    to a stop never overshoots into reverse within an RK4 substep. Dimensionless."""
    return np.clip(v_x / LOW_SPEED.stop_mps, -1.0, 1.0)


def longitudinal_forces(v_x: Array, B: Array, F_eng: Array, car: CarParams) -> tuple[Array, Array]:
    """C.6 demands (F_xf, F_xr), N: F_xf = -C_Bf B ramp(v_x), F_xr = F_eng - C_Br B ramp(v_x)."""
    ramp = brake_ramp(v_x)
    return -car.brake_front_n * B * ramp, F_eng - car.brake_rear_n * B * ramp


def longitudinal_limits(
    F_xf: Array, F_xr: Array, F_zf: Array, F_zr: Array, grip: Array, car: CarParams
) -> tuple[Array, Array]:
    """C.6 pure-longitudinal capacity limits, |F_x| <= D^x grip F_z per axle, N.

    The front is clipped symmetrically (decision 6): equal to the appendix's [-D_fx F_zf, 0]
    whenever v_x >= 0 (the front only brakes); it also bounds a brake that opposes a
    backward slide in a spin. Grip multiplies D^x (decision 10).
    """
    cap_f = car.long_capacity_front * grip * F_zf
    cap_r = car.long_capacity_rear * grip * F_zr
    return np.clip(F_xf, -cap_f, cap_f), np.clip(F_xr, -cap_r, cap_r)


# --- C.7 combined-slip saturation (friction ellipse) ----------------------------------------


def friction_ellipse(F_x: Array, F_y: Array, F_x_cap: Array, F_y_cap: Array) -> tuple[Array, Array]:
    """C.7 for one axle: k_x = F_x / (D_x F_z + eps), k_y = F_y / (D_y F_z + eps); if
    sqrt(k_x^2 + k_y^2) > 1, scale both by G = 1 / sqrt(k_x^2 + k_y^2). Forces and
    capacities D F_z in N; eps = 1 N (decision 3: D_y is the axle's Pacejka D times grip,
    D_x its D^x times grip; eps only guards a zero load)."""
    eps = LOW_SPEED.eps_n
    k_x = F_x / (F_x_cap + eps)
    k_y = F_y / (F_y_cap + eps)
    norm = np.sqrt(k_x**2 + k_y**2)
    G = 1.0 / np.maximum(norm, 1.0)  # 1 / norm where norm > 1, else 1
    return G * F_x, G * F_y


# --- low-speed regularisation of C.1 (decision 7) -------------------------------------------


def dynamic_weight(v_x: Array, v_y: Array) -> Array:
    """Weight w of the dynamic (tyre-force) model in C.1, dimensionless: a smoothstep in the
    planar speed, 0 below kin_lo_mps = 1 m/s (kinematic), 1 above kin_hi_mps = 3 m/s.
    Without it the floored slip alpha_f = delta would push a steered car at rest sideways."""
    lo, hi = LOW_SPEED.kin_lo_mps, LOW_SPEED.kin_hi_mps
    s = np.clip((np.sqrt(v_x**2 + v_y**2) - lo) / (hi - lo), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def kinematic_relaxation(
    v_x: Array, v_y: Array, r: Array, delta: Array, w: Array, car: CarParams
) -> tuple[Array, Array]:
    """Terms added to (v_y dot, r dot) below 3 m/s (decision 7), m/s^2 and rad/s^2: v_y and r
    relax with time constant kin_tau_s = 0.1 s and weight 1 - w to the kinematic bicycle,
    r_kin = v_x tan(delta) / w_b, v_y,kin = r_kin l_r (the rear axle does not slip)."""
    r_kin = v_x * np.tan(delta) / car.wheelbase_m
    rate = (1.0 - w) / LOW_SPEED.kin_tau_s
    return rate * (r_kin * car.lr_m - v_y), rate * (r_kin - r)


def stop_guard(x0: Array, x1: Array) -> Array:
    """After a control period from x0 to x1 (..., 6): a car crawling forwards at the start
    (planar speed < kin_lo_mps = 1 m/s, v_x >= 0) ends with v_x >= 0 (decision 7). Below
    1 m/s only brakes, drag and the decaying kinematic terms act; their RK4 tails would
    otherwise creep backwards by ~1e-11 m/s. No drive force points backwards (D >= 0), so
    this never removes real motion. Returns a new array."""
    v_x0, v_y0 = x0[..., 3], x0[..., 4]
    crawling = (v_x0 >= 0.0) & (v_x0**2 + v_y0**2 < LOW_SPEED.kin_lo_mps**2)
    v_x1 = np.where(crawling & (x1[..., 3] < 0.0), 0.0, x1[..., 3])
    return np.concatenate([x1[..., :3], v_x1[..., None], x1[..., 4:]], axis=-1)


# --- f(x, u): C.2 -> C.7, then C.1 ----------------------------------------------------------


class Forces(NamedTuple):
    """Every intermediate quantity of f(x, u) at one state and control, batch-shaped, SI units.
    The tests compare the fast layer with these, equation by equation."""

    delta: Array  # C.2 tyre angle, rad
    alpha_f: Array  # C.2 slip angles, rad
    alpha_r: Array
    F_zf: Array  # C.3 normal loads, N
    F_zr: Array
    F_yf_raw: Array  # C.4 lateral forces before C.7, N
    F_yr_raw: Array
    gear: Array  # C.5 engaged gear g = round(G) clipped to 1..6, int64
    tau: Array  # C.5 overall ratio, -
    rpm: Array  # C.5 engine speed, rpm
    F_eng: Array  # C.5 drive force, N
    F_drag: Array  # C.6 drag, N
    F_xf_raw: Array  # C.6 demands before the limits, N
    F_xr_raw: Array
    F_xf_lim: Array  # C.6 after the capacity limits, N
    F_xr_lim: Array
    F_xf: Array  # C.7 after the friction ellipse: the forces C.1 uses, N
    F_yf: Array
    F_xr: Array
    F_yr: Array
    w: Array  # decision 7 dynamic weight (1 above 3 m/s), -


def applied_controls(u: Array) -> tuple[Array, Array, Array, Array]:
    """u (..., 4) -> (delta_cmd rad, D, B, G): throttle and brake clipped to [0, 1]
    (decision 8; the gear is rounded and clipped where C.5 uses it, `engaged_gear`)."""
    return u[..., 0], np.clip(u[..., 1], 0.0, 1.0), np.clip(u[..., 2], 0.0, 1.0), u[..., 3]


def forces(x: Array, u: Array, car: CarParams, grip: Array) -> Forces:
    """C.2-C.7 at state x (..., 6) under control u (..., 4), both checked and of one batch
    shape; grip broadcastable to it."""
    v_x, v_y, r = x[..., 3], x[..., 4], x[..., 5]
    delta_cmd, D, B, G = applied_controls(u)
    delta = tyre_angle(delta_cmd, car)
    alpha_f, alpha_r = slip_angles(v_x, v_y, r, delta, car)  # C.2
    F_zf, F_zr = normal_loads(v_x, car)  # C.3
    F_yf_raw, F_yr_raw = lateral_forces(alpha_f, alpha_r, F_zf, F_zr, grip, car)  # C.4
    gear = engaged_gear(G, car)  # C.5
    tau = overall_ratio(gear, car)
    rpm = rpm_from_speed(v_x, tau, car)
    F_eng = drive_force(rpm, D, tau, car)
    F_drag = drag_force(v_x, car)  # C.6
    F_xf_raw, F_xr_raw = longitudinal_forces(v_x, B, F_eng, car)
    F_xf_lim, F_xr_lim = longitudinal_limits(F_xf_raw, F_xr_raw, F_zf, F_zr, grip, car)
    D_f, D_r = car.tire_front.D * grip, car.tire_rear.D * grip  # C.7, decision 3
    F_xf, F_yf = friction_ellipse(
        F_xf_lim, F_yf_raw, car.long_capacity_front * grip * F_zf, D_f * F_zf
    )
    F_xr, F_yr = friction_ellipse(
        F_xr_lim, F_yr_raw, car.long_capacity_rear * grip * F_zr, D_r * F_zr
    )
    w = dynamic_weight(v_x, v_y)
    return Forces(delta, alpha_f, alpha_r, F_zf, F_zr, F_yf_raw, F_yr_raw, gear, tau, rpm,
                  F_eng, F_drag, F_xf_raw, F_xr_raw, F_xf_lim, F_xr_lim, F_xf, F_yf, F_xr,
                  F_yr, w)  # fmt: skip


def xdot(x: Array, u: Array, car: CarParams, grip: Array) -> Array:
    """f(x, u), (..., 6): C.2-C.7 (`forces`), then C.1 with the lateral forces faded in by
    the dynamic weight w and the kinematic relaxation added below 3 m/s (decision 7)."""
    psi, v_x, v_y, r = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    f = forces(x, u, car, grip)
    X_dot, Y_dot, psi_dot = kinematics(psi, v_x, v_y, r)
    v_x_dot, v_y_dot, r_dot = equations_of_motion(
        v_x, v_y, r, f.delta, f.F_drag, f.F_xf, f.w * f.F_yf, f.F_xr, f.w * f.F_yr, car
    )
    v_y_relax, r_relax = kinematic_relaxation(v_x, v_y, r, f.delta, f.w, car)
    return np.stack([X_dot, Y_dot, psi_dot, v_x_dot, v_y_dot + v_y_relax, r_dot + r_relax], axis=-1)


def rk4_period(x: Array, u: Array, car: CarParams, grip: Array) -> Array:
    """One 25 Hz control period: SUBSTEPS = 2 classical RK4 steps of h = 20 ms (50 Hz
    integration, Appendix C), u held, then the stop guard (decision 7)."""
    h = SUBSTEP_DT_S
    x0 = x
    for _ in range(SUBSTEPS):
        k1 = xdot(x, u, car, grip)
        k2 = xdot(x + h / 2 * k1, u, car, grip)
        k3 = xdot(x + h / 2 * k2, u, car, grip)
        k4 = xdot(x + h * k3, u, car, grip)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return stop_guard(x0, x)


# --- public API (same signatures, checks and errors as the fast layer, pia.dynamics.ode) ----


def _checked(x, u, params: CarParams | None, grip) -> tuple[Array, Array, CarParams, Array]:
    """Inputs as float64 arrays of one batch shape; ValueError naming a bad field
    (decision 8: NaN/inf raise, states outside the validity range raise, grip in (0, 2])."""
    x = check_state(x)
    u, grip = check_controls(u, grip, x.shape[:-1])
    return np.broadcast_to(x, grip.shape + (6,)), u, F3 if params is None else params, grip


def derivatives(
    x: Array, u: Array, params: CarParams | None = None, grip: float | Array = 1.0
) -> Array:
    """xdot = f(x, u) of Appendix C.

    Args:
        x: (..., 6) state [X_m, Y_m, psi_rad, vx_mps, vy_mps, r_radps].
        u: (..., 4) control [delta_cmd_rad (steering wheel), throttle, brake, gear].
        params: the car; None means pia.params.F3.
        grip: surface grip multiplier, scalar or broadcastable to the batch shape.
    Returns:
        (..., 6) time derivative, SI units per second.
    Raises:
        ValueError: malformed shapes, NaN/inf in a named state or control field, bad grip.
    """
    return xdot(*_checked(x, u, params, grip))


def step(x: Array, u: Array, params: CarParams | None = None, grip: float | Array = 1.0) -> Array:
    """x after one 25 Hz control period (`rk4_period`); shapes and errors as `derivatives`."""
    return rk4_period(*_checked(x, u, params, grip))


def engine_rpm(vx_mps: Array, gear: Array, params: CarParams | None = None) -> Array:
    """C.5 engine speed, rpm, of cars at forward speed vx_mps in gear 1..6 (rounded, clipped)."""
    car = F3 if params is None else params
    vx_mps = np.asarray(vx_mps, dtype=np.float64)
    tau = overall_ratio(engaged_gear(np.asarray(gear, dtype=np.float64), car), car)
    return rpm_from_speed(vx_mps, tau, car)


class SpecOdeDynamics:
    """The spec behind the Dynamics protocol (pia.dynamics.protocol), for running the
    environment on the reference: `RacingEnv(dynamics=SpecOdeDynamics())`. Same name "ode"
    and parameter digest as the fast `pia.dynamics.ode.OdeDynamics` (same model), which
    the registry name "ode" builds by default."""

    state_dim = 6
    name = "ode"

    def __init__(self, params: CarParams | None = None) -> None:
        self.params = F3 if params is None else params

    def initial_state(self, x_m: Array, y_m: Array, yaw_rad: Array, speed_mps: Array) -> Array:
        """(N, 6) states at the given poses with v_x = speed, v_y = r = 0."""
        cols = [np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (x_m, y_m, yaw_rad)]
        speed = np.atleast_1d(np.asarray(speed_mps, dtype=np.float64))
        cols = np.broadcast_arrays(*cols, speed, np.zeros(1), np.zeros(1))
        return check_state(np.stack(cols, axis=-1))

    def step(self, state: Array, control: Array, grip: Array) -> Array:
        return step(state, control, self.params, grip)

    def telemetry(self, state: Array, control: Array, grip: Array) -> Telemetry:
        """Telemetry at `state` under `control` (decision 11): a_x, a_y from C.1's total
        accelerations in g; rpm from C.5; the applied gear; the regularised C.2 slip angles,
        deg (bicycle model: fl = fr = front, rl = rr = rear); force_feedback = w F_yf /
        (D_f grip F_zf + eps) clipped to [-1, 1], positive when the front tyres push the
        nose left; the steering-wheel angle applied, deg."""
        x, u, car, grip = _checked(state, control, self.params, grip)
        f = forces(x, u, car, grip)
        xd = xdot(x, u, car, grip)
        v_x, v_y, r = x[..., 3], x[..., 4], x[..., 5]
        a_x, a_y = total_accelerations(v_x, v_y, r, xd[..., 3], xd[..., 4])
        g = car.gravity_mps2
        alpha_f, alpha_r = np.rad2deg(f.alpha_f), np.rad2deg(f.alpha_r)
        ffb = f.w * f.F_yf / (car.tire_front.D * grip * f.F_zf + LOW_SPEED.eps_n)
        return Telemetry(
            x_m=x[..., 0],
            y_m=x[..., 1],
            yaw_rad=x[..., 2],
            vx_mps=v_x,
            vy_mps=v_y,
            yaw_rate_radps=r,
            ax_g=a_x / g,
            ay_g=a_y / g,
            rpm=f.rpm,
            gear=f.gear,
            slip_angle_deg=np.stack([alpha_f, alpha_f, alpha_r, alpha_r], axis=-1),
            force_feedback=np.clip(ffb, -1.0, 1.0),
            steer_wheel_deg=np.rad2deg(u[..., 0]),
        )

    def params_digest(self) -> str:
        return f"{self.name}:{self.params.digest()}"
