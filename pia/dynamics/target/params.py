"""Parameters of the target simulator that Tables 3-5 do not give, as data.

The target simulator stands in for Assetto Corsa (issue 5). It takes every value the paper
gives from `pia.params.F3` (mass, inertia, geometry, gearing, torque map, aero, steering
ratio, brake split) and adds the ones a four-wheel model needs. Each value below is a
plausible Formula 3 figure with its source or reason; none was fitted to the ODE
(reference/target.md, "Parameters", gives the reasoning in full).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass


@dataclass(frozen=True)
class TargetParams:
    """Extra vehicle parameters of the target simulator (SI units)."""

    # --- integration --------------------------------------------------------------------------
    substeps: int = 8
    """Fixed substeps per 40 ms control period: 8 x 5 ms = 200 Hz (issue: >= 200 Hz)."""

    # --- geometry -----------------------------------------------------------------------------
    track_front_m: float = 1.55
    """Front track width, m: FIA F3 / Dallara F3-class chassis are about 1.5-1.6 m."""
    track_rear_m: float = 1.50
    """Rear track width, m: F3 rear tracks are slightly narrower than the front."""
    wheel_radius_front_m: float = 0.270
    """Front loaded radius, m: 13-inch F3 front slick of about 540 mm diameter; the rear
    radius is Table 3's R_w = 0.2785 m."""
    roll_stiffness_front: float = 0.55
    """Front share of the roll stiffness, -: lateral load transfer split; race cars run a
    slightly stiffer front for stability (Milliken & Milliken 1995, ch. 18)."""
    load_transfer_tau_s: float = 0.06
    """Lag of the load transfer behind the accelerations, s: stands for the pitch/roll
    dynamics of stiff race suspension (natural frequencies of ~3-5 Hz, well damped)."""

    # --- wheels, brakes, rolling resistance ----------------------------------------------------
    wheel_inertia_front_kgm2: float = 0.55
    """Spin inertia of one front wheel with tyre, disc and hub, kg m^2 (13-inch race wheel)."""
    wheel_inertia_rear_kgm2: float = 0.80
    """Spin inertia of one rear wheel with tyre, disc, hub and half shaft, kg m^2."""
    engine_inertia_kgm2: float = 0.09
    """Crank, flywheel and clutch inertia, kg m^2 (2.0 l racing four-cylinder); reflected to
    the rear wheels through the square of the overall ratio when the clutch is closed."""
    brake_torque_max_nm: float = 3300.0
    """Total brake torque at full pedal, N m: about 12 kN at the tyres, i.e. ~2 g at low speed,
    enough to lock the wheels below ~120 km/h and not at top speed (no ABS in F3)."""
    rolling_resistance: float = 0.015
    """Rolling resistance coefficient, - (racing slick on asphalt, 0.010-0.020)."""

    # --- differential -------------------------------------------------------------------------
    lsd_preload_nm: float = 40.0
    """Preload of the clutch-pack limited-slip differential, N m (F3 cars run plated LSDs)."""
    lsd_ramp: float = 0.25
    """Locking torque per unit of axle drive torque, - (ramp-angle effect of a plated LSD)."""
    lsd_omega_radps: float = 0.5
    """Wheel-speed difference over which the locking torque builds up (tanh), rad/s."""

    # --- engine and gearbox -------------------------------------------------------------------
    engine_brake_idle_nm: float = 12.0
    """Engine braking torque at idle with the throttle closed, N m."""
    engine_brake_slope_nmprpm: float = 0.006
    """Increase of engine braking with engine speed, N m per rpm (~47 N m at 7500 rpm,
    about 15 % of peak torque, typical of a high-revving four-cylinder)."""
    rev_limiter_band_rpm: float = 100.0
    """The fuel cut ramps torque to zero over this band below the Table 3 limiter, rpm."""
    shift_time_s: float = 0.03
    """Torque interruption per gear change, s: pneumatic paddle shift (F3: 30-50 ms). Shorter
    than a 40 ms control period, so a requested gear is engaged by the next observation."""

    # --- steering -----------------------------------------------------------------------------
    steer_rate_radps: float = 10.0
    """Rate limit of the steering-wheel angle, rad/s (~570 deg/s: quick human/robot input)."""
    steer_lock_rad: float = 4.2
    """Steering-wheel lock, rad (240 deg each way: F3 road-wheel lock of ~18 deg at 13.5:1)."""
    ackermann: float = 0.4
    """Ackermann fraction, -: 0 parallel steer, 1 full Ackermann; race cars run little."""

    # --- tyres (per wheel; Magic Formula with load sensitivity, Pacejka 2006 ch. 4) ------------
    tire_fz0_front_n: float = 1200.0
    """Nominal load F_z0 of the front slick, N: the narrower front tyre (F3: ~200 mm wide)."""
    tire_fz0_rear_n: float = 1800.0
    """Nominal load F_z0 of the rear slick, N: the wider rear (~240 mm) is sized to the 59 %
    rear weight; scaling stiffness and friction with F_z0 is how MF models tyre width."""
    tire_mu_x: float = 1.55
    """Longitudinal friction at F_z0, -: racing slick, slightly above the lateral value."""
    tire_mu_y: float = 1.50
    """Lateral friction at F_z0, - (racing slick on a rubbered track)."""
    tire_mu_load_sens: float = -0.12
    """d(mu)/d(dfz), dfz = (F_z - F_z0)/F_z0: friction drops 12 % per nominal load added
    (p_Dx2/p_Dy2 of MF, typical slick values -0.05..-0.20)."""
    tire_slip_stiffness: float = 35.0
    """Longitudinal slip stiffness per unit load, 1/- (C_Fk / F_z): peak near kappa = 0.1."""
    tire_cornering_stiffness: float = 50.0
    """p_Ky1: cornering-stiffness scale per nominal load, 1/rad; with p_Ky2 it gives
    C_Fa / F_z ~ 35 /rad at F_z0 and a peak slip angle of ~7 deg, as for race slicks."""
    tire_cornering_load: float = 2.5
    """p_Ky2: load (in F_z0) at which the cornering stiffness saturates, -."""
    tire_shape_x: float = 1.45
    """C_x of the longitudinal Magic Formula, -: a locked slick keeps ~85 % of its peak
    (C = 1.65, the passenger-car value, would keep ~55 %)."""
    tire_shape_y: float = 1.35
    """C_y of the lateral Magic Formula, - (Pacejka 2006: ~1.3)."""
    tire_curv_x: float = 0.0
    """E_x, - (0: symmetric, moderate drop beyond the peak)."""
    tire_curv_y: float = -0.3
    """E_y, - (negative: a sharper peak, as slicks have)."""
    tire_comb_x: float = 9.0
    """B_xa of the combined-slip weighting G_xa = cos(atan(B_xa alpha)), 1/rad."""
    tire_comb_y: float = 8.0
    """B_yk of the combined-slip weighting G_yk = cos(atan(B_yk kappa)), -."""
    tire_relax_m: float = 0.25
    """Lateral relaxation length sigma, m (race slicks: 0.15-0.4 m)."""
    tire_trail_m: float = 0.035
    """Pneumatic trail at zero slip, m (aligning torque M_z = -t(alpha) F_y)."""
    tire_trail_b: float = 23.0
    """B_t of t(alpha) = t0 cos(1.2 atan(B_t alpha)): the trail vanishes at ~9 deg, past
    the peak of the lateral force, so force feedback goes light at the limit."""
    low_speed_mps: float = 3.0
    """Floor of |v| in the slip denominators and relaxation rate, m/s: keeps the tyre
    equations smooth and stable down to standstill (damped low-speed slip)."""
    force_feedback_ref_nm: float = 120.0
    """Front aligning torque reported as force feedback 1.0, N m (FFB clips at +-1)."""

    # --- optional sensor noise (noise_std = 1 scales these) ------------------------------------
    noise_speed_mps: float = 0.05
    """Standard deviation of vx, vy noise at noise_std = 1, m/s."""
    noise_yaw_rate_radps: float = 0.005
    """Standard deviation of yaw-rate noise at noise_std = 1, rad/s."""
    noise_accel_g: float = 0.03
    """Standard deviation of ax, ay noise at noise_std = 1, g."""
    noise_slip_deg: float = 0.2
    """Standard deviation of slip-angle noise at noise_std = 1, deg."""
    noise_ff: float = 0.01
    """Standard deviation of force-feedback noise at noise_std = 1, -."""
    noise_rpm: float = 20.0
    """Standard deviation of rpm noise at noise_std = 1, rpm."""

    def __post_init__(self) -> None:
        if self.substeps < 8:
            raise ValueError(f"substeps must be >= 8 (200 Hz), got {self.substeps}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, int | float) or v != v or abs(v) == float("inf"):
                raise ValueError(f"TargetParams.{f.name} must be a finite number, got {v!r}")
        positive = (
            "track_front_m", "track_rear_m", "wheel_radius_front_m", "load_transfer_tau_s",
            "wheel_inertia_front_kgm2", "wheel_inertia_rear_kgm2", "brake_torque_max_nm",
            "lsd_omega_radps", "rev_limiter_band_rpm", "steer_rate_radps", "steer_lock_rad",
            "tire_fz0_front_n", "tire_fz0_rear_n", "tire_mu_x", "tire_mu_y",
            "tire_slip_stiffness", "tire_cornering_stiffness", "tire_cornering_load",
            "tire_shape_x", "tire_shape_y", "tire_relax_m", "low_speed_mps",
            "force_feedback_ref_nm",
        )  # fmt: skip
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"TargetParams.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.roll_stiffness_front <= 1.0:
            raise ValueError("TargetParams.roll_stiffness_front must lie in [0, 1]")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """Short SHA-256 of the values (with the car's digest it identifies the target sim)."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


TARGET = TargetParams()
"""The default target-simulator car: F3 (Tables 3-5) plus these values."""
