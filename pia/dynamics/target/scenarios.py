"""Driving scenarios for any Dynamics model: physics checks, golden files, the sim-to-sim gap.

Each scenario is a closed loop over a batch of cars (controller -> step -> telemetry ->
automatic gearbox), so the ODE and the target simulator can be driven the same way
(tests/test_target_physics.py, pia.golden.target, reference/sim_gap.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from typing import NamedTuple

import numpy as np

from pia.dynamics.gearbox import shift, start_gear
from pia.dynamics.protocol import CONTROL_DT_S, Dynamics, Telemetry

Controller = Callable[[int, Telemetry], np.ndarray]
"""(step index, telemetry) -> (N, 3) [delta_cmd_rad, throttle, brake]; the gear is automatic."""


class Run(NamedTuple):
    """A recorded closed-loop run of N cars over T control periods."""

    controls: np.ndarray  # (T, N, 4) the controls applied, gear included
    states: np.ndarray  # (T + 1, N, D)
    speed_mps: np.ndarray  # (T + 1, N)
    ax_g: np.ndarray  # (T + 1, N)
    ay_g: np.ndarray  # (T + 1, N)
    rpm: np.ndarray  # (T + 1, N)
    gear: np.ndarray  # (T + 1, N) engaged gear reported by the model

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.states.shape[0]) * CONTROL_DT_S


def run(
    dyn: Dynamics,
    speed_mps: np.ndarray,
    controller: Controller,
    steps: int,
    grip: float | np.ndarray = 1.0,
    params=None,
) -> Run:
    """Drive N cars from (0, 0, heading 0) at `speed_mps` (N,) for `steps` periods."""
    speed = np.asarray(speed_mps, dtype=np.float64)
    n = speed.shape[0]
    params = params if params is not None else dyn.params
    zeros = np.zeros(n)
    state = dyn.initial_state(zeros, zeros, zeros, speed)
    gear = start_gear(params, speed)
    control = np.zeros((n, 4))
    control[:, 3] = gear
    grip_a = np.broadcast_to(np.asarray(grip, dtype=np.float64), (n,))
    tel = dyn.telemetry(state, control, grip_a)
    states, controls, tels = [state], [], [tel]
    for t in range(steps):
        control = np.empty((n, 4))
        control[:, :3] = controller(t, tel)
        control[:, 3] = gear
        state = dyn.step(state, control, grip_a)
        tel = dyn.telemetry(state, control, grip_a)
        gear = shift(gear, tel.rpm, control[:, 1])
        states.append(state)
        controls.append(control)
        tels.append(tel)
    return Run(
        controls=np.stack(controls),
        states=np.stack(states),
        speed_mps=np.stack([t.speed_mps for t in tels]),
        ax_g=np.stack([t.ax_g for t in tels]),
        ay_g=np.stack([t.ay_g for t in tels]),
        rpm=np.stack([t.rpm for t in tels]),
        gear=np.stack([np.asarray(t.gear, dtype=np.float64) for t in tels]),
    )


def replay(dyn: Dynamics, state0: np.ndarray, controls: np.ndarray, grip) -> np.ndarray:
    """States (T + 1, N, D) under recorded controls (T, N, 4), gear included (open loop)."""
    states = [state0]
    for u in controls:
        states.append(dyn.step(states[-1], u, grip))
    return np.stack(states)


# --- controllers ------------------------------------------------------------------------------


def constant(delta_cmd_rad, throttle, brake) -> Controller:
    """The same pedal/steering command every period (each scalar or (N,))."""

    def ctrl(t: int, tel: Telemetry) -> np.ndarray:
        n = tel.vx_mps.shape[0]
        return np.stack(np.broadcast_arrays(delta_cmd_rad, throttle, brake, np.zeros(n))[:3], 1)

    return ctrl


def cruise(speed_mps, delta_cmd_rad, ramp_s: float = 2.0) -> Controller:
    """Hold `speed_mps` (scalar or (N,)) with a PI throttle/brake loop while the steering ramps
    (over ramp_s) to a fixed angle per car: the steady-state cornering test (constant-speed
    method of SAE J266)."""
    speed_mps, delta = np.broadcast_arrays(
        np.asarray(speed_mps, dtype=np.float64), np.asarray(delta_cmd_rad, dtype=np.float64)
    )
    integ = np.zeros_like(delta)

    def ctrl(t: int, tel: Telemetry) -> np.ndarray:
        err = speed_mps - tel.vx_mps
        integ[:] = np.clip(integ + err * CONTROL_DT_S, -5.0, 5.0)
        pedal = 0.3 + 0.5 * err + 0.3 * integ
        ramp = min(1.0, (t + 1) * CONTROL_DT_S / ramp_s)
        return np.stack(
            [delta * ramp, np.clip(pedal, 0.0, 1.0), np.clip(-0.2 * err, 0.0, 1.0)], axis=1
        )

    return ctrl


def smooth_random_controls(rng: np.random.Generator, n: int, steps: int) -> np.ndarray:
    """(steps, n, 3) random but drivable commands: steering an Ornstein-Uhlenbeck process
    (+-1.5 rad at the wheel, ~1 s correlation), throttle/brake alternating phases."""
    steer = np.zeros((steps, n))
    s = np.zeros(n)
    theta = CONTROL_DT_S / 1.0
    for t in range(steps):
        s = s - theta * s + 0.6 * np.sqrt(2 * theta) * rng.standard_normal(n)
        steer[t] = np.clip(s, -1.5, 1.5)
    phase = np.cumsum(rng.random((steps, n)) < CONTROL_DT_S / 1.5, axis=0) % 3  # (T, n)
    level = rng.uniform(0.3, 1.0, (steps, n))
    throttle = np.where(phase != 2, level, 0.0)
    brake = np.where(phase == 2, 0.6 * level, 0.0)
    return np.stack([steer, throttle, brake], axis=2)


def fleet(groups: list[tuple[int, Controller]]) -> Controller:
    """One controller over consecutive groups of cars (n_i cars each driven by its own
    controller), so different scenarios share one batched run."""
    bounds = np.cumsum([0] + [n for n, _ in groups])

    def ctrl(t: int, tel: Telemetry) -> np.ndarray:
        out = []
        for (_, c), lo, hi in zip(groups, bounds[:-1], bounds[1:], strict=True):
            sub = Telemetry(**{f.name: getattr(tel, f.name)[lo:hi] for f in fields(tel)})
            out.append(c(t, sub))
        return np.concatenate(out, axis=0)

    return ctrl


def scripted(commands: np.ndarray) -> Controller:
    """Replay (T, N, 3) commands (pedals and steering; the gear stays automatic)."""

    def ctrl(t: int, tel: Telemetry) -> np.ndarray:
        return commands[t]

    return ctrl
