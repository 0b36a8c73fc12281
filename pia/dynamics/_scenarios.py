"""Driving scenarios that lock the ODEs down: the golden trajectories (pia.golden.ode, which
also holds their tolerances) and the physics sanity tests drive the cars through these
closed-loop manoeuvres.

Each scenario starts N cars from given states and, every 25 Hz period, chooses a control from
the current state with a simple deterministic driver (speed-holding throttle, the rpm shift
rule of `gearbox.shift`, scripted or seeded-random steering), then calls the model's `step`.
The result is the full record (states (T+1, N, 6), controls (T, N, 4), grip (N,)), so a test
can replay the controls open-loop and compare every state.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from types import ModuleType

import numpy as np

from pia.dynamics import gearbox
from pia.dynamics.ode import engine_rpm
from pia.dynamics.protocol import CONTROL_DT_S


@dataclass(frozen=True)
class Scenario:
    """One closed-loop manoeuvre (all fields JSON-serialisable, recorded in sidecars)."""

    name: str
    """Identifier, also the golden file stem."""
    description: str
    """What the manoeuvre is and what it checks."""
    steps: int
    """Number of 25 Hz periods."""
    vx0_mps: tuple[float, ...]
    """Initial forward speed of each car (one car per entry), m/s."""
    steer_wheel_rad: float = 0.0
    """Constant steering-wheel angle, rad (amplitude for the slalom)."""
    slalom_hz: float = 0.0
    """If > 0, steering is steer_wheel_rad * sin(2 pi slalom_hz t)."""
    throttle: float = 1.0
    """Constant throttle when no speed target is set."""
    brake: float = 0.0
    """Constant brake."""
    target_speed_mps: float = 0.0
    """If > 0, throttle = clip(0.3 + 0.5 (target - vx), 0, 1) holds this speed."""
    gear0: int = 1
    """Initial gear; the shift rule runs every period when auto_shift is set."""
    auto_shift: bool = True
    """Use gearbox.shift (rpm rule) every period."""
    grip: float = 1.0
    """Surface grip multiplier (pia.params.SURFACE_GRIP)."""
    random_seed: int = -1
    """If >= 0, controls are seeded-random (steer, pedals) and states start spread out."""

    def to_dict(self) -> dict:
        return asdict(self)


SCENARIOS: tuple[Scenario, ...] = (
    Scenario(
        "acceleration",
        "full throttle from 5 m/s through the gears with the rpm shift rule",
        steps=750,
        vx0_mps=(5.0,),
    ),
    Scenario(
        "braking", "full brake from 60 m/s to a stop, no throttle", 125, (60.0,), throttle=0.0,
        brake=1.0, gear0=6,
    ),
    Scenario(
        "cornering",
        "steady cornering at 40 m/s: constant steering wheel 0.8 rad, throttle holds speed",
        200, (40.0,), steer_wheel_rad=0.8, target_speed_mps=40.0, gear0=4,
    ),
    Scenario(
        "cornering_dusty",
        "the cornering manoeuvre on the dusty surface (grip 0.86)",
        200, (40.0,), steer_wheel_rad=0.8, target_speed_mps=40.0, gear0=4, grip=0.86,
    ),
    Scenario(
        "slalom",
        "slalom at 30 m/s: steering wheel 1.5 rad sin(2 pi 0.5 t), throttle holds speed",
        250, (30.0,), steer_wheel_rad=1.5, slalom_hz=0.5, target_speed_mps=30.0, gear0=3,
    ),
    Scenario(
        "start_from_rest",
        "standing start, full throttle, steering wheel 0.5 rad, shift rule",
        150, (0.0,), steer_wheel_rad=0.5,
    ),
    Scenario(
        "limit",
        "high-speed high-steer limit: 70 m/s, steering wheel 5 rad, full throttle, 6th gear",
        100, (70.0,), steer_wheel_rad=5.0, gear0=6,
    ),
    Scenario(
        "random",
        "16 cars from spread-out states under seeded random steering and pedals, shift rule",
        200, (0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, 55.0, 60.0,
              65.0, 70.0),
        random_seed=2026,
    ),
)  # fmt: skip

SCENARIO_NAMES = tuple(s.name for s in SCENARIOS)


def scenario(name: str) -> Scenario:
    for s in SCENARIOS:
        if s.name == name:
            return s
    raise ValueError(f"unknown scenario {name!r}; choose one of {SCENARIO_NAMES}")


Pedals = tuple[np.ndarray, np.ndarray, np.ndarray]


def _driver(sc: Scenario, n: int) -> Callable[[int, np.ndarray], Pedals]:
    """Control law (t, state (N, 6)) -> (steer_wheel_rad, throttle, brake), each (N,)."""
    rng = np.random.default_rng(sc.random_seed) if sc.random_seed >= 0 else None

    def drive(t: int, x: np.ndarray) -> Pedals:
        if rng is not None:
            steer = 8.0 * rng.uniform(-1.0, 1.0, n) * (rng.uniform(size=n) < 0.8)  # <= 34 deg
            throttle = rng.uniform(size=n) * (rng.uniform(size=n) < 0.7)
            brake = rng.uniform(size=n) * (rng.uniform(size=n) < 0.3)
            return steer, throttle, brake
        steer = np.full(n, sc.steer_wheel_rad)
        if sc.slalom_hz > 0.0:
            steer = steer * np.sin(2.0 * np.pi * sc.slalom_hz * t * CONTROL_DT_S)
        if sc.target_speed_mps > 0.0:
            throttle = np.clip(0.3 + 0.5 * (sc.target_speed_mps - x[:, 3]), 0.0, 1.0)
        else:
            throttle = np.full(n, sc.throttle)
        return steer, throttle, np.full(n, sc.brake)

    return drive


def initial_states(sc: Scenario) -> np.ndarray:
    """(N, 6) start states: at the origin heading +X at vx0 (random: spread yaw and vy, r)."""
    n = len(sc.vx0_mps)
    x = np.zeros((n, 6))
    x[:, 3] = sc.vx0_mps
    if sc.random_seed >= 0:
        rng = np.random.default_rng(sc.random_seed + 1)
        x[:, 2] = rng.uniform(-np.pi, np.pi, n)
        x[:, 4] = rng.normal(0.0, 1.0, n)
        x[:, 5] = rng.normal(0.0, 0.3, n)
    return x


def run_scenario(model: ModuleType, sc: Scenario) -> dict[str, np.ndarray]:
    """Drive `model` (pia.dynamics.ode or ode_simplified) through `sc`.

    Each period: the driver picks steering and pedals from the state, the rpm rule picks the
    gear (C.5 rpm of the current state), then the model steps. Returns states (T+1, N, 6),
    controls (T, N, 4) and grip (N,), float64.
    """
    x = initial_states(sc)
    n = x.shape[0]
    grip = np.full(n, sc.grip)
    gear = np.full(n, sc.gear0, dtype=np.int64)
    drive = _driver(sc, n)
    states = np.empty((sc.steps + 1, n, 6))
    controls = np.empty((sc.steps, n, 4))
    states[0] = x
    for t in range(sc.steps):
        steer, throttle, brake = drive(t, x)
        if sc.auto_shift:
            gear = gearbox.shift(gear, engine_rpm(x[:, 3], gear), throttle)
        controls[t] = np.stack([steer, throttle, brake, gear.astype(np.float64)], axis=-1)
        x = model.step(x, controls[t], None, grip)
        states[t + 1] = x
    return {"states": states, "controls": controls, "grip": grip}


def replay(model: ModuleType, states: np.ndarray, controls: np.ndarray, grip: np.ndarray):
    """Open-loop replay: from states[0], apply the recorded controls; returns (T+1, N, 6)."""
    out = np.empty_like(states)
    out[0] = x = states[0]
    for t in range(controls.shape[0]):
        x = model.step(x, controls[t], None, grip)
        out[t + 1] = x
    return out
