"""The dynamics protocol: what the racing environment asks of any vehicle model.

ODE, simplified ODE and the target simulator implement it, so the environment never
branches on which model it drives (Section 3.3: "replace only the dynamics step").
All arrays are batched over a leading axis of N cars and float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

CONTROL_FIELDS = ("delta_cmd_rad", "throttle", "brake", "gear")
"""Control u = [delta_cmd, D, B, G] (Appendix C): steering-wheel angle (rad), throttle and
brake in [0, 1], gear in {1..6}. One control is held for one 25 Hz period (40 ms)."""

CONTROL_DT_S = 0.04
"""Control period, s: 25 Hz, as ACGym and Appendix C."""


def steps_covering(seconds: float) -> int:
    """The fewest control periods that last at least `seconds` (1e-9 s of float slack)."""
    return math.ceil(seconds / CONTROL_DT_S - 1e-9)


RPM_PER_RADPS = 60.0 / (2.0 * np.pi)
"""C.5: converts rad/s to rpm (every dynamics' engine speed)."""

GRIP_RANGE = (0.0, 2.0)
"""Grip multipliers every dynamics accepts (exclusive low, inclusive high); the surfaces use
0.86..1.00, the ODE grip family 0.5..1.2 at most."""


@dataclass(frozen=True)
class Telemetry:
    """What the observation needs from the dynamics, each array of shape (N,) unless noted."""

    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    vx_mps: np.ndarray
    """Body-frame forward velocity."""
    vy_mps: np.ndarray
    """Body-frame lateral velocity (positive to the left)."""
    yaw_rate_radps: np.ndarray
    ax_g: np.ndarray
    """Longitudinal acceleration, g."""
    ay_g: np.ndarray
    """Lateral acceleration, g (positive to the left)."""
    rpm: np.ndarray
    gear: np.ndarray
    """Engaged gear, 1..6."""
    slip_angle_deg: np.ndarray
    """(N, 4) slip angles of fl, fr, rl, rr, deg."""
    force_feedback: np.ndarray
    """Steering force-feedback proxy, dimensionless, about [-1, 1]."""
    steer_wheel_deg: np.ndarray
    """Steering-wheel angle actually applied, deg."""

    @property
    def speed_mps(self) -> np.ndarray:
        return np.hypot(self.vx_mps, self.vy_mps)


class Dynamics(Protocol):
    """A batched vehicle model. State is a float64 array (N, state_dim) so the environment
    can slice, copy and reset cars by indexing."""

    name: str
    state_dim: int

    def initial_state(
        self, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, speed_mps: np.ndarray
    ) -> np.ndarray:
        """States (N, state_dim) at the given poses, moving straight ahead at `speed_mps`."""
        ...

    def step(self, state: np.ndarray, control: np.ndarray, grip: np.ndarray) -> np.ndarray:
        """Advance every car by one control period (CONTROL_DT_S) under control (N, 4) and
        surface grip multiplier (N,)."""
        ...

    def telemetry(self, state: np.ndarray, control: np.ndarray, grip: np.ndarray) -> Telemetry:
        """Telemetry of the cars in `state` under the control held over the last period."""
        ...

    def params_digest(self) -> str:
        """Hash of the model's parameters, recorded in dataset manifests."""
        ...
