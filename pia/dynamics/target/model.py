"""The target simulator's equations: state layout, one 5 ms substep, one control period.

A four-wheel vehicle standing in for Assetto Corsa (issue 5, reference/target.md): per-wheel
normal loads with lagged load transfer, wheel-spin dynamics, RWD through a clutch-pack LSD,
combined-slip load-sensitive Magic Formula tyres with relaxation length, Table 5 engine with
engine braking and limiter, sequential gearbox with torque interruption, aero, rolling
resistance, rate-limited Ackermann steering. Written once over an array namespace `xp`
(numpy: the reference; jax.numpy: the jitted fast path, simulator.py), batched over N cars.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from pia.dynamics.protocol import CONTROL_DT_S, RPM_PER_RADPS
from pia.dynamics.target.params import TargetParams
from pia.dynamics.target.powertrain import (
    Drivetrain,
    engine_torque,
    gearbox_update,
    overall_ratio,
    wheel_update,
)
from pia.dynamics.target.tire import tire_forces
from pia.params import CarParams

WHEELS = ("fl", "fr", "rl", "rr")

OBS_FIELDS = (
    "x_m", "y_m", "yaw_rad", "vx_mps", "vy_mps", "yaw_rate_radps", "ax_g", "ay_g", "rpm",
    "gear", "slip_fl_deg", "slip_fr_deg", "slip_rl_deg", "slip_rr_deg", "force_feedback",
    "steer_wheel_deg",
)  # fmt: skip
"""One telemetry snapshot (what `TargetDynamics.telemetry` reports), in this order."""

STATE_FIELDS = (
    "x_m", "y_m", "yaw_rad", "vx_mps", "vy_mps", "yaw_rate_radps",
    *(f"omega_{w}_radps" for w in WHEELS),
    *(f"alpha_{w}_rad" for w in WHEELS),
    "ax_lag_mps2", "ay_lag_mps2", "ax_mps2", "ay_mps2", "steer_wheel_rad",
    "gear_engaged", "gear_target", "shift_timer_s", "force_feedback",
    *(f"obs_{f}" for f in OBS_FIELDS),
)  # fmt: skip
"""Columns of the (N, STATE_DIM) float64 state. omega: wheel spin; alpha: relaxed slip angles
(the tyre relaxation states); *_lag: accelerations seen by the load transfer; ax/ay: last
substep's CoG accelerations; obs_*: the snapshot taken before the last step (the one-step
observation latency reads it)."""

STATE_DIM = len(STATE_FIELDS)
IDX = {name: i for i, name in enumerate(STATE_FIELDS)}
OBS_START = IDX[f"obs_{OBS_FIELDS[0]}"]


class CarState(NamedTuple):
    """The physical part of the state, unpacked: (N,) arrays, wheel arrays (N, 4)."""

    x_m: object
    y_m: object
    yaw_rad: object
    vx_mps: object
    vy_mps: object
    r_radps: object
    omega_radps: object  # (N, 4)
    alpha_rad: object  # (N, 4)
    ax_lag_mps2: object
    ay_lag_mps2: object
    ax_mps2: object
    ay_mps2: object
    steer_wheel_rad: object
    gear_engaged: object
    gear_target: object
    shift_timer_s: object
    force_feedback: object


class Command(NamedTuple):
    """A control held over one period, each (N,), already range-checked (simulator.py)."""

    steer_wheel_rad: object
    throttle: object
    brake: object
    gear: object
    grip: object


class Constants(NamedTuple):
    """Everything the substep needs, derived once per (car, target params)."""

    car: CarParams
    tp: TargetParams
    drivetrain: Drivetrain
    dt_s: float
    wheel_x_m: np.ndarray  # (4,) longitudinal position of each contact patch, forward +
    wheel_y_m: np.ndarray  # (4,) lateral position, left +
    radius_m: np.ndarray  # (4,)
    fz_static_n: np.ndarray  # (4,) m g l_r / w_b / 2 front, m g l_f / w_b / 2 rear (C.3)
    downforce_npmps2: np.ndarray  # (4,) 1/2 rho C_L S eta / 2 per front wheel, etc. (C.3)
    transfer_x_s2: np.ndarray  # (4,) dFz per m/s^2 of ax: m h / w_b, -/+ 1/2 front/rear
    transfer_y_s2: np.ndarray  # (4,) dFz per m/s^2 of ay through each axle's roll share
    brake_nm: np.ndarray  # (4,) brake torque at full pedal per wheel
    fz0_n: np.ndarray  # (4,) tyre nominal loads
    lag_decay: float  # exp(-dt / load_transfer_tau_s)


@functools.lru_cache(maxsize=16)
def constants(car: CarParams, tp: TargetParams) -> Constants:
    """Derived constants (Tables 3-5 via `car`, the rest via `tp`)."""
    wb = car.wheelbase_m
    m, g, h = car.mass_kg, car.gravity_mps2, car.cog_height_m
    tf, tr = tp.track_front_m, tp.track_rear_m
    q = 0.5 * car.air_density_kgpm3 * car.ref_area_m2 * car.downforce_coeff
    eta = car.front_downforce_split
    # Table 3 C_Bf / C_Br set the front/rear brake split (bias 57 % front)
    bias = car.brake_front_n / (car.brake_front_n + car.brake_rear_n)
    lam = tp.roll_stiffness_front
    dt = CONTROL_DT_S / tp.substeps
    drivetrain = Drivetrain(
        gear_ratios=tuple(car.gear_ratios),
        final_drive=car.final_drive,
        rpm_min=car.rpm_min,
        rpm_max=car.rpm_max,
        torque_rpm=tuple(car.torque_map_rpm),
        torque_nm=tuple(car.torque_map_nm),
        limiter_band_rpm=tp.rev_limiter_band_rpm,
        engine_brake_idle_nm=tp.engine_brake_idle_nm,
        engine_brake_slope_nmprpm=tp.engine_brake_slope_nmprpm,
        engine_inertia_kgm2=tp.engine_inertia_kgm2,
        wheel_inertia_front_kgm2=tp.wheel_inertia_front_kgm2,
        wheel_inertia_rear_kgm2=tp.wheel_inertia_rear_kgm2,
        lsd_preload_nm=tp.lsd_preload_nm,
        lsd_ramp=tp.lsd_ramp,
        lsd_omega_radps=tp.lsd_omega_radps,
        shift_time_s=tp.shift_time_s,
    )
    return Constants(
        car=car,
        tp=tp,
        drivetrain=drivetrain,
        dt_s=dt,
        wheel_x_m=np.array([car.lf_m, car.lf_m, -car.lr_m, -car.lr_m]),
        wheel_y_m=np.array([0.5 * tf, -0.5 * tf, 0.5 * tr, -0.5 * tr]),
        radius_m=np.array([tp.wheel_radius_front_m] * 2 + [car.wheel_radius_m] * 2),
        fz_static_n=0.5 * m * g * np.array([car.lr_m, car.lr_m, car.lf_m, car.lf_m]) / wb,
        downforce_npmps2=0.5 * q * np.array([eta, eta, 1.0 - eta, 1.0 - eta]),
        transfer_x_s2=m * h / wb * np.array([-0.5, -0.5, 0.5, 0.5]),
        transfer_y_s2=m * h * np.array([-lam / tf, lam / tf, -(1 - lam) / tr, (1 - lam) / tr]),
        brake_nm=0.5 * tp.brake_torque_max_nm * np.array([bias, bias, 1 - bias, 1 - bias]),
        fz0_n=np.array([tp.tire_fz0_front_n] * 2 + [tp.tire_fz0_rear_n] * 2),
        lag_decay=math.exp(-dt / tp.load_transfer_tau_s),
    )


def steer_angles(xp, steer_wheel_rad, k: Constants):
    """(N, 4) road-wheel angles: delta = delta_sw / steer_ratio (C.2), split between the front
    wheels by the Ackermann fraction: the inner wheel turns more (fraction 1: both wheel
    axes meet on the rear-axle line)."""
    wb = k.car.wheelbase_m
    delta = steer_wheel_rad * (1.0 / k.car.steer_ratio)
    t = xp.tan(delta)
    half_tf = 0.5 * k.tp.track_front_m
    left_full = xp.arctan(wb * t / (wb - half_tf * t))
    right_full = xp.arctan(wb * t / (wb + half_tf * t))
    a = k.tp.ackermann
    zero = xp.zeros_like(delta)
    return xp.stack(
        [delta + a * (left_full - delta), delta + a * (right_full - delta), zero, zero], axis=1
    )


def normal_loads(xp, s: CarState, k: Constants):
    """(N, 4) wheel loads: static + downforce (C.3, Table 4 split) + load transfer through
    the CoG height driven by the lagged accelerations, floored at 0 (wheel lift)."""
    v2 = (s.vx_mps * s.vx_mps)[:, None]
    fz = (
        k.fz_static_n
        + k.downforce_npmps2 * v2
        + k.transfer_x_s2 * s.ax_lag_mps2[:, None]
        + k.transfer_y_s2 * s.ay_lag_mps2[:, None]
    )
    return xp.maximum(fz, 0.0)


def substep(xp, k: Constants, s: CarState, u: Command) -> CarState:
    """Advance every car by one fixed step dt (semi-implicit Euler; stiff parts implicit)."""
    tp, car, dt = k.tp, k.car, k.dt_s
    # steering-wheel rate limit, then Ackermann road-wheel angles
    max_move = tp.steer_rate_radps * dt
    sw = s.steer_wheel_rad + xp.clip(u.steer_wheel_rad - s.steer_wheel_rad, -max_move, max_move)
    steer = steer_angles(xp, sw, k)  # (N, 4)
    cos_d, sin_d = xp.cos(steer), xp.sin(steer)
    # gearbox (torque interruption while shifting)
    gb = gearbox_update(
        xp, s.gear_engaged, s.gear_target, s.shift_timer_s, u.gear, dt, k.drivetrain
    )
    clutch = xp.where(gb.timer_s <= 0.0, 1.0, 0.0)
    tau = overall_ratio(xp, gb.engaged, k.drivetrain)
    fz = normal_loads(xp, s, k)  # (N, 4)
    # contact-patch velocities in each wheel's frame
    vx_b = s.vx_mps[:, None] - s.r_radps[:, None] * k.wheel_y_m
    vy_b = s.vy_mps[:, None] + s.r_radps[:, None] * k.wheel_x_m
    vx_w = vx_b * cos_d + vy_b * sin_d
    vy_w = vy_b * cos_d - vx_b * sin_d
    v_den = xp.maximum(xp.abs(vx_w), tp.low_speed_mps)
    # lateral relaxation: sigma dalpha/dt = |v| (alpha_ss - alpha), integrated exactly
    alpha_ss = -xp.arctan(vy_w / v_den)
    decay = xp.exp(-v_den * (dt / tp.tire_relax_m))
    alpha = alpha_ss + (s.alpha_rad - alpha_ss) * decay
    kappa = (s.omega_radps * k.radius_m - vx_w) / v_den
    tire = tire_forces(xp, kappa, alpha, fz, k.fz0_n, u.grip[:, None], tp)
    # engine -> gearbox -> differential; brakes and rolling resistance at each wheel
    w_common = 0.5 * (s.omega_radps[:, 2] + s.omega_radps[:, 3])
    rpm = w_common * tau * RPM_PER_RADPS
    axle_nm = engine_torque(xp, rpm, u.throttle, k.drivetrain) * tau * clutch
    friction = k.brake_nm * u.brake[:, None] + tp.rolling_resistance * fz * k.radius_m
    # the implicit wheel update aims at the road speed at the end of the substep (predicted
    # with the last substep's ax); without it the wheel lags the road by one substep and
    # the tyre carries a spurious force K a dt / v_den under steady acceleration
    slope = tire.slope_n * (k.radius_m * k.radius_m) / v_den  # (N, 4) N m s
    road_torque = -tire.fx_n * k.radius_m + slope * (dt * s.ax_mps2)[:, None] / k.radius_m
    omega = wheel_update(
        xp,
        s.omega_radps,
        road_torque,
        slope,
        friction,
        axle_nm,
        clutch,
        tau,
        dt,
        k.drivetrain,
    )
    # rigid body (C.1 generalised to four wheels), forces of the substep's start
    fx_b = tire.fx_n * cos_d - tire.fy_n * sin_d  # (N, 4)
    fy_b = tire.fx_n * sin_d + tire.fy_n * cos_d
    half_rho_s = 0.5 * car.air_density_kgpm3 * car.ref_area_m2
    drag = -half_rho_s * car.drag_coeff * s.vx_mps * xp.abs(s.vx_mps)  # C.6
    ax = (xp.sum(fx_b, axis=1) + drag) * (1.0 / car.mass_kg)
    ay = xp.sum(fy_b, axis=1) * (1.0 / car.mass_kg)
    mz = xp.sum(k.wheel_x_m * fy_b - k.wheel_y_m * fx_b, axis=1)
    vx = s.vx_mps + dt * (ax + s.r_radps * s.vy_mps)
    vy = s.vy_mps + dt * (ay - s.r_radps * s.vx_mps)
    r = s.r_radps + dt * mz * (1.0 / car.yaw_inertia_kgm2)
    yaw = s.yaw_rad + dt * r
    cos_y, sin_y = xp.cos(yaw), xp.sin(yaw)
    ff = xp.clip(
        (tire.align_nm[:, 0] + tire.align_nm[:, 1]) * (1.0 / tp.force_feedback_ref_nm), -1.0, 1.0
    )
    lag = k.lag_decay
    return CarState(
        x_m=s.x_m + dt * (vx * cos_y - vy * sin_y),
        y_m=s.y_m + dt * (vx * sin_y + vy * cos_y),
        yaw_rad=yaw,
        vx_mps=vx,
        vy_mps=vy,
        r_radps=r,
        omega_radps=omega,
        alpha_rad=alpha,
        ax_lag_mps2=ax + (s.ax_lag_mps2 - ax) * lag,
        ay_lag_mps2=ay + (s.ay_lag_mps2 - ay) * lag,
        ax_mps2=ax,
        ay_mps2=ay,
        steer_wheel_rad=sw,
        gear_engaged=gb.engaged,
        gear_target=gb.target,
        shift_timer_s=gb.timer_s,
        force_feedback=ff,
    )


def python_loop(lower: int, upper: int, body, carry):
    """`lax.fori_loop` semantics for the NumPy path."""
    for i in range(lower, upper):
        carry = body(i, carry)
    return carry


def advance(xp, k: Constants, s: CarState, u: Command, loop=python_loop) -> CarState:
    """One control period: tp.substeps substeps with the control held (loop over time only)."""
    return loop(0, k.tp.substeps, lambda _, c: substep(xp, k, c, u), s)


def snapshot(xp, k: Constants, s: CarState):
    """(N, len(OBS_FIELDS)) telemetry of `s`, in OBS_FIELDS order."""
    g = k.car.gravity_mps2
    tau = overall_ratio(xp, s.gear_engaged, k.drivetrain)
    w_common = 0.5 * (s.omega_radps[:, 2] + s.omega_radps[:, 3])
    rpm = xp.maximum(w_common * tau * RPM_PER_RADPS, k.car.rpm_min)
    slip_deg = s.alpha_rad * (180.0 / math.pi)
    cols = [
        s.x_m, s.y_m, s.yaw_rad, s.vx_mps, s.vy_mps, s.r_radps, s.ax_mps2 * (1.0 / g),
        s.ay_mps2 * (1.0 / g), rpm, s.gear_engaged, slip_deg[:, 0], slip_deg[:, 1],
        slip_deg[:, 2], slip_deg[:, 3], s.force_feedback, s.steer_wheel_rad * (180.0 / math.pi),
    ]  # fmt: skip
    return xp.stack(cols, axis=1)


def unpack(state) -> CarState:
    """(N, STATE_DIM) -> CarState (views of the columns)."""
    c = IDX
    return CarState(
        x_m=state[:, c["x_m"]],
        y_m=state[:, c["y_m"]],
        yaw_rad=state[:, c["yaw_rad"]],
        vx_mps=state[:, c["vx_mps"]],
        vy_mps=state[:, c["vy_mps"]],
        r_radps=state[:, c["yaw_rate_radps"]],
        omega_radps=state[:, c["omega_fl_radps"] : c["omega_rr_radps"] + 1],
        alpha_rad=state[:, c["alpha_fl_rad"] : c["alpha_rr_rad"] + 1],
        ax_lag_mps2=state[:, c["ax_lag_mps2"]],
        ay_lag_mps2=state[:, c["ay_lag_mps2"]],
        ax_mps2=state[:, c["ax_mps2"]],
        ay_mps2=state[:, c["ay_mps2"]],
        steer_wheel_rad=state[:, c["steer_wheel_rad"]],
        gear_engaged=state[:, c["gear_engaged"]],
        gear_target=state[:, c["gear_target"]],
        shift_timer_s=state[:, c["shift_timer_s"]],
        force_feedback=state[:, c["force_feedback"]],
    )


def pack(xp, s: CarState, obs):
    """CarState + (N, len(OBS_FIELDS)) snapshot -> (N, STATE_DIM) state."""
    cols = [s.x_m, s.y_m, s.yaw_rad, s.vx_mps, s.vy_mps, s.r_radps]
    cols = [c[:, None] for c in cols] + [s.omega_radps, s.alpha_rad]
    rest = (
        s.ax_lag_mps2, s.ay_lag_mps2, s.ax_mps2, s.ay_mps2, s.steer_wheel_rad, s.gear_engaged,
        s.gear_target, s.shift_timer_s, s.force_feedback,
    )  # fmt: skip
    cols += [c[:, None] for c in rest] + [obs]
    return xp.concatenate(cols, axis=1)


def step_state(xp, k: Constants, state, u: Command, loop=python_loop):
    """(N, STATE_DIM) -> (N, STATE_DIM) after one control period; the obs_* block takes the
    snapshot of the state before the period (one-step latency source)."""
    s0 = unpack(state)
    obs = snapshot(xp, k, s0)
    return pack(xp, advance(xp, k, s0, u, loop), obs)
