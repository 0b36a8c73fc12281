"""The parts of the Appendix C bicycle model that the full and simplified ODEs share.

Input checking, control preparation, slip angles (C.2), drivetrain (C.5), longitudinal forces
(C.6), the rigid-body equations (C.1), the low-speed regularisation and the RK4 integrator.
Each ODE variant supplies only its normal loads and tyre laws (`ode.py`, `ode_simplified.py`).
Decisions that depart from the letter of the appendix are listed in reference/ode.md.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pia.dynamics.protocol import CONTROL_DT_S, CONTROL_FIELDS, Telemetry
from pia.params import F3, CarParams, Pacejka

STATE_FIELDS = ("X_m", "Y_m", "psi_rad", "vx_mps", "vy_mps", "r_radps")
"""State x = [X, Y, psi, vx, vy, r] (Appendix C): CoG position, yaw, body-frame velocities."""

SUBSTEPS = 2
"""RK4 substeps per control period: 50 Hz integration, 25 Hz control (Appendix C)."""

SUBSTEP_DT_S = CONTROL_DT_S / SUBSTEPS
"""RK4 substep, s (20 ms)."""

RPM_PER_RADPS = 60.0 / (2.0 * np.pi)
"""C.5: converts rad/s to rpm."""

GRIP_RANGE = (0.0, 2.0)
"""Accepted grip multipliers (exclusive low, inclusive high); surfaces use 0.86..1.00."""


@dataclass(frozen=True)
class LowSpeed:
    """Regularisation of the singular slip formulas as v -> 0 (our choice, reference/ode.md)."""

    slip_floor_mps: float = 4.0
    """|vx| floor in the slip-angle denominators (C.2). It bounds the tyre damping stiffness
    C_alpha / (m v) so a 20 ms RK4 substep stays stable (|lambda dt| < ~1.3 at the floor)."""
    kin_lo_mps: float = 1.0
    """Below this speed the lateral/yaw motion is purely kinematic (tyre lateral forces off)."""
    kin_hi_mps: float = 3.0
    """Above this speed the dynamic bicycle model acts alone; in between a smoothstep blend."""
    kin_tau_s: float = 0.1
    """Time constant with which vy and r relax to the kinematic bicycle values at low speed."""
    stop_mps: float = 0.5
    """Brake force ramps linearly to zero over |vx| < stop_mps, so a stopped car stays stopped
    (replaces the indicator 1[vx > 0] of C.6, which overshoots into reverse under RK4)."""
    eps_n: float = 1.0
    """epsilon of the friction-ellipse denominators (C.7), N."""


LOW_SPEED = LowSpeed()


class CarConstants(NamedTuple):
    """Per-car constants derived once from CarParams (cached), so a step allocates little."""

    mass_kg: float
    iz_kgm2: float
    lf_m: float
    lr_m: float
    wheelbase_m: float
    fz_front_static_n: float  # C.3: m g l_r / w_b
    fz_rear_static_n: float  # C.3: m g l_f / w_b
    half_rho_s: float  # 1/2 rho S (C.3, C.6)
    drag_coeff: float
    downforce_front: float  # 1/2 rho C_L S eta, N/(m/s)^2
    downforce_rear: float  # 1/2 rho C_L S (1 - eta), N/(m/s)^2
    gear_ratios: np.ndarray  # (6,)
    final_drive: float
    wheel_radius_m: float
    rpm_min: float
    rpm_max: float
    torque_rpm: np.ndarray  # (16,) Table 5
    torque_nm: np.ndarray  # (16,) Table 5
    torque_slope_nm: np.ndarray  # (15,) torque rise per grid step
    torque_step_rpm: float  # uniform breakpoint spacing, or 0 when not uniform
    steer_ratio: float
    brake_front_n: float
    brake_rear_n: float
    tire_front: Pacejka  # Table 4
    tire_rear: Pacejka  # Table 4
    long_capacity_front: float  # D_f^x, Table 4
    long_capacity_rear: float  # D_r^x, Table 4


@functools.lru_cache(maxsize=32)
def car_constants(params: CarParams) -> CarConstants:
    """Derived constants of `params` (Tables 3-5, C.3)."""
    p = params
    wb = p.wheelbase_m
    half_rho_s = 0.5 * p.air_density_kgpm3 * p.ref_area_m2
    rpm_grid = np.asarray(p.torque_map_rpm, dtype=np.float64)
    torque = np.asarray(p.torque_map_nm, dtype=np.float64)
    steps = np.diff(rpm_grid)
    uniform = bool(np.all(steps > 0) and np.allclose(steps, steps[0], rtol=1e-12, atol=0.0))
    return CarConstants(
        mass_kg=p.mass_kg,
        iz_kgm2=p.yaw_inertia_kgm2,
        lf_m=p.lf_m,
        lr_m=p.lr_m,
        wheelbase_m=wb,
        fz_front_static_n=p.mass_kg * p.gravity_mps2 * p.lr_m / wb,
        fz_rear_static_n=p.mass_kg * p.gravity_mps2 * p.lf_m / wb,
        half_rho_s=half_rho_s,
        drag_coeff=p.drag_coeff,
        downforce_front=half_rho_s * p.downforce_coeff * p.front_downforce_split,
        downforce_rear=half_rho_s * p.downforce_coeff * (1.0 - p.front_downforce_split),
        gear_ratios=np.asarray(p.gear_ratios, dtype=np.float64),
        final_drive=p.final_drive,
        wheel_radius_m=p.wheel_radius_m,
        rpm_min=p.rpm_min,
        rpm_max=p.rpm_max,
        torque_rpm=rpm_grid,
        torque_nm=torque,
        torque_slope_nm=np.diff(torque),
        torque_step_rpm=float(steps[0]) if uniform else 0.0,
        steer_ratio=p.steer_ratio,
        brake_front_n=p.brake_front_n,
        brake_rear_n=p.brake_rear_n,
        tire_front=p.tire_front,
        tire_rear=p.tire_rear,
        long_capacity_front=p.long_capacity_front,
        long_capacity_rear=p.long_capacity_rear,
    )


class Controls(NamedTuple):
    """A control u prepared once per control period (held over both RK4 substeps).

    Every field is a float64 array of the batch shape; per-period products are folded in here
    so the derivative evaluations (8 per step) redo none of them.
    """

    delta_rad: np.ndarray  # tyre steering angle, C.2: delta_cmd / steer_ratio
    sin_delta: np.ndarray
    cos_delta: np.ndarray
    r_kin_gain: np.ndarray  # tan(delta) / w_b: kinematic yaw rate per unit vx, 1/m
    throttle: np.ndarray  # D in [0, 1]
    brake: np.ndarray  # B in [0, 1]
    gear: np.ndarray  # int64, 1..6
    tau: np.ndarray  # overall ratio gear_ratio[G-1] * final drive (C.5)
    rpm_per_mps: np.ndarray  # C.5: tau / R_w * 60 / 2pi
    drive_gain: np.ndarray  # C.5: D tau / R_w, N per N m of engine torque
    grip: np.ndarray  # surface grip multiplier
    # axle-stacked terms, shape (2, ...): row 0 front axle, row 1 rear axle
    brake_n: np.ndarray  # C.6: C_Bf B, C_Br B
    peak: np.ndarray  # Pacejka D times grip: lateral capacity per unit load (C.4, C.7)
    long_cap: np.ndarray  # D_f^x, D_r^x times grip: C.6 capacity per unit load
    axle_arm_m: np.ndarray  # (2, 1, ...) l_f, -l_r: lateral velocity of an axle = vy + arm r


def _first_bad(a: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])


def check_state(x: np.ndarray) -> np.ndarray:
    """x as float64 (..., 6); ValueError naming the field if malformed or not finite."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 1 or x.shape[-1] != len(STATE_FIELDS):
        raise ValueError(f"state must have shape (..., {len(STATE_FIELDS)}), got {x.shape}")
    if not np.isfinite(x).all():
        for i, name in enumerate(STATE_FIELDS):
            if not np.isfinite(x[..., i]).all():
                raise ValueError(
                    f"state field {name!r} is NaN/inf at batch index {_first_bad(x[..., i])}"
                )
    return x


