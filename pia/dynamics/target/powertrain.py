"""Engine, gearbox, differential and wheel-spin update of the target simulator.

Array-namespace generic (`xp` = numpy or jax.numpy), like tire.py. Wheel order is
fl, fr, rl, rr throughout; torques are about the wheel axle, positive driving forward.
"""

from __future__ import annotations

from typing import NamedTuple

IDLE_BLEND_RPM = 300.0
"""Engine braking fades in over this band above idle, rpm (the idle controller holds the
engine at rpm_min with the throttle closed, so there is no drag at or below idle)."""


class Drivetrain(NamedTuple):
    """Per-car constants the powertrain update needs (floats and small tuples)."""

    gear_ratios: tuple[float, ...]  # (6,) Table 3
    final_drive: float  # Table 3
    rpm_min: float  # Table 3 idle
    rpm_max: float  # Table 3 limiter
    torque_rpm: tuple[float, ...]  # (16,) Table 5
    torque_nm: tuple[float, ...]  # (16,) Table 5
    limiter_band_rpm: float
    engine_brake_idle_nm: float
    engine_brake_slope_nmprpm: float
    engine_inertia_kgm2: float
    wheel_inertia_front_kgm2: float
    wheel_inertia_rear_kgm2: float
    lsd_preload_nm: float
    lsd_ramp: float
    lsd_omega_radps: float
    shift_time_s: float


def overall_ratio(xp, gear, d: Drivetrain):
    """tau = gear_ratio[g] * final drive (C.5) of the engaged gear (N,) (float 1..6)."""
    idx = xp.clip(gear, 1, len(d.gear_ratios)).astype("int32") - 1
    return xp.take(xp.asarray(d.gear_ratios), idx) * d.final_drive


def engine_torque(xp, rpm, throttle, d: Drivetrain):
    """Crank torque, N m, at engine speed `rpm` (N,) (unclipped, may lie below idle).

    Full-throttle torque from Table 5 (linear interpolation) at max(rpm, idle) times the
    pedal: below idle the clutch slips and the engine runs at idle. The fuel cut ramps the
    torque to zero over `limiter_band_rpm` below the Table 3 limiter; with the pedal lifted
    the engine drags with idle + slope (rpm - idle) N m, faded in over IDLE_BLEND_RPM.
    """
    rpm_eval = xp.clip(rpm, d.rpm_min, d.rpm_max)
    full = xp.interp(rpm_eval, xp.asarray(d.torque_rpm), xp.asarray(d.torque_nm))
    cut = xp.clip((d.rpm_max - rpm) * (1.0 / d.limiter_band_rpm), 0.0, 1.0)
    blend = xp.clip((rpm - d.rpm_min) * (1.0 / IDLE_BLEND_RPM), 0.0, 1.0)
    drag = (d.engine_brake_idle_nm + d.engine_brake_slope_nmprpm * (rpm_eval - d.rpm_min)) * blend
    return throttle * full * cut - (1.0 - throttle) * drag


class Gearbox(NamedTuple):
    """Gearbox state after one substep, each (N,)."""

    engaged: object  # gear transmitting torque (float 1..6)
    target: object  # gear being shifted into
    timer_s: object  # time left in the current shift, s (0 = clutch closed)


def gearbox_update(xp, engaged, target, timer_s, requested, dt_s: float, d: Drivetrain):
    """Sequential box with a torque interruption of shift_time_s per change (issue 5).

    A shift starts when the requested gear differs from the engaged one and no shift is under
    way; during it no torque passes; at its end the target gear is engaged. The engine speed
    is not a state: it follows the wheels through the new ratio at once (dog engagement).
    """
    idle = timer_s <= 0.0
    start = idle & (requested != engaged)
    target = xp.where(start, requested, target)
    timer = xp.where(start, d.shift_time_s, timer_s)
    timer_new = xp.maximum(timer - dt_s, 0.0)
    done = (timer > 0.0) & (timer_new <= 0.0)
    engaged = xp.where(done, target, engaged)
    return Gearbox(engaged, target, timer_new)


def wheel_update(xp, omega, tire_torque, tire_slope, friction_torque, axle_torque, clutch, tau,
                 dt_s: float, d: Drivetrain):  # fmt: skip
    """Wheel speeds (N, 4) after one substep: semi-implicit spin dynamics with friction clamp.

    Args:
        omega: (N, 4) wheel speeds, rad/s.
        tire_torque: (N, 4) -F_x R, N m, the road's torque on each wheel.
        tire_slope: (N, 4) upper bound of -d(tire_torque)/d(omega), N m s: the linearised
            tyre stiffness, used implicitly so the update is stable for any speed (the slip
            dynamics have time constants far below 5 ms near standstill).
        friction_torque: (N, 4) brake + rolling-resistance torque magnitudes, N m.
        axle_torque: (N,) engine torque times the overall ratio at the differential, N m.
        clutch: (N,) 1.0 when the clutch is closed (engine inertia coupled), else 0.0.
        tau: (N,) overall ratio of the engaged gear.
    Front wheels spin freely. The rear axle is solved in two modes: the common mode carries
    both rear wheels plus the engine inertia reflected through tau^2, and the difference mode
    the clutch-pack LSD torque T_lock tanh(dw / w_s), T_lock = preload + ramp |T_axle|.
    Brake and rolling resistance are Coulomb torques: they reduce |omega| by at most
    dt T / I and never reverse it, so a braked wheel locks at 0 instead of chattering.
    """
    i_f = d.wheel_inertia_front_kgm2
    i_r = d.wheel_inertia_rear_kgm2
    # front: backward-Euler in the linearised tyre torque
    den_f = i_f + dt_s * tire_slope[:, :2]
    w_f = omega[:, :2] + dt_s * tire_torque[:, :2] / den_f
    w_f = xp.sign(w_f) * xp.maximum(xp.abs(w_f) - dt_s * friction_torque[:, :2] / den_f, 0.0)
    # rear common mode (N,)
    s_rl, s_rr = tire_slope[:, 2], tire_slope[:, 3]
    t_rl, t_rr = tire_torque[:, 2], tire_torque[:, 3]
    i_common = 2.0 * i_r + clutch * d.engine_inertia_kgm2 * tau * tau
    den_c = i_common + dt_s * (s_rl + s_rr)
    w_c = 0.5 * (omega[:, 2] + omega[:, 3]) + dt_s * (axle_torque + t_rl + t_rr) / den_c
    # rear difference mode: w_d = (w_rl - w_rr) / 2
    w_d = 0.5 * (omega[:, 2] - omega[:, 3])
    t_lock = d.lsd_preload_nm + d.lsd_ramp * xp.abs(axle_torque)
    inv_ws = 1.0 / d.lsd_omega_radps
    den_d = 2.0 * i_r + dt_s * (s_rl + s_rr + 2.0 * t_lock * inv_ws)
    w_d = w_d + dt_s * (t_rl - t_rr - 2.0 * t_lock * xp.tanh(w_d * inv_ws)) / den_d
    w_r = xp.stack([w_c + w_d, w_c - w_d], axis=1)  # (N, 2)
    den_r = 0.5 * den_c[:, None]
    w_r = xp.sign(w_r) * xp.maximum(xp.abs(w_r) - dt_s * friction_torque[:, 2:] / den_r, 0.0)
    return xp.concatenate([w_f, w_r], axis=1)
