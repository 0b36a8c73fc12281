"""The rpm-based automatic gearbox used by the environment and the golden scenarios.

The paper's control includes the gear G (Appendix C) but says nothing of how it is chosen;
ACGym's agents drive with an automatic box. Rule (batched, one gear per call):
upshift when rpm >= upshift_rpm (and, if a throttle is given, the driver is on it), downshift
when rpm <= downshift_rpm, gears clipped to 1..6.

Thresholds (reference/ode.md, "gearbox"): with the Table 5 torque map the wheel force of
gear g, T(rpm) g_i, falls below that of gear g+1 at the same road speed between ~6300 rpm
(5 -> 6, ratio step 1.17) and ~7000 rpm (1 -> 2, ratio step 1.33); the power peak
T(rpm) rpm is at ~6000 rpm and the limiter is 7500 rpm (Table 3). Upshifting at 7000 rpm
keeps the car at or above the force crossover in every gear and off the limiter.
After an upshift at 7000 rpm the engine lands at >= 7000 / 1.33 = 5270 rpm, so a downshift
threshold of 4500 rpm leaves hysteresis (no hunting); a downshift at 4500 rpm lands at
<= 4500 * 1.33 = 5980 rpm, below the upshift point.
"""

from __future__ import annotations

import numpy as np

UPSHIFT_RPM = 7000.0
"""Upshift at or above this engine speed, rpm (force crossover / below the 7500 limiter)."""

DOWNSHIFT_RPM = 4500.0
"""Downshift at or below this engine speed, rpm (hysteresis against UPSHIFT_RPM)."""

START_GEAR_RPM = 6500.0
"""A car placed at a speed starts in the lowest gear whose engine speed is below this, rpm
(between the downshift and upshift points, so the box does not shift at once)."""

UPSHIFT_MIN_THROTTLE = 0.05
"""With a throttle given, no upshift below this pedal (no upshift while lifting/braking)."""

NUM_GEARS = 6
"""Forward gears (Table 3 lists six ratios)."""


def shift(
    gear: np.ndarray,
    rpm: np.ndarray,
    throttle: np.ndarray | None = None,
    upshift_rpm: float = UPSHIFT_RPM,
    downshift_rpm: float = DOWNSHIFT_RPM,
) -> np.ndarray:
    """Next gear (int64, same broadcast shape) after one control period.

    Args:
        gear: (N,) engaged gear 1..6 (values outside are clipped first).
        rpm: (N,) engine speed at the current state (C.5, as `ode.engine_rpm`).
        throttle: optional (N,) pedal in [0, 1]; upshifts need >= UPSHIFT_MIN_THROTTLE.
        upshift_rpm, downshift_rpm: thresholds, rpm; downshift_rpm < upshift_rpm.
    """
    if not downshift_rpm < upshift_rpm:
        raise ValueError(f"downshift_rpm {downshift_rpm} must be < upshift_rpm {upshift_rpm}")
    gear_f = np.asarray(gear, dtype=np.float64)
    rpm = np.asarray(rpm, dtype=np.float64)
    if not np.isfinite(gear_f).all():
        raise ValueError("gear is NaN/inf")
    if not np.isfinite(rpm).all():
        raise ValueError("rpm is NaN/inf")
    g = np.clip(np.rint(gear_f), 1, NUM_GEARS).astype(np.int64)
    up = rpm >= upshift_rpm
    if throttle is not None:
        throttle = np.asarray(throttle, dtype=np.float64)
        if not np.isfinite(throttle).all():
            raise ValueError("throttle is NaN/inf")
        up = up & (throttle >= UPSHIFT_MIN_THROTTLE)
    down = rpm <= downshift_rpm
    return np.clip(g + up.astype(np.int64) - down.astype(np.int64), 1, NUM_GEARS)


def start_gear(params, speed_mps) -> np.ndarray:
    """(N,) int: the lowest gear whose C.5 engine speed at |speed_mps| (N,) is below
    START_GEAR_RPM (the top gear if none is): where the env, the target simulator's
    `initial_state` and the golden scenarios start a car."""
    from pia.dynamics.protocol import RPM_PER_RADPS

    ratios = np.asarray(params.gear_ratios) * params.final_drive  # (6,)
    v = np.abs(np.asarray(speed_mps, dtype=np.float64))
    rpm = v[:, None] * ratios[None] / params.wheel_radius_m * RPM_PER_RADPS  # (N, 6)
    ok = rpm < START_GEAR_RPM
    return np.where(ok.any(axis=1), np.argmax(ok, axis=1) + 1, len(ratios)).astype(np.int64)
