"""Seeded generator of the target-simulator golden trajectories (golden/target/fleet.npz + .json).

    python reference/golden_target.py --regen   # (re)write the golden file
    python reference/golden_target.py           # compare the current code with it

One batched closed-loop run (NumPy reference backend) drives one car per scenario below
through pia.dynamics.target_scenarios (automatic gearbox = pia.dynamics.gearbox.shift). The
.npz holds states (T+1, N, D), controls (T, N, 4) (gear included) and grip (N,); the JSON
sidecar the scenario of each car, the state fields and units, the parameter digests,
versions, git commit and the tolerance with unit and reason. tests/test_target_golden.py
replays the stored controls open loop and compares every state field at every step.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import numpy as np

from pia.checkpoint import git_commit
from pia.dynamics import target_scenarios as sc
from pia.dynamics.target import TargetDynamics
from pia.dynamics.target_model import STATE_FIELDS

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "golden" / "target" / "fleet.npz"
FORMAT = "pia-golden-target-v1"
STEPS = 500
"""20 s at 25 Hz."""
SEED = 20261212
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

ATOL = {"default": 1e-7, "x_m": 1e-6, "y_m": 1e-6}
"""Absolute tolerance per state field (state units, e.g. m, m/s, rad/s, N-free)."""
RTOL = 1e-9
"""Relative tolerance, dimensionless."""


def commands() -> np.ndarray:
    """(STEPS, N, 3) [steer rad, throttle, brake] per car; seeded where random."""
    t = np.arange(STEPS) * 0.04
    n = len(SCENARIOS)
    cmd = np.zeros((STEPS, n, 3))
    names = [s[0] for s in SCENARIOS]
    cmd[:, names.index("launch"), 1] = 1.0
    cmd[:, names.index("braking"), 2] = 1.0
    cmd[:, names.index("standstill")] = [4.2, 0.0, 1.0]
    cmd[:, names.index("slalom")] = np.stack([0.8 * np.sin(np.pi * t), 0.6 + 0 * t, 0 * t], 1)
    rand = [i for i, name in enumerate(names) if name.startswith("random")]
    cmd[:, rand] = sc.smooth_random_controls(np.random.default_rng(SEED), len(rand), STEPS)
    return cmd


def generate() -> dict[str, np.ndarray]:
    dyn = TargetDynamics(backend="numpy")
    names = [s[0] for s in SCENARIOS]
    speed = np.array([s[2] for s in SCENARIOS])
    grip = np.array([s[3] for s in SCENARIOS])
    scripted = sc.scripted(commands())
    cruising = [names.index("cornering"), names.index("cornering_dusty"), names.index("limit")]
    cruise = sc.cruise(speed[cruising], np.array([1.0, 1.0, 1.6]))

    def ctrl(t, tel):
        out = scripted(t, tel).copy()
        sub = sc.Telemetry(**{f: getattr(tel, f)[cruising] for f in tel.__dataclass_fields__})
        out[cruising] = cruise(t, sub)
        return out

    run = sc.run(dyn, speed, ctrl, STEPS, grip)
    return {"states": run.states, "controls": run.controls, "grip": grip}


def mismatch(expected: np.ndarray, actual: np.ndarray) -> str | None:
    """None if (T+1, N, D) trajectories agree within ATOL/RTOL, else where and by how much."""
    names = [s[0] for s in SCENARIOS]
    msgs = []
    for j, field in enumerate(STATE_FIELDS):
        atol = ATOL.get(field, ATOL["default"])
        e, a = expected[:, :, j], actual[:, :, j]
        bad = np.abs(a - e) > atol + RTOL * np.abs(e)
        if bad.any():
            t, car = np.argwhere(bad)[0]
            msgs.append(
                f"{field}: {int(bad.sum())} values off, first at step {t} car {car} "
                f"({names[car]}): {a[t, car]!r} vs golden {e[t, car]!r}, max |diff| "
                f"{np.abs(a - e).max():.3g} (atol {atol:g}, rtol {RTOL:g})"
            )
    return "\n".join(msgs) or None


def replay(golden: dict[str, np.ndarray]) -> np.ndarray:
    dyn = TargetDynamics(backend="numpy")
    return sc.replay(dyn, golden["states"][0], golden["controls"], golden["grip"])


def sidecar(arrays: dict[str, np.ndarray]) -> dict:
    dyn = TargetDynamics(backend="numpy")
    return {
        "format": FORMAT,
        "generator": "reference/golden_target.py --regen",
        "seed": SEED,
        "model": "pia.dynamics.target.TargetDynamics(backend='numpy')",
        "params_digest": dyn.params_digest(),
        "target_params": dyn.target_params.to_dict(),
        "cars": [
            {"name": n, "description": d, "speed0_mps": v, "grip": g} for n, d, v, g in SCENARIOS
        ],
        "arrays": {k: list(v.shape) for k, v in arrays.items()},
        "state_fields": list(STATE_FIELDS),
        "units": {
            "states": "as the suffix of each state field (m, rad, m/s, rad/s, m/s^2, s, g, "
            "rpm, deg); gear fields are gear numbers",
            "controls": "[delta_cmd rad (steering wheel), throttle -, brake -, gear -]",
            "grip": "-",
        },
        "tolerance": {
            "atol": ATOL,
            "rtol": RTOL,
            "unit": "atol in each field's unit; rtol dimensionless",
            "reason": "open-loop replay of the same float64 NumPy code: only last-ulp "
            "differences of transcendentals between NumPy builds, grown over 20 s, are "
            "tolerated; any change of an equation or parameter exceeds them",
        },
        "versions": {"python": platform.python_version(), "numpy": np.__version__},
        "git_commit": git_commit(ROOT),
    }


def load(path: Path = GOLDEN) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in ("states", "controls", "grip")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regen", action="store_true", help="overwrite the golden file")
    args = ap.parse_args()
    if args.regen:
        arrays = generate()
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(GOLDEN, **arrays)
        GOLDEN.with_suffix(".json").write_text(json.dumps(sidecar(arrays), indent=2) + "\n")
        print(f"wrote {GOLDEN.relative_to(ROOT)} {arrays['states'].shape}")
        return
    msg = mismatch(load()["states"], replay(load()))
    print(msg or "ok golden/target/fleet.npz")
    sys.exit(1 if msg else 0)


if __name__ == "__main__":
    main()
