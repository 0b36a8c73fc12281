"""Inputs of the Appendix C ODEs: state/control layout, checks, per-car constants and the
per-period preparation of a control, shared by the full and the simplified model. The checks
(`check_state`, `check_controls`), the layout and the low-speed constants serve the spec
(`ode_spec.py`) as well; `CarConstants` and `Controls` are the fast layer's folded forms.

Decisions (clipping vs errors, low-speed constants) are listed in reference/ode.md.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pia.dynamics.protocol import CONTROL_DT_S, CONTROL_FIELDS, GRIP_RANGE, RPM_PER_RADPS
from pia.params import CarParams, Pacejka

STATE_FIELDS = ("X_m", "Y_m", "psi_rad", "vx_mps", "vy_mps", "r_radps")
"""State x = [X, Y, psi, vx, vy, r] (Appendix C): CoG position, yaw, body-frame velocities."""

SUBSTEPS = 2
"""RK4 substeps per control period: 50 Hz integration, 25 Hz control (Appendix C)."""

SUBSTEP_DT_S = CONTROL_DT_S / SUBSTEPS
"""RK4 substep, s (20 ms)."""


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


STATE_LIMITS = (np.inf, np.inf, np.inf, 300.0, 300.0, 100.0)
"""Validity range of each state field, abs value (m, m, rad, m/s, m/s, rad/s). The car's
gearing limits it to ~77 m/s; beyond ~1000 m/s the downforce-stiffened tyres make a 20 ms
RK4 substep unstable, so states past 300 m/s or 100 rad/s are rejected, not integrated."""


def check_state(x: np.ndarray) -> np.ndarray:
    """x as float64 (..., 6); ValueError naming the field if malformed, not finite or
    outside STATE_LIMITS."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 1 or x.shape[-1] != len(STATE_FIELDS):
        raise ValueError(f"state must have shape (..., {len(STATE_FIELDS)}), got {x.shape}")
    if not np.isfinite(x).all():
        for i, name in enumerate(STATE_FIELDS):
            if not np.isfinite(x[..., i]).all():
                raise ValueError(
                    f"state field {name!r} is NaN/inf at batch index {_first_bad(x[..., i])}"
                )
    over = np.abs(x[..., 3:]) > np.asarray(STATE_LIMITS[3:])
    if over.any():
        idx = tuple(int(i) for i in np.argwhere(over)[0])
        field = idx[-1] + 3
        raise ValueError(
            f"state field {STATE_FIELDS[field]!r} = {float(x[idx[:-1] + (field,)])} at batch index "
            f"{idx[:-1]} is outside the model's validity range +-{STATE_LIMITS[field]}"
        )
    return x


def check_controls(
    u: np.ndarray, grip: float | np.ndarray, batch_shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """u (..., 4) and grip as float64, broadcast with the state's batch shape to
    (*shape, 4) and (*shape) (read-only views). ValueError naming the control field if
    malformed or NaN/inf; grip must be finite and in GRIP_RANGE. Nothing is clipped here
    (clipping is physics: decision 8 of reference/ode.md)."""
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
    return np.broadcast_to(u, shape + (len(CONTROL_FIELDS),)), np.broadcast_to(grip, shape)


def prepare_controls(
    u: np.ndarray, params: CarParams, grip: float | np.ndarray, batch_shape: tuple[int, ...]
) -> Controls:
    """Check u (..., 4) and grip (`check_controls`), clip to their ranges and derive the
    per-period terms.

    Out-of-range values are clipped, not rejected (reference/ode.md): throttle and brake to
    [0, 1], gear rounded (C.5: g = round(G)) and clipped to 1..6. delta_cmd is not clipped
    (Table 3 gives no steering lock; the environment applies its own). NaN/inf raise
    ValueError naming the field; grip must be finite and in GRIP_RANGE.
    """
    u, grip = check_controls(u, grip, batch_shape)
    shape = grip.shape
    k = car_constants(params)
    delta = u[..., 0] / k.steer_ratio
    throttle = np.minimum(np.maximum(u[..., 1], 0.0), 1.0)
    brake = np.minimum(np.maximum(u[..., 2], 0.0), 1.0)
    gear = np.clip(np.rint(u[..., 3]), 1, len(k.gear_ratios)).astype(np.int64)
    tau = k.gear_ratios[gear - 1] * k.final_drive
    grip = np.array(grip)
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
