"""Actions: [steer, throttle, brake] in [-1, 1] as deltas on a held absolute control
(Appendix B.3 "controls are applied as deltas"; ACGym `use_relative_actions`, spec section 2).

The held control is kept in physical units, `held` (N, 3) = [steer_wheel_deg, pedal, brake]
with pedal and brake in ACGym's [-1, 1] command units (-1 = released). It starts at
[0, -1, -1]. Each step:

    held_t = clip(held_{t-1} + a_t * [36 deg, 0.48, 0.48], [-240, -1, -1], [240, 1, 1])

36 deg of steering-wheel angle per step is ACGym's 900 deg/s at 25 Hz; 0.48 = 12/25 per step;
240 deg is the F317 lock (steer_map.csv). Pedals map to [0, 1] as (p + 1) / 2 (ACGym
car_control.py; linear: ACGym's nonlinear brake map is not modelled, reference/env.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ActionConfig:
    """How agent actions become the held control."""

    relative: bool = True
    """True: actions are rates (ACGym default). False: the action is the absolute command."""
    steer_rate_deg: float = 36.0
    """Steering-wheel degrees per step at |a| = 1 (ACGym max_steer_rate 900 deg/s / 25 Hz)."""
    pedal_rate: float = 0.48
    """Pedal/brake travel per step in [-1, 1] command units (ACGym 12/25)."""
    steer_lock_deg: float = 240.0
    """Steering-wheel lock of the F317, deg (ACGym steer_map.csv)."""

    def __post_init__(self) -> None:
        for name in ("steer_rate_deg", "pedal_rate", "steer_lock_deg"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise ValueError(f"ActionConfig.{name} must be a number > 0, got {value!r}")
            if not np.isfinite(value):
                raise ValueError(f"ActionConfig.{name} must be finite, got {value!r}")


ACT_DIM = 3
"""[steer, throttle, brake]: the action's size (Appendix B.3)."""

ACTION_SEMANTICS = "acgym-delta-v1"
"""Name of this action convention in dataset manifests (pia.store `action_semantics`):
[steer, throttle, brake] deltas in [-1, 1] on the held control, as above."""

INITIAL_HELD = np.array([0.0, -1.0, -1.0])
"""Centred steering, pedals released (ACGym `current_actions` at reset)."""


def as_array(action) -> np.ndarray:
    """The action as a float64 array; ValueError naming it if it is not numeric."""
    try:
        return np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"action must be numeric [steer, throttle, brake], got {action!r}"
        ) from None


def validate(action: np.ndarray, num_cars: int) -> np.ndarray:
    """Actions as float64 (N, 3); ValueError on a wrong shape or a non-finite value.

    Finite values outside [-1, 1] are clipped (as ACGym clips), not rejected.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"action must be numeric [steer, throttle, brake], got {action!r}"
        ) from None
    if a.shape == (3,) and num_cars == 1:
        a = a[None]
    if a.shape != (num_cars, 3):
        raise ValueError(f"action must have shape ({num_cars}, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"non-finite action {a[tuple(bad)]} at car {bad[0]}, channel {bad[1]}")
    return np.clip(a, -1.0, 1.0)


def integrate(held: np.ndarray, action: np.ndarray, cfg: ActionConfig) -> np.ndarray:
    """The new held control (N, 3) [steer_wheel_deg, pedal, brake] from clipped actions (N, 3)."""
    lo = np.array([-cfg.steer_lock_deg, -1.0, -1.0])
    hi = -lo
    if cfg.relative:
        rate = np.array([cfg.steer_rate_deg, cfg.pedal_rate, cfg.pedal_rate])
        return np.clip(held + action * rate, lo, hi)
    return action * hi


def to_control(held: np.ndarray, gear: np.ndarray) -> np.ndarray:
    """Dynamics control (N, 4) [delta_cmd_rad, throttle 0..1, brake 0..1, gear]
    (pia.dynamics.protocol.CONTROL_FIELDS) from the held command."""
    return np.stack(
        [np.deg2rad(held[:, 0]), 0.5 * (held[:, 1] + 1.0), 0.5 * (held[:, 2] + 1.0), gear],
        axis=-1,
    )


def to_action(target_held: np.ndarray, held: np.ndarray, cfg: ActionConfig) -> np.ndarray:
    """The action (N, 3) that moves `held` towards `target_held` as far as one step allows
    (used by the reference driver, which plans absolute controls)."""
    lo = np.array([-cfg.steer_lock_deg, -1.0, -1.0])
    target = np.clip(target_held, lo, -lo)
    if cfg.relative:
        rate = np.array([cfg.steer_rate_deg, cfg.pedal_rate, cfg.pedal_rate])
        return np.clip((target - held) / rate, -1.0, 1.0)
    return target / -lo
