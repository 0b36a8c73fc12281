"""The reference driver: a classical batched controller for any dynamics on any track.

Steering: pure pursuit on the racing line (look-ahead point at L = max(L_floor, L0 + T v)
ahead along the line; tyre angle delta = atan(2 w_b y / L^2), y the point's lateral offset in
the car frame), times the steering ratio (Table 3) for the steering-wheel angle.
Speed: the curvature-limited profile with braking look-ahead of pia.env.speed_profile,
read `preview_s` ahead; a proportional pedal / brake controller tracks it.
`mu` is the grip/aggressiveness knob (the target simulator or a low-grip surface needs less).
It outputs ACGym actions (deltas), so it drives the environment exactly as an agent does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pia.env import actions as act
from pia.env.core import RacingCore
from pia.env.speed_profile import reference_speed
from pia.params import F3, CarParams
from pia.track.curves import PeriodicInterp


@dataclass(frozen=True)
class DriverConfig:
    """Reference-driver gains and limits."""

    mu: float = 1.05
    """Lateral friction coefficient assumed by the speed profile (aggressiveness), -: 85 %
    of the ODE's front-axle peak (Table 4, D_f = 1.242), the axle that limits cornering."""
    mu_brake: float = 0.9
    """Longitudinal deceleration coefficient of the braking look-ahead, -."""
    v_max_mps: float = 75.0
    """Speed cap of the profile, m/s."""
    lookahead_min_m: float = 6.0
    """Pure-pursuit look-ahead at rest, m."""
    lookahead_time_s: float = 0.45
    """Look-ahead grows by this time times the speed, s."""
    lookahead_floor_m: float = 0.0
    """The look-ahead is never shorter than this, m (0: L0 + T v alone, the default). From a
    grid slot off the racing line a 6 m look-ahead at rest asks for full lock before the car
    moves (the oval's slot is 6.2 m off the line: lock in 6 steps on the ODE, 10 on the
    target simulator); a floor of 15 m merges over tens of metres, as a driver leaving a grid
    slot does, and leaves driving above (floor - L0) / T = 20 m/s unchanged."""
    preview_s: float = 0.5
    """The target speed is read this far ahead along the line (pedal lag), s."""
    throttle_gain_per_mps: float = 0.5
    """Throttle per m/s below the target speed."""
    brake_gain_per_mps: float = 0.25
    """Brake per m/s above the target speed."""
    grip: float = 1.0
    """Surface grip multiplier the driver assumes: scales the rear tyre capacities of its
    traction limit (set it with `mu` for low-grip surfaces or another car), -."""
    off_line_m: float = 1.5
    """Beyond this distance from the racing line the target speed is cut (recovery), m."""
    off_line_slowdown_per_m: float = 0.1
    """Fraction of target speed removed per metre beyond `off_line_m` (at most half), 1/m."""
    traction_margin: float = 0.8
    """Traction control: the drive force is kept below this share of what the rear axle's
    friction ellipse leaves after the cornering force (Appendix C.7), -."""


