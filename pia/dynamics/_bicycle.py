"""The parts of the Appendix C bicycle model that the full and simplified ODEs share (fast layer).

Slip angles (C.2), drivetrain (C.5), longitudinal forces (C.6), the rigid-body equations
(C.1), the low-speed regularisation, the RK4 integrator, the public-API plumbing and the
Dynamics-protocol class. Each ODE variant supplies only its normal loads and tyre laws
(`ode.py`, `ode_simplified.py`). Written for speed (axle-stacked (2, ...) arrays, field-first
state, in-place row updates, exact-zero terms skipped); the same equations as plain NumPy, in
the paper's order, are the spec `ode_spec.py`, and tests/test_ode_spec.py holds the two equal.
Decisions that depart from the letter of the appendix are listed in reference/ode.md.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from pia.dynamics._car import (
    LOW_SPEED,
    STATE_FIELDS,
    SUBSTEP_DT_S,
    SUBSTEPS,
    CarConstants,
    Controls,
    LowSpeed,
    car_constants,
    check_state,
    prepare_controls,
)
from pia.dynamics.protocol import Telemetry
from pia.params import F3, CarParams

# --- C.2 slip angles ------------------------------------------------------------------------


class Slip(NamedTuple):
    alpha_rad: np.ndarray
    """(2, ...) slip angles of the front and rear axle, rad."""
    dynamic_weight: np.ndarray | None
    """Blend weight of the dynamic model, 0 (kinematic, at rest) .. 1 (above kin_hi_mps);
    None when every car is above kin_hi_mps (weight 1: the blend terms vanish exactly)."""


def slip_angles(xt: np.ndarray, c: Controls, k: CarConstants, ls: LowSpeed = LOW_SPEED) -> Slip:
    """C.2 with restoring signs: alpha_f = delta - atan2(vy + r l_f, vx), alpha_r =
    -atan2(vy - r l_r, vx) (issue convention: F_y = +F_z MF(alpha) then opposes the slip).

    xt is the state with its field axis first, (6, ...). |vx| is floored at slip_floor_mps;
    for vx < 0 (reachable only in a spin) the steering term changes sign, as for a wheel
    rolling backwards.
    """
    vx, vy, r = xt[3], xt[4], xt[5]
    vx_floor = np.maximum(np.abs(vx), ls.slip_floor_mps)
    alpha = np.arctan2(vy + c.axle_arm_m * r, vx_floor)  # (2, ...)
    np.negative(alpha, out=alpha)
    alpha[0] += np.where(vx >= 0.0, c.delta_rad, -c.delta_rad)
    # smoothstep in the planar speed: kinematic below kin_lo_mps, dynamic above kin_hi_mps
    speed2 = vx * vx + vy * vy
    if speed2.min(initial=np.inf) >= ls.kin_hi_mps**2:
        return Slip(alpha, None)
    s = (np.sqrt(speed2) - ls.kin_lo_mps) * (1.0 / (ls.kin_hi_mps - ls.kin_lo_mps))
    s = np.minimum(np.maximum(s, 0.0), 1.0)
    return Slip(alpha, s * s * (3.0 - 2.0 * s))


# --- C.5 drivetrain and engine torque ---------------------------------------------------------


def rpm_at_speed(vx_mps: np.ndarray, rpm_per_mps: np.ndarray, k: CarConstants) -> np.ndarray:
    """C.5: rpm = clip(vx tau / R_w * 60 / 2pi, RPM_min, RPM_max), the gear folded into
    rpm_per_mps (the public, gear-indexed form is `ode.engine_rpm`)."""
    return np.minimum(np.maximum(vx_mps * rpm_per_mps, k.rpm_min), k.rpm_max)


def engine_torque(rpm: np.ndarray, k: CarConstants) -> np.ndarray:
    """C.5: full-throttle torque T(rpm), N m, linear between the Table 5 breakpoints.

    Table 5 is on a uniform 500 rpm grid, so the segment is found by arithmetic (a third of
    np.interp's cost); a non-uniform map falls back to np.interp.
    """
    if k.torque_step_rpm <= 0.0:
        return np.interp(rpm, k.torque_rpm, k.torque_nm)
    last = len(k.torque_rpm) - 1
    pos = np.minimum(np.maximum((rpm - k.torque_rpm[0]) * (1.0 / k.torque_step_rpm), 0.0), last)
    seg = np.minimum(pos.astype(np.int64), last - 1)
    return k.torque_nm[seg] + (pos - seg) * k.torque_slope_nm[seg]


# --- C.6 longitudinal forces and drag ---------------------------------------------------------


class Longitudinal(NamedTuple):
    drag_n: np.ndarray  # F_drag
    fx_n: np.ndarray  # (2, ...) F_xf, F_xr before the capacity clip


def longitudinal_forces(
    vx_mps: np.ndarray, c: Controls, k: CarConstants, ls: LowSpeed = LOW_SPEED
) -> Longitudinal:
    """C.5 + C.6 demands: drag -1/2 rho C_D S vx|vx|; brakes -C_B B ramp(vx); rear adds
    F_eng = T(rpm) D tau / R_w.

    ramp(vx) = clip(vx / stop_mps, -1, 1) replaces 1[vx > 0]: equal above stop_mps, and it
    makes vx = 0 a resting point, so braking to a stop never reverses the car. Drag vx|vx|
    equals the appendix's vx^2 1[vx > 0] going forwards and opposes motion going backwards.
    """
    drag = (-k.half_rho_s * k.drag_coeff) * vx_mps * np.abs(vx_mps)
    ramp = np.minimum(np.maximum(vx_mps * (1.0 / ls.stop_mps), -1.0), 1.0)
    fx = c.brake_n * ramp  # (2, ...)
    np.negative(fx, out=fx)
    fx[1] += engine_torque(rpm_at_speed(vx_mps, c.rpm_per_mps, k), k) * c.drive_gain
    return Longitudinal(drag, fx)


def capacity_clip(fx_n: np.ndarray, cap_n: np.ndarray) -> np.ndarray:
    """C.6 pure-longitudinal limits, |F_x| <= D^x F_z per axle (2, ...). The front is clipped
    symmetrically, which equals the appendix's [-cap, 0] whenever vx >= 0 (brake-only front);
    it also limits a brake opposing a (spin-only) backward motion."""
    return np.minimum(np.maximum(fx_n, -cap_n), cap_n)


# --- C.1 rigid-body kinematics and dynamics ---------------------------------------------------


def rigid_body(
    xt: np.ndarray,
    c: Controls,
    k: CarConstants,
    drag_n: np.ndarray,
    fx_n: np.ndarray,
    fy_n: np.ndarray,
    dynamic_weight: np.ndarray | None,
    ls: LowSpeed = LOW_SPEED,
) -> np.ndarray:
    """C.1 equations of motion, with lateral forces faded in by the low-speed blend weight w.

    fx_n, fy_n are the (2, ...) axle forces in the tyre frames (row 0 front, row 1 rear).
    Below kin_hi_mps, vy and r also relax (time constant kin_tau_s, weight 1 - w) to the
    kinematic bicycle: r_kin = vx tan(delta) / w_b, vy_kin = r_kin l_r (rear axle not slipping).
    xt is (6, ...) field-first; returns xdot (6, ...) field-first.
    """
    psi, vx, vy, r = xt[2], xt[3], xt[4], xt[5]
    w = dynamic_weight
    fyf, fyr = (fy_n[0], fy_n[1]) if w is None else (w * fy_n[0], w * fy_n[1])
    fxf = fx_n[0]
    # front axle force in the body frame (tyre frame rotated by delta)
    front_x = fxf * c.cos_delta
    front_x -= fyf * c.sin_delta
    front_y = fxf * c.sin_delta
    front_y += fyf * c.cos_delta
    # rows are written in place (out=) to save a copy per row; same operation order
    xdot = np.empty(xt.shape)
    cos_psi, sin_psi = np.cos(psi), np.sin(psi)
    np.multiply(vx, cos_psi, out=xdot[0])
    xdot[0] -= vy * sin_psi
    np.multiply(vx, sin_psi, out=xdot[1])
    xdot[1] += vy * cos_psi
    xdot[2] = r
    inv_m = 1.0 / k.mass_kg
    np.add(drag_n, fx_n[1], out=xdot[3])
    xdot[3] += front_x
    xdot[3] *= inv_m
    xdot[3] += vy * r
    np.add(fyr, front_y, out=xdot[4])
    xdot[4] *= inv_m
    xdot[4] -= vx * r
    np.multiply(front_y, k.lf_m, out=xdot[5])
    xdot[5] -= fyr * k.lr_m
    xdot[5] *= 1.0 / k.iz_kgm2
    if w is not None:
        r_kin = vx * c.r_kin_gain
        relax = (1.0 - w) * (1.0 / ls.kin_tau_s)
        xdot[4] += relax * (r_kin * k.lr_m - vy)
        xdot[5] += relax * (r_kin - r)
    return xdot


def total_accelerations(xt: np.ndarray, xdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C.1: a_x = vx_dot - r vy, a_y = vy_dot + vx r, m/s^2 (field-first arrays)."""
    vx, vy, r = xt[3], xt[4], xt[5]
    return xdot[3] - r * vy, xdot[4] + vx * r


# --- integration ------------------------------------------------------------------------------

DerivativeFn = Callable[[np.ndarray, Controls, CarConstants], np.ndarray]
"""f(xt (6, ...), controls, constants) -> xdot (6, ...), field axis first."""


def rk4_period(f: DerivativeFn, xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
    """One 25 Hz control period: SUBSTEPS classical RK4 steps of SUBSTEP_DT_S, u held."""
    h = SUBSTEP_DT_S
    for _ in range(SUBSTEPS):
        k1 = f(xt, c, k)
        k2 = f(xt + (0.5 * h) * k1, c, k)
        k3 = f(xt + (0.5 * h) * k2, c, k)
        k4 = f(xt + h * k3, c, k)
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= h / 6.0
        xt = xt + k2
    return xt


def prepare(
    x: np.ndarray, u: np.ndarray, params: CarParams | None, grip
) -> tuple[np.ndarray, Controls, CarConstants]:
    """Checked inputs in the internal layout: state field-first (6, ...), contiguous."""
    params = F3 if params is None else params
    x = check_state(x)
    c = prepare_controls(u, params, grip, x.shape[:-1])
    x = np.broadcast_to(x, c.delta_rad.shape + (len(STATE_FIELDS),))
    return np.ascontiguousarray(np.moveaxis(x, -1, 0)), c, car_constants(params)


def field_last(xt: np.ndarray) -> np.ndarray:
    """(6, ...) -> contiguous (..., 6)."""
    return np.ascontiguousarray(np.moveaxis(xt, 0, -1))


def _single_car(x: np.ndarray, u: np.ndarray, grip) -> bool:
    """True for one unbatched car (x (6,), u (4,), scalar grip): it runs as a batch of 1,
    because the in-place row writes of `rigid_body` need array rows."""
    return np.ndim(x) == 1 and np.ndim(u) == 1 and np.ndim(grip) == 0


def derivatives_api(
    f: DerivativeFn, x: np.ndarray, u: np.ndarray, params: CarParams | None, grip
) -> np.ndarray:
    """Public `derivatives` of a variant: check inputs, prepare controls, evaluate f."""
    if _single_car(x, u, grip):
        return derivatives_api(f, np.asarray(x)[None], np.asarray(u)[None], params, grip)[0]
    xt, c, k = prepare(x, u, params, grip)
    return field_last(f(xt, c, k))


def step_api(
    f: DerivativeFn, x: np.ndarray, u: np.ndarray, params: CarParams | None, grip
) -> np.ndarray:
    """Public `step` of a variant: one control period from checked inputs."""
    if _single_car(x, u, grip):
        return step_api(f, np.asarray(x)[None], np.asarray(u)[None], params, grip)[0]
    xt, c, k = prepare(x, u, params, grip)
    return field_last(stop_guard(xt, rk4_period(f, xt, c, k)))


def stop_guard(xt0: np.ndarray, xt1: np.ndarray, ls: LowSpeed = LOW_SPEED) -> np.ndarray:
    """A car crawling forwards (planar speed < kin_lo_mps, vx >= 0) at the start of a period
    ends it with vx >= 0: below kin_lo_mps only brakes, drag and the decaying kinematic terms
    act, and their RK4 tails must not creep backwards (by ~1e-11 m/s otherwise). No drive
    force points backwards, so this never removes real motion. Modifies xt1 in place."""
    vx0, vy0 = xt0[3], xt0[4]
    crawling = (vx0 >= 0.0) & (vx0 * vx0 + vy0 * vy0 < ls.kin_lo_mps**2)
    xt1[3] = np.where(crawling & (xt1[3] < 0.0), 0.0, xt1[3])
    return xt1


# --- the Dynamics protocol, shared by both ODE variants -----------------------------------------


class AxleForces(NamedTuple):
    """What a variant computes on the way to xdot (used by telemetry); axle arrays are
    (2, ...), row 0 front, row 1 rear, after all limits."""

    slip: Slip
    fz_n: np.ndarray
    drag_n: np.ndarray
    fx_n: np.ndarray
    fy_n: np.ndarray
    fy_front_capacity_n: np.ndarray
    """Lateral capacity of the front axle (D_fy grip F_zf): normalises force feedback."""


class BicycleDynamics:
    """Dynamics protocol (pia.dynamics.protocol) over an ODE variant (subclass supplies forces)."""

    state_dim = 6
    name = "bicycle"

    def __init__(self, params: CarParams | None = None) -> None:
        self.params = F3 if params is None else params

    # subclasses provide these two
    def _forces(self, xt: np.ndarray, c: Controls, k: CarConstants) -> AxleForces:
        """Axle forces at the field-first state xt (6, ...)."""
        raise NotImplementedError

    def _derivatives(self, xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
        """xdot (6, ...) at the field-first state xt (6, ...)."""
        raise NotImplementedError

    def initial_state(
        self, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, speed_mps: np.ndarray
    ) -> np.ndarray:
        """(N, 6) states at the given poses with vx = speed, vy = r = 0."""
        cols = np.broadcast_arrays(
            *(
                np.atleast_1d(np.asarray(a, dtype=np.float64))
                for a in (x_m, y_m, yaw_rad, speed_mps)
            )
        )
        state = np.zeros(cols[0].shape + (6,))
        for i, col in enumerate(cols):
            state[..., i] = col
        return check_state(state)

    def step(self, state: np.ndarray, control: np.ndarray, grip: np.ndarray) -> np.ndarray:
        return step_api(self._derivatives, state, control, self.params, grip)

    def telemetry(self, state: np.ndarray, control: np.ndarray, grip: np.ndarray) -> Telemetry:
        """Telemetry at `state` under `control` (accelerations from C.1, rpm from C.5).

        force_feedback = w F_yf / (D_fy grip F_zf): the front lateral force after the friction
        ellipse and the low-speed fade w, over its capacity, in [-1, 1]; positive when the
        front tyres push the nose to the left (a left turn). Slip angles are the regularised
        C.2 values (bicycle model: fl = fr = front, rl = rr = rear), deg.
        """
        xt, c, k = prepare(state, control, self.params, grip)
        f = self._forces(xt, c, k)
        xdot = self._derivatives(xt, c, k)
        ax, ay = total_accelerations(xt, xdot)
        g = self.params.gravity_mps2
        alpha_deg = np.rad2deg(f.slip.alpha_rad)  # (2, N)
        slip_deg = np.stack([alpha_deg[0], alpha_deg[0], alpha_deg[1], alpha_deg[1]], axis=-1)
        w = 1.0 if f.slip.dynamic_weight is None else f.slip.dynamic_weight
        ffb = w * f.fy_n[0] / (f.fy_front_capacity_n + LOW_SPEED.eps_n)
        return Telemetry(
            x_m=xt[0],
            y_m=xt[1],
            yaw_rad=xt[2],
            vx_mps=xt[3],
            vy_mps=xt[4],
            yaw_rate_radps=xt[5],
            ax_g=ax / g,
            ay_g=ay / g,
            rpm=rpm_at_speed(xt[3], c.rpm_per_mps, k),
            gear=c.gear,
            slip_angle_deg=slip_deg,
            force_feedback=np.clip(ffb, -1.0, 1.0),
            steer_wheel_deg=np.rad2deg(c.delta_rad * k.steer_ratio),
        )

    def params_digest(self) -> str:
        return f"{self.name}:{self.params.digest()}"
