"""Golden set `target`: trajectories of the target simulator (its float64 NumPy backend).

    golden/target/fleet.npz   states (T+1, N, 39), controls (T, N, 4), grip (N,)

One batched closed-loop run drives one car per scenario of `SCENARIOS` for 20 s through
pia.dynamics.target.scenarios (automatic gearbox = pia.dynamics.gearbox.shift). The inputs
of a check are the controls (gear included), the grip and states[0]; the test replays the
controls open loop and compares every state field at every step.
"""

from __future__ import annotations

import numpy as np

from pia.golden.compare import tolerance
from pia.golden.files import GoldenFile

STEPS = 500
"""20 s at 25 Hz."""
SEED = 20261212
"""Seed of the random commands."""
KMH = 1 / 3.6

SCENARIOS = (
    ("launch", "full throttle from rest through the gears", 0.0, 1.0),
    ("braking", "full brake from 250 km/h: lock-up below ~100 km/h, then at rest", 250 * KMH, 1.0),
    ("cornering", "steady left turn at 120 km/h, steering wheel 1.0 rad", 120 * KMH, 1.0),
    ("cornering_dusty", "the cornering run on the dusty surface (Appendix B.2)", 120 * KMH, 0.86),
    ("slalom", "0.5 Hz +-0.8 rad slalom from 30 m/s, throttle 0.6", 30.0, 1.0),
    ("limit", "200 km/h with 1.6 rad of steering: at the grip limit", 200 * KMH, 1.0),
    ("standstill", "at rest, full lock and full brake: must not move", 0.0, 1.0),
    ("random_0", "seeded smooth random commands from 20 m/s", 20.0, 1.0),
    ("random_1", "seeded smooth random commands from 40 m/s, green surface", 40.0, 0.94),
    ("random_2", "seeded smooth random commands from 5 m/s", 5.0, 1.0),
)
"""(name, description, initial speed m/s, grip) of each car."""
NAMES = tuple(s[0] for s in SCENARIOS)

_WHY = (
    "open-loop replay of the same float64 NumPy code: only last-ulp differences of "
    "transcendentals between NumPy builds, grown over 20 s, are tolerated; any change of an "
    "equation or parameter exceeds them"
)
RTOL = 1e-9
"""Relative part of every state tolerance, dimensionless."""


def tolerances() -> dict[str, dict]:
    """x, y to 1e-6 m; every other field to 1e-7 in its unit; RTOL relative."""
    from pia.dynamics.target.model import STATE_FIELDS

    pos = [STATE_FIELDS.index("x_m"), STATE_FIELDS.index("y_m")]
    rest = [i for i in range(len(STATE_FIELDS)) if i not in pos]
    return {
        "states:position": tolerance(1e-6, RTOL, "m", _WHY, last_axis=pos),
        "states:other": tolerance(
            1e-7, RTOL, "each field's unit (suffix of its label); gears: gear numbers", _WHY,
            last_axis=rest,
        ),
    }  # fmt: skip


def commands() -> np.ndarray:
    """(STEPS, N, 3) [steer rad, throttle, brake] per car; seeded where random."""
    from pia.dynamics.target import scenarios as sc

    t = np.arange(STEPS) * 0.04
    cmd = np.zeros((STEPS, len(SCENARIOS), 3))
    cmd[:, NAMES.index("launch"), 1] = 1.0
    cmd[:, NAMES.index("braking"), 2] = 1.0
    cmd[:, NAMES.index("standstill")] = [4.2, 0.0, 1.0]
    cmd[:, NAMES.index("slalom")] = np.stack([0.8 * np.sin(np.pi * t), 0.6 + 0 * t, 0 * t], 1)
    rand = [i for i, name in enumerate(NAMES) if name.startswith("random")]
    cmd[:, rand] = sc.smooth_random_controls(np.random.default_rng(SEED), len(rand), STEPS)
    return cmd


def dynamics():
    """The float64 reference backend the files are made with."""
    from pia.dynamics.target import TargetDynamics

    return TargetDynamics(backend="numpy")


def generate() -> dict[str, np.ndarray]:
    """The closed-loop run: cornering cars hold their speed (cruise), the rest replay
    `commands()`."""
    from pia.dynamics.target import scenarios as sc

    speed = np.array([s[2] for s in SCENARIOS])
    grip = np.array([s[3] for s in SCENARIOS])
    scripted = sc.scripted(commands())
    cruising = [NAMES.index("cornering"), NAMES.index("cornering_dusty"), NAMES.index("limit")]
    cruise = sc.cruise(speed[cruising], np.array([1.0, 1.0, 1.6]))

    def ctrl(t, tel):
        out = scripted(t, tel).copy()
        sub = sc.Telemetry(**{f: getattr(tel, f)[cruising] for f in tel.__dataclass_fields__})
        out[cruising] = cruise(t, sub)
        return out

    run = sc.run(dynamics(), speed, ctrl, STEPS, grip)
    return {"states": run.states, "controls": run.controls, "grip": grip}


def replay(golden: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The stored controls replayed open loop from states[0]: {'states': (T+1, N, D)}."""
    from pia.dynamics.target import scenarios as sc

    states = sc.replay(dynamics(), golden["states"][0], golden["controls"], golden["grip"])
    return {"states": states}


def build() -> list[GoldenFile]:
    from pia.dynamics.target.model import STATE_FIELDS

    dyn = dynamics()
    return [
        GoldenFile(
            path="target/fleet",
            description=(
                "one car per scenario (case.cars), 20 s closed loop at 25 Hz through "
                "pia.dynamics.target.scenarios with the automatic gearbox, on "
                "TargetDynamics(backend='numpy'); replay the controls from states[0] and "
                "compare every state field"
            ),
            arrays=generate(),
            inputs=("controls", "grip"),
            tolerances=tolerances(),
            case={
                "seed": SEED,
                "model": "pia.dynamics.target.TargetDynamics(backend='numpy')",
                "initial_state": "states[0]",
                "params_digest": dyn.params_digest(),
                "target_params": dyn.target_params.to_dict(),
                "cars": [
                    {"name": n, "description": d, "speed0_mps": v, "grip": g}
                    for n, d, v, g in SCENARIOS
                ],
            },
            array_info={
                "states": {
                    "unit": "per field, as its suffix (m, rad, m/s, rad/s, m/s^2, s, g, rpm, "
                    "deg); gear fields are gear numbers",
                    "axes": ["step", "car", "field"],
                    "labels": {"car": list(NAMES), "field": list(STATE_FIELDS)},
                },
                "controls": {
                    "unit": "steering-wheel angle rad, throttle -, brake -, gear -",
                    "axes": ["step", "car", "control"],
                    "labels": {
                        "car": list(NAMES),
                        "control": ["delta_cmd_rad", "throttle", "brake", "gear"],
                    },
                },
                "grip": {
                    "unit": "- (surface grip multiplier)",
                    "axes": ["car"],
                    "labels": {"car": list(NAMES)},
                },
            },
        )
    ]
