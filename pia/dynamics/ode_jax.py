"""The Appendix C ODE (the NumPy spec, pia/dynamics/ode_spec.py) transcribed to JAX,
differentiable in its parameters.

Same equations, same order, same low-speed regularisation and clipping as the NumPy spec
(reference/ode.md, decisions 1-11): C.2 restoring slip signs with the 4 m/s floor and the
1-3 m/s kinematic blend, C.3 static + aero loads, C.4 Magic Formula with E inside the sine,
C.5 drivetrain, C.6 drag / ramped brakes / capacity clip, C.7 friction ellipse, C.1 rigid
body, RK4 with two 20 ms substeps per 25 Hz period and the stop guard. Tested equal to the
NumPy spec in float64 (tests/test_ode_jax.py). The sines and arctans of the derivative are
pia.dynamics.fast_trig's (within 4 ulp of libm's, and vectorised: XLA's own run element by
element on a CPU and were most of a large batch's time).

Parameters are a pytree (`OdeParams`) rather than the frozen, hashable CarParams, so the
system identification (pia/sysid/fit.py) can take gradients with respect to them.
Everything is float64: call the public functions as they are (each enters a scoped
`pia.jax_x64.x64()`; no global flag changes), or `_step`/`_rollout` inside such a scope.
State x (..., 6) = [X_m, Y_m, psi_rad, vx_mps, vy_mps, r_radps]; control u (..., 4) =
[delta_cmd_rad, throttle, brake, gear]; batch axes broadcast.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pia.dynamics import fast_trig
from pia.dynamics._car import LOW_SPEED, RPM_PER_RADPS, SUBSTEP_DT_S, SUBSTEPS
from pia.jax_x64 import x64
from pia.params import CarParams


class OdeParams(NamedTuple):
    """The CarParams quantities the ODE uses, as float64 arrays (a JAX pytree).

    Scalars are 0-d; `tire_*` are [B, C, D, E, S_h, S_v] (Table 4); maps are (16,), gear
    ratios (6,). Units as CarParams.
    """

    mass_kg: np.ndarray
    iz_kgm2: np.ndarray
    lf_m: np.ndarray
    lr_m: np.ndarray
    gravity_mps2: np.ndarray
    half_rho_s: np.ndarray  # 1/2 rho S, kg/m
    drag_coeff: np.ndarray  # C_D
    downforce_coeff: np.ndarray  # C_L
    front_downforce_split: np.ndarray  # eta
    brake_front_n: np.ndarray  # C_Bf
    brake_rear_n: np.ndarray  # C_Br
    steer_ratio: np.ndarray
    tire_front: np.ndarray  # (6,)
    tire_rear: np.ndarray  # (6,)
    long_capacity_front: np.ndarray  # D_f^x
    long_capacity_rear: np.ndarray  # D_r^x
    gear_ratios: np.ndarray  # (6,)
    final_drive: np.ndarray
    wheel_radius_m: np.ndarray
    rpm_min: np.ndarray
    rpm_max: np.ndarray
    torque_rpm: np.ndarray  # (16,) Table 5 breakpoints
    torque_nm: np.ndarray  # (16,) Table 5 torques


def from_car(p: CarParams) -> OdeParams:
    """OdeParams (NumPy float64 leaves) of a CarParams."""

    def f(v) -> np.ndarray:
        return np.asarray(v, dtype=np.float64)

    def tyre(t) -> np.ndarray:
        return f([t.B, t.C, t.D, t.E, t.Sh, t.Sv])

    return OdeParams(
        mass_kg=f(p.mass_kg), iz_kgm2=f(p.yaw_inertia_kgm2), lf_m=f(p.lf_m), lr_m=f(p.lr_m),
        gravity_mps2=f(p.gravity_mps2), half_rho_s=f(0.5 * p.air_density_kgpm3 * p.ref_area_m2),
        drag_coeff=f(p.drag_coeff), downforce_coeff=f(p.downforce_coeff),
        front_downforce_split=f(p.front_downforce_split), brake_front_n=f(p.brake_front_n),
        brake_rear_n=f(p.brake_rear_n), steer_ratio=f(p.steer_ratio),
        tire_front=tyre(p.tire_front), tire_rear=tyre(p.tire_rear),
        long_capacity_front=f(p.long_capacity_front), long_capacity_rear=f(p.long_capacity_rear),
        gear_ratios=f(p.gear_ratios), final_drive=f(p.final_drive),
        wheel_radius_m=f(p.wheel_radius_m), rpm_min=f(p.rpm_min), rpm_max=f(p.rpm_max),
        torque_rpm=f(p.torque_map_rpm), torque_nm=f(p.torque_map_nm),
    )  # fmt: skip


class Controls(NamedTuple):
    """A control prepared once per period (as pia.dynamics._car.Controls), batch-shaped."""

    delta_rad: jax.Array  # C.2 tyre angle delta_cmd / steer_ratio
    sin_delta: jax.Array
    cos_delta: jax.Array
    r_kin_gain: jax.Array  # tan(delta) / w_b, 1/m
    rpm_per_mps: jax.Array  # C.5 tau / R_w * 60 / 2pi
    drive_gain: jax.Array  # C.5 D tau / R_w, 1/m
    brake: jax.Array  # B in [0, 1]
    grip: jax.Array


def prepare_controls(p: OdeParams, u: jax.Array, grip: jax.Array) -> Controls:
    """Clip throttle/brake to [0, 1], round and clip the gear to 1..6 (C.5), derive terms."""
    delta = u[..., 0] / p.steer_ratio
    throttle = jnp.clip(u[..., 1], 0.0, 1.0)
    brake = jnp.clip(u[..., 2], 0.0, 1.0)
    n_gears = p.gear_ratios.shape[0]
    gear = jnp.clip(jnp.rint(u[..., 3]), 1, n_gears).astype(jnp.int32)
    tau = jnp.asarray(p.gear_ratios)[gear - 1] * p.final_drive
    wheelbase = p.lf_m + p.lr_m
    return Controls(
        delta_rad=delta,
        sin_delta=jnp.sin(delta),
        cos_delta=jnp.cos(delta),
        r_kin_gain=jnp.tan(delta) / wheelbase,
        rpm_per_mps=tau * (RPM_PER_RADPS / p.wheel_radius_m),
        drive_gain=throttle * tau / p.wheel_radius_m,
        brake=brake,
        grip=jnp.broadcast_to(grip, delta.shape),
    )


def magic_formula(alpha_rad: jax.Array, tyre: jax.Array, peak: jax.Array) -> jax.Array:
    """C.4 per unit load: S_v + peak sin(C atan(phi - E (phi - atan phi))), phi = B (alpha + S_h);
    tyre = [B, C, D, E, S_h, S_v], peak = D times grip (E inside the sine: decision 2)."""
    b, c, e, sh, sv = tyre[0], tyre[1], tyre[3], tyre[4], tyre[5]
    phi = b * (alpha_rad + sh)
    phi = phi - e * (phi - fast_trig.arctan(phi))
    return peak * fast_trig.sin(c * fast_trig.arctan(phi)) + sv


class AxleForces(NamedTuple):
    """The forces of C.2-C.7 at one state (what C.1 and the telemetry read), batch-shaped."""

    alpha_f: jax.Array  # C.2 regularised slip angles, rad
    alpha_r: jax.Array
    w: jax.Array  # kinematic blend weight (1 above kin_hi_mps)
    drag: jax.Array  # C.6, N
    fx_f: jax.Array  # after the capacity clip and the friction ellipse, N
    fy_f: jax.Array  # after the ellipse, before the fade by w, N
    fx_r: jax.Array
    fy_r: jax.Array
    cap_yf: jax.Array  # front lateral capacity peak_f F_zf, N


def axle_forces(p: OdeParams, x: jax.Array, c: Controls) -> AxleForces:
    """C.2-C.7 at x (..., 6) under prepared controls."""
    ls = LOW_SPEED
    vx, vy, r = x[..., 3], x[..., 4], x[..., 5]
    wheelbase = p.lf_m + p.lr_m
    # C.2 slip angles, restoring signs, |vx| floored (decisions 1, 7); the floor is > 0, so
    # arctan2(y, vx_floor) is arctan(y / vx_floor)
    vx_floor = jnp.maximum(jnp.abs(vx), ls.slip_floor_mps)
    alpha_f = jnp.where(vx >= 0.0, c.delta_rad, -c.delta_rad) - fast_trig.arctan(
        (vy + p.lf_m * r) / vx_floor
    )
    alpha_r = -fast_trig.arctan((vy - p.lr_m * r) / vx_floor)
    # kinematic blend weight w: smoothstep of the planar speed over [kin_lo, kin_hi]; the
    # floor under the sqrt only keeps its gradient finite at rest (w is 0 there either way)
    speed = jnp.sqrt(jnp.maximum(vx * vx + vy * vy, 1e-12))
    s = jnp.clip((speed - ls.kin_lo_mps) * (1.0 / (ls.kin_hi_mps - ls.kin_lo_mps)), 0.0, 1.0)
    w = s * s * (3.0 - 2.0 * s)
    # C.3 normal loads: static + downforce split eta / (1 - eta), floored at 0
    mg = p.mass_kg * p.gravity_mps2
    aero = p.half_rho_s * p.downforce_coeff * (vx * vx)
    fz_f = jnp.maximum(aero * p.front_downforce_split + mg * p.lr_m / wheelbase, 0.0)
    fz_r = jnp.maximum(aero * (1.0 - p.front_downforce_split) + mg * p.lf_m / wheelbase, 0.0)
    # C.4 lateral forces
    peak_f, peak_r = p.tire_front[2] * c.grip, p.tire_rear[2] * c.grip
    fy_f = fz_f * magic_formula(alpha_f, p.tire_front, peak_f)
    fy_r = fz_r * magic_formula(alpha_r, p.tire_rear, peak_r)
    # C.5 engine, C.6 drag, ramped brakes (decision 7) and capacity clip (decision 6)
    drag = (-p.half_rho_s * p.drag_coeff) * vx * jnp.abs(vx)
    ramp = jnp.clip(vx * (1.0 / ls.stop_mps), -1.0, 1.0)
    rpm = jnp.clip(vx * c.rpm_per_mps, p.rpm_min, p.rpm_max)
    torque = jnp.interp(rpm, p.torque_rpm, p.torque_nm)
    fx_f = -(p.brake_front_n * c.brake * ramp)
    fx_r = -(p.brake_rear_n * c.brake * ramp) + torque * c.drive_gain
    cap_xf = p.long_capacity_front * c.grip * fz_f
    cap_xr = p.long_capacity_rear * c.grip * fz_r
    fx_f = jnp.clip(fx_f, -cap_xf, cap_xf)
    fx_r = jnp.clip(fx_r, -cap_xr, cap_xr)
    # C.7 friction ellipse per axle
    fx_f, fy_f = friction_ellipse(fx_f, fy_f, cap_xf, peak_f * fz_f)
    fx_r, fy_r = friction_ellipse(fx_r, fy_r, cap_xr, peak_r * fz_r)
    return AxleForces(alpha_f, alpha_r, w, drag, fx_f, fy_f, fx_r, fy_r, peak_f * fz_f)


def rigid_body(p: OdeParams, x: jax.Array, c: Controls, f: AxleForces) -> jax.Array:
    """C.1: xdot (..., 6) from the axle forces, the lateral forces faded in by w."""
    ls = LOW_SPEED
    psi, vx, vy, r = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    w = f.w
    fy_f, fy_r = w * f.fy_f, w * f.fy_r
    front_x = f.fx_f * c.cos_delta - fy_f * c.sin_delta
    front_y = f.fx_f * c.sin_delta + fy_f * c.cos_delta
    sin_psi, cos_psi = fast_trig.sin_cos(psi)
    r_kin = vx * c.r_kin_gain
    relax = (1.0 - w) * (1.0 / ls.kin_tau_s)  # kinematic relaxation below kin_hi_mps
    inv_m = 1.0 / p.mass_kg
    return jnp.stack(
        [
            vx * cos_psi - vy * sin_psi,
            vx * sin_psi + vy * cos_psi,
            r,
            (f.drag + f.fx_r + front_x) * inv_m + vy * r,
            (fy_r + front_y) * inv_m - vx * r + relax * (r_kin * p.lr_m - vy),
            (front_y * p.lf_m - fy_r * p.lr_m) * (1.0 / p.iz_kgm2) + relax * (r_kin - r),
        ],
        axis=-1,
    )


def derivatives_t(p: OdeParams, x: jax.Array, c: Controls) -> jax.Array:
    """xdot (..., 6) of Appendix C at x (..., 6) under prepared controls (C.2-C.7, then C.1)."""
    return rigid_body(p, x, c, axle_forces(p, x, c))


TELEMETRY_FIELDS = ("x_m", "y_m", "yaw_rad", "vx_mps", "vy_mps", "yaw_rate_radps", "ax_g",
                    "ay_g", "rpm", "gear", "slip_fl_deg", "slip_fr_deg", "slip_rl_deg",
                    "slip_rr_deg", "force_feedback", "steer_wheel_deg")  # fmt: skip
"""The columns of `telemetry_t`, as pia.dynamics.protocol.Telemetry (slip angles split)."""


def telemetry_t(p: OdeParams, x: jax.Array, u: jax.Array, grip: jax.Array) -> jax.Array:
    """Telemetry (..., 16) at x under u (`TELEMETRY_FIELDS`), as the NumPy ODE's
    `BicycleDynamics.telemetry`: accelerations from C.1, rpm from C.5, the force-feedback
    proxy w F_yf / (peak_f F_zf) clipped to [-1, 1], the regularised slip angles."""
    c = prepare_controls(p, u, grip)
    f = axle_forces(p, x, c)
    xdot = rigid_body(p, x, c, f)
    vx, vy, r = x[..., 3], x[..., 4], x[..., 5]
    ax, ay = xdot[..., 3] - r * vy, xdot[..., 4] + vx * r
    n_gears = p.gear_ratios.shape[0]
    gear = jnp.clip(jnp.rint(u[..., 3]), 1, n_gears)
    alpha_f, alpha_r = jnp.rad2deg(f.alpha_f), jnp.rad2deg(f.alpha_r)
    ffb = jnp.clip(f.w * f.fy_f / (f.cap_yf + LOW_SPEED.eps_n), -1.0, 1.0)
    return jnp.stack(
        [x[..., 0], x[..., 1], x[..., 2], vx, vy, r, ax / p.gravity_mps2, ay / p.gravity_mps2,
         jnp.clip(vx * c.rpm_per_mps, p.rpm_min, p.rpm_max), gear, alpha_f, alpha_f, alpha_r,
         alpha_r, ffb, jnp.rad2deg(c.delta_rad * p.steer_ratio)],
        axis=-1,
    )  # fmt: skip


def friction_ellipse(fx, fy, cap_x, cap_y):
    """C.7: scale (F_x, F_y) onto the ellipse when (F_x/(cap_x+eps))^2 + (F_y/(cap_y+eps))^2 > 1."""
    eps = LOW_SPEED.eps_n
    kx, ky = fx / (cap_x + eps), fy / (cap_y + eps)
    scale = 1.0 / jnp.sqrt(jnp.maximum(kx * kx + ky * ky, 1.0))
    return scale * fx, scale * fy


def _step(p: OdeParams, x: jax.Array, u: jax.Array, grip: jax.Array) -> jax.Array:
    """One 25 Hz period: SUBSTEPS RK4 steps of SUBSTEP_DT_S, u held, then the stop guard."""
    c = prepare_controls(p, u, grip)
    h = SUBSTEP_DT_S

    def rk4(_, xt):
        k1 = derivatives_t(p, xt, c)
        k2 = derivatives_t(p, xt + (0.5 * h) * k1, c)
        k3 = derivatives_t(p, xt + (0.5 * h) * k2, c)
        k4 = derivatives_t(p, xt + h * k3, c)
        return xt + (2.0 * (k2 + k3) + k1 + k4) * (h / 6.0)

    # a loop, not unrolled: half the program to compile (compile time dominates the fit)
    x0, xt = x, jax.lax.fori_loop(0, SUBSTEPS, rk4, x)
    # stop guard (reference/ode.md decision 7): a crawling car does not creep backwards
    vx0, vy0 = x0[..., 3], x0[..., 4]
    crawling = (vx0 >= 0.0) & (vx0 * vx0 + vy0 * vy0 < LOW_SPEED.kin_lo_mps**2)
    vx1 = jnp.where(crawling & (xt[..., 3] < 0.0), 0.0, xt[..., 3])
    return xt.at[..., 3].set(vx1)


def _rollout(p: OdeParams, x0: jax.Array, u: jax.Array, grip: jax.Array) -> jax.Array:
    """States (T + 1, ..., 6) from x0 (..., 6) under controls u (T, ..., 4), grip (...)."""

    def body(x, ut):
        x1 = _step(p, x, ut, grip)
        return x1, x1

    _, xs = jax.lax.scan(body, x0, u)
    return jnp.concatenate([x0[None], xs], axis=0)


_step_jit = jax.jit(_step)
_rollout_jit = jax.jit(_rollout)


def step(p: OdeParams | CarParams, x, u, grip=1.0) -> np.ndarray:
    """x after one control period, float64 NumPy (..., 6). p: OdeParams or CarParams."""
    p = from_car(p) if isinstance(p, CarParams) else p
    with x64():
        return np.asarray(_step_jit(p, _f64(x), _f64(u), _f64(grip)))


_telemetry_jit = jax.jit(telemetry_t)


def telemetry(p: OdeParams | CarParams, x, u, grip=1.0) -> np.ndarray:
    """Telemetry (..., 16) at x under u (`TELEMETRY_FIELDS`), float64 NumPy."""
    p = from_car(p) if isinstance(p, CarParams) else p
    with x64():
        return np.asarray(_telemetry_jit(p, _f64(x), _f64(u), _f64(grip)))


def rollout(p: OdeParams | CarParams, x0, u, grip=1.0) -> np.ndarray:
    """Open-loop states (T + 1, ..., 6) under recorded controls u (T, ..., 4), float64 NumPy."""
    p = from_car(p) if isinstance(p, CarParams) else p
    with x64():
        return np.asarray(_rollout_jit(p, _f64(x0), _f64(u), _f64(grip)))


def _f64(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)