def prepare_controls(
    u: np.ndarray, params: CarParams, grip: float | np.ndarray, batch_shape: tuple[int, ...]
) -> Controls:
    """Check u (..., 4) and grip, clip to their ranges and derive the per-period terms.

    Out-of-range values are clipped, not rejected (reference/ode.md): throttle and brake to
    [0, 1], gear rounded (C.5: g = round(G)) and clipped to 1..6. delta_cmd is not clipped
    (Table 3 gives no steering lock; the environment applies its own). NaN/inf raise
    ValueError naming the field; grip must be finite and in GRIP_RANGE.
    """
    u = np.asarray(u, dtype=np.float64)
    if u.ndim < 1 or u.shape[-1] != len(CONTROL_FIELDS):
        raise ValueError(f"control must have shape (..., {len(CONTROL_FIELDS)}), got {u.shape}")
    if not np.isfinite(u).all():
        for i, name in enumerate(CONTROL_FIELDS):
            if not np.isfinite(u[..., i]).all():
                raise ValueError(
                    f"control field {name!r} is NaN/inf at batch index {_first_bad(u[..., i])}"
                )
    grip = np.asarray(grip, dtype=np.float64)
    if not np.isfinite(grip).all():
        raise ValueError("grip is NaN/inf")
    if np.any(grip <= GRIP_RANGE[0]) or np.any(grip > GRIP_RANGE[1]):
        raise ValueError(f"grip must lie in ({GRIP_RANGE[0]}, {GRIP_RANGE[1]}], got {grip}")
    try:
        shape = np.broadcast_shapes(batch_shape, u.shape[:-1], grip.shape)
    except ValueError as err:
        raise ValueError(
            f"batch shapes do not broadcast: state {batch_shape}, control {u.shape[:-1]}, "
            f"grip {grip.shape}"
        ) from err
    k = car_constants(params)
    u = np.broadcast_to(u, shape + (len(CONTROL_FIELDS),))
    delta = u[..., 0] / k.steer_ratio
    throttle = np.minimum(np.maximum(u[..., 1], 0.0), 1.0)
    brake = np.minimum(np.maximum(u[..., 2], 0.0), 1.0)
    gear = np.clip(np.rint(u[..., 3]), 1, len(k.gear_ratios)).astype(np.int64)
    tau = k.gear_ratios[gear - 1] * k.final_drive
    grip = np.array(np.broadcast_to(grip, shape))
    return Controls(
        delta_rad=delta,
        sin_delta=np.sin(delta),
        cos_delta=np.cos(delta),
        r_kin_gain=np.tan(delta) / k.wheelbase_m,
        throttle=throttle,
        brake=brake,
        gear=gear,
        tau=tau,
        rpm_per_mps=tau * (RPM_PER_RADPS / k.wheel_radius_m),
        drive_gain=throttle * tau / k.wheel_radius_m,
        grip=grip,
        brake_n=np.stack([k.brake_front_n * brake, k.brake_rear_n * brake]),
        peak=np.stack([k.tire_front.D * grip, k.tire_rear.D * grip]),
        long_cap=np.stack([k.long_capacity_front * grip, k.long_capacity_rear * grip]),
        axle_arm_m=axle_column((k.lf_m, -k.lr_m), len(shape)),
    )


@functools.lru_cache(maxsize=256)
def axle_column(values: tuple[float, float], batch_ndim: int) -> np.ndarray:
    """(2, 1, ...) array of a front/rear constant pair that broadcasts against (2, *batch)."""
    col = np.asarray(values, dtype=np.float64).reshape((2,) + (1,) * batch_ndim)
    col.flags.writeable = False
    return col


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


def engine_rpm(vx_mps: np.ndarray, rpm_per_mps: np.ndarray, k: CarConstants) -> np.ndarray:
    """C.5: rpm = clip(vx tau / R_w * 60 / 2pi, RPM_min, RPM_max)."""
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
    fx[1] += engine_torque(engine_rpm(vx_mps, c.rpm_per_mps, k), k) * c.drive_gain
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
            rpm=engine_rpm(xt[3], c.rpm_per_mps, k),
            gear=c.gear,
            slip_angle_deg=slip_deg,
            force_feedback=np.clip(ffb, -1.0, 1.0),
            steer_wheel_deg=np.rad2deg(c.delta_rad * k.steer_ratio),
        )

    def params_digest(self) -> str:
        return f"{self.name}:{self.params.digest()}"
