"""The full vehicle ODE of Appendix C: a 6-state, 4-input rear-drive bicycle model.

State x = [X, Y, psi, vx, vy, r] (m, m, rad, m/s, m/s, rad/s; body-frame velocities, vy
positive to the left); control u = [delta_cmd, D, B, G] (steering-wheel angle rad, throttle
and brake in [0, 1], gear 1..6). Forces follow C.2-C.7 in order; C.1 turns them into xdot.
`step` advances one 25 Hz control period with two 20 ms RK4 substeps, control held.
Everything is float64 NumPy, batched over any leading axes. reference/ode.md maps each
equation and parameter to the code and lists every decision taken where the appendix is
ambiguous (slip signs, E inside the sine, low-speed regularisation, ...).
"""

from __future__ import annotations

import numpy as np

from pia.dynamics._bicycle import (
    LOW_SPEED,
    RPM_PER_RADPS,
    AxleForces,
    BicycleDynamics,
    CarConstants,
    Controls,
    car_constants,
    derivatives_api,
    longitudinal_forces,
    rigid_body,
    slip_angles,
    step_api,
)
from pia.dynamics._bicycle import engine_rpm as _engine_rpm
from pia.params import F3, CarParams, Pacejka


def engine_rpm(vx_mps: np.ndarray, gear: np.ndarray, params: CarParams | None = None) -> np.ndarray:
    """C.5 engine speed, rpm, of cars at forward speed vx_mps in gear 1..6 (rounded, clipped)."""
    k = car_constants(F3 if params is None else params)
    g = np.clip(np.rint(np.asarray(gear, dtype=np.float64)), 1, len(k.gear_ratios))
    tau = k.gear_ratios[g.astype(np.int64) - 1] * k.final_drive
    return _engine_rpm(
        np.asarray(vx_mps, dtype=np.float64), tau * (RPM_PER_RADPS / k.wheel_radius_m), k
    )


def normal_loads(vx_mps: np.ndarray, k: CarConstants) -> tuple[np.ndarray, np.ndarray]:
    """C.3: static axle loads plus quadratic downforce split eta / (1 - eta), floored at 0. N."""
    v2 = vx_mps * vx_mps
    fz_front = np.maximum(0.0, k.fz_front_static_n + k.downforce_front * v2)
    fz_rear = np.maximum(0.0, k.fz_rear_static_n + k.downforce_rear * v2)
    return fz_front, fz_rear


def magic_formula(alpha_rad: np.ndarray, tire: Pacejka, peak: np.ndarray) -> np.ndarray:
    """C.4 per unit load: S_v + D sin(C atan(phi - E (phi - atan phi))), phi = B (alpha + S_h).

    E sits inside the sine (issue convention; the appendix's E outside grows without bound
    for the rear E = -0.5). `peak` is D times the grip multiplier.
    """
    phi = tire.B * (alpha_rad + tire.Sh)
    if tire.E != 0.0:
        phi = phi - tire.E * (phi - np.arctan(phi))
    return tire.Sv + peak * np.sin(tire.C * np.arctan(phi))


def friction_ellipse(
    fx_n: np.ndarray, fy_n: np.ndarray, fx_cap_n: np.ndarray, fy_cap_n: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """C.7: if k_x^2 + k_y^2 > 1 (k = F / (capacity + eps)), scale (F_x, F_y) onto the ellipse."""
    eps = LOW_SPEED.eps_n
    kx = fx_n / (fx_cap_n + eps)
    ky = fy_n / (fy_cap_n + eps)
    norm2 = kx * kx + ky * ky
    scale = 1.0 / np.sqrt(np.maximum(norm2, 1.0))  # 1 inside the ellipse
    return scale * fx_n, scale * fy_n


def forces(xt: np.ndarray, c: Controls, k: CarConstants) -> AxleForces:
    """Axle forces of the full model (C.2-C.7) at the field-first state xt (6, ...)."""
    vx = xt[3]
    slip = slip_angles(xt, c, k)  # C.2
    fz_f, fz_r = normal_loads(vx, k)  # C.3
    fy_f = fz_f * magic_formula(slip.alpha_front_rad, k.tire_front, c.peak_front)  # C.4
    fy_r = fz_r * magic_formula(slip.alpha_rear_rad, k.tire_rear, c.peak_rear)
    lon = longitudinal_forces(vx, c, k)  # C.5, C.6
    # C.6 pure-longitudinal capacity limits; the front is clipped symmetrically so a brake
    # opposing a (spin-only) backward motion is also limited (equal to [-cap, 0] for vx >= 0)
    cap_xf = c.long_cap_front * fz_f
    cap_xr = c.long_cap_rear * fz_r
    fx_f = np.minimum(np.maximum(lon.fx_front_n, -cap_xf), cap_xf)
    fx_r = np.minimum(np.maximum(lon.fx_rear_n, -cap_xr), cap_xr)
    cap_yf = c.peak_front * fz_f
    fx_f, fy_f = friction_ellipse(fx_f, fy_f, cap_xf, cap_yf)  # C.7
    fx_r, fy_r = friction_ellipse(fx_r, fy_r, cap_xr, c.peak_rear * fz_r)
    return AxleForces(slip, fz_f, fz_r, lon.drag_n, fx_f, fy_f, fx_r, fy_r, cap_yf)


def _derivatives(xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
    f = forces(xt, c, k)
    return rigid_body(
        xt, c, k, f.drag_n, f.fx_front_n, f.fy_front_n, f.fx_rear_n, f.fy_rear_n,
        f.slip.dynamic_weight,
    )  # fmt: skip


def derivatives(
    x: np.ndarray, u: np.ndarray, params: CarParams | None = None, grip: float | np.ndarray = 1.0
) -> np.ndarray:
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
    return derivatives_api(_derivatives, x, u, params, grip)


def step(
    x: np.ndarray, u: np.ndarray, params: CarParams | None = None, grip: float | np.ndarray = 1.0
) -> np.ndarray:
    """x after one 25 Hz control period (two RK4 substeps of 20 ms, u held). Shapes as
    `derivatives`; returns a new (..., 6) float64 array."""
    return step_api(_derivatives, x, u, params, grip)


class OdeDynamics(BicycleDynamics):
    """The full Appendix C ODE behind the Dynamics protocol (registry name "ode")."""

    name = "ode"

    def _forces(self, xt: np.ndarray, c: Controls, k: CarConstants) -> AxleForces:
        return forces(xt, c, k)

    def _derivatives(self, xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
        return _derivatives(xt, c, k)
