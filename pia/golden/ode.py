"""Golden set `ode`: trajectories of the Appendix C ODE and the simplified ODE.

    golden/ode/<model>/<scenario>.npz   states (T+1, N, 6), controls (T, N, 4), grip (N,)

Each scenario of pia.dynamics._scenarios is driven closed loop by its deterministic driver
(seeded where random), for both models ("ode": pia.dynamics.ode, "ode_simplified"). The
inputs of a check are the controls (gear included), the grip and the initial state
states[0]; the test replays the controls open loop (`replay`) and compares every state of
every step within the per-field tolerances below.
"""

from __future__ import annotations

import numpy as np

from pia.golden.compare import tolerance
from pia.golden.files import GoldenFile

MODELS = ("ode", "ode_simplified")
STATE_COLUMNS = ("X_m", "Y_m", "psi_rad", "vx_mps", "vy_mps", "r_radps")
"""The last axis of the stored states: the ODE state of Appendix C.1 (position, yaw, body
velocities, yaw rate), part of the file format (a reordering of the code fails the replay)."""

_WHY = (
    "open-loop replay of the same float64 code: only last-ulp differences of libm/SIMD "
    "transcendentals between NumPy builds, grown over <= 750 steps, are tolerated (a 1e-13 "
    "start perturbation grows to far less; reference/ode.md); any change to the physics "
    "moves states by orders of magnitude more"
)
RTOL = 1e-9
"""Relative part of every state tolerance, dimensionless."""
TOLERANCES = {
    "states:position": tolerance(1e-6, RTOL, "m", _WHY, last_axis=[0, 1]),
    "states:yaw": tolerance(1e-9, RTOL, "rad", _WHY, last_axis=[2]),
    "states:velocity": tolerance(1e-8, RTOL, "m/s", _WHY, last_axis=[3, 4]),
    "states:yaw_rate": tolerance(1e-9, RTOL, "rad/s", _WHY, last_axis=[5]),
}
"""|replayed - golden| <= atol + RTOL |golden| per state field, in the field's unit."""

ARRAY_INFO = {
    "states": {
        "unit": "per field: m, m, rad, m/s, m/s, rad/s",
        "axes": ["step", "car", "field"],
        "labels": {"field": list(STATE_COLUMNS)},
    },
    "controls": {
        "unit": "steering-wheel angle rad, throttle -, brake -, gear -",
        "axes": ["step", "car", "control"],
        "labels": {"control": ["delta_cmd_rad", "throttle", "brake", "gear"]},
    },
    "grip": {"unit": "- (surface grip multiplier)", "axes": ["car"]},
}


def model(name: str):
    """The module of an ODE model (its `step(x, u, params, grip)` is what is replayed)."""
    from pia.dynamics import ode, ode_simplified

    return {"ode": ode, "ode_simplified": ode_simplified}[name]


def replay(name: str, golden: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The stored controls replayed open loop from states[0]: {'states': (T+1, N, 6)}."""
    from pia.dynamics._scenarios import replay as run

    return {"states": run(model(name), golden["states"], golden["controls"], golden["grip"])}


def build() -> list[GoldenFile]:
    from pia.dynamics._car import LOW_SPEED
    from pia.dynamics._scenarios import SCENARIOS, run_scenario
    from pia.params import F3

    files = []
    for name in MODELS:
        for sc in SCENARIOS:
            files.append(
                GoldenFile(
                    path=f"ode/{name}/{sc.name}",
                    description=(
                        f"{sc.description}: {name} (pia.dynamics.{name}) driven closed loop "
                        "by the scenario's driver (pia.dynamics._scenarios), 25 Hz; replay "
                        "the controls from states[0] and compare every state"
                    ),
                    arrays=run_scenario(model(name), sc),
                    inputs=("controls", "grip"),
                    tolerances=TOLERANCES,
                    case={
                        "model": name,
                        "scenario": sc.to_dict(),
                        "initial_state": "states[0]",
                        "params": "pia.params.F3",
                        "params_digest": F3.digest(),
                        "low_speed": LOW_SPEED.__dict__,
                    },
                    array_info=ARRAY_INFO,
                )
            )
    return files