class ReferenceDriver:
    """Pure pursuit + speed profile for all cars of a `RacingCore` (batched)."""

    def __init__(self, track, cfg: DriverConfig | None = None, params: CarParams = F3):
        self.cfg = cfg or DriverConfig()
        self.params = params
        rl = track.raceline
        self._s = np.asarray(rl.s_m, dtype=np.float64)  # (M,)
        self._xy = np.asarray(rl.xy, dtype=np.float64)  # (M, 2)
        self._len = float(rl.length_m)
        ds = float(np.median(np.diff(self._s)))
        c = self.cfg
        self.v_ref_mps = reference_speed(rl.curvature_1pm, ds, c.mu, c.mu_brake, c.v_max_mps)
        # np.interp(period=lap) of the line and the profile, tables built once (bit-identical)
        self._line = PeriodicInterp(self._s, (self._xy[:, 0], self._xy[:, 1]), self._len)
        self._profile = PeriodicInterp(self._s, (self.v_ref_mps,), self._len)

    def target_speed(self, raceline_s_m: np.ndarray) -> np.ndarray:
        """Speed profile (N,) at racing-line arclengths, m/s."""
        return self._profile(raceline_s_m % self._len)[0]

    def controls(self, core: RacingCore) -> np.ndarray:
        """Absolute commands (N, 3) [steer_wheel_deg, pedal, brake] in [-1, 1] units."""
        c, p, st = self.cfg, self.params, core.state
        tel = st.tel
        v = tel.speed_mps  # (N,)
        look = np.maximum(c.lookahead_floor_m, c.lookahead_min_m + c.lookahead_time_s * v)
        s_t = (st.raceline_s_m + look) % self._len
        tx, ty = self._line(s_t)
        dx, dy = tx - tel.x_m, ty - tel.y_m
        cy, sy = np.cos(tel.yaw_rad), np.sin(tel.yaw_rad)
        lat = -sy * dx + cy * dy  # (N,) target offset to the left in the car frame
        dist2 = np.maximum(dx**2 + dy**2, 1e-6)
        delta_rad = np.arctan(2.0 * p.wheelbase_m * lat / dist2)  # pure pursuit
        steer_deg = np.rad2deg(delta_rad) * p.steer_ratio
        v_target = self.target_speed(st.raceline_s_m + c.preview_s * v)
        off = np.maximum(np.abs(st.gap_m) - c.off_line_m, 0.0)
        v_target = v_target * np.clip(1.0 - c.off_line_slowdown_per_m * off, 0.5, 1.0)
        err = v_target - v
        throttle = np.minimum(
            np.clip(c.throttle_gain_per_mps * err, 0.0, 1.0), self.traction_limit(tel, st.gear)
        )
        brake = np.clip(-c.brake_gain_per_mps * err, 0.0, 1.0)
        return np.stack([steer_deg, 2.0 * throttle - 1.0, 2.0 * brake - 1.0], axis=-1)

    def traction_limit(self, tel, gear: np.ndarray) -> np.ndarray:
        """Largest throttle (N,) whose drive force fits in the rear friction ellipse
        (Appendix C.3-C.7 estimates): F_x <= margin D_rx F_zr sqrt(1 - (F_yr / D_ry F_zr)^2),
        F_yr = m a_y l_f / w_b the rear axle's share of the measured lateral acceleration.
        Without it full throttle out of a slow corner spins the rear-drive car."""
        p, c = self.params, self.cfg
        fz_r = (
            p.mass_kg * p.gravity_mps2 * p.lf_m / p.wheelbase_m
            + 0.5
            * (
                p.air_density_kgpm3
                * p.downforce_coeff
                * p.ref_area_m2
                * (1 - p.front_downforce_split)
            )
            * tel.vx_mps**2
        )
        fy_r = p.mass_kg * np.abs(tel.ay_g) * p.gravity_mps2 * p.lf_m / p.wheelbase_m
        ky = np.minimum(fy_r / (c.grip * p.tire_rear.D * fz_r), 1.0)
        fx_max = c.traction_margin * c.grip * p.long_capacity_rear * fz_r * np.sqrt(1.0 - ky**2)
        ratio = np.asarray(p.gear_ratios)[np.clip(gear.astype(int), 1, 6) - 1] * p.final_drive
        torque = np.interp(tel.rpm, p.torque_map_rpm, p.torque_map_nm)
        f_full = np.maximum(torque * ratio / p.wheel_radius_m, 1.0)
        return np.clip(fx_max / f_full, 0.0, 1.0)

    def act(self, core: RacingCore) -> np.ndarray:
        """Environment actions (N, 3) that move the held command towards `controls`."""
        return act.to_action(self.controls(core), core.state.held, core.cfg.actions)

    def act_noisy(
        self, core: RacingCore, rng: np.random.Generator, noise_std: float = 0.1
    ) -> np.ndarray:
        """`act` plus Gaussian action noise (N, 3), clipped to [-1, 1]: the pipeline's fast
        'reference driver + noise' dataset generator."""
        a = self.act(core)
        return np.clip(a + noise_std * rng.standard_normal(a.shape), -1.0, 1.0)


def drive(
    core: RacingCore, policy, max_steps: int, max_laps: int | None = None, reset: bool = True
) -> list[dict]:
    """Run `policy(core) -> actions (N, 3)` on every car until it is done, has completed
    `max_laps` laps, or `max_steps` steps have passed; returns each car's final info."""
    if reset:
        core.reset()
    final: list[dict | None] = [None] * core.n
    for _ in range(max_steps):
        st = core.state
        active = st.reason == 0
        if max_laps is not None:
            active &= st.lap_count < max_laps
        for i in np.flatnonzero(~active):
            if final[i] is None:  # the info when the car finished, not after it coasted on
                final[i] = core.info(i)
        if not active.any():
            break
        core.step(np.where(active[:, None], policy(core), 0.0))
    return [f if f is not None else core.info(i) for i, f in enumerate(final)]
