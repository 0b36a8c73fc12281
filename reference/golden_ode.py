"""Seeded generator of the ODE golden trajectories (golden/ode/<model>/<scenario>.npz + .json).

    python reference/golden_ode.py --regen   # (re)write every golden file
    python reference/golden_ode.py           # compare the current code with the stored files

Each scenario of pia.dynamics._scenarios is driven closed-loop by its deterministic driver
(seeded where random) for both the full ("ode") and the simplified ("ode_simplified") model.
The .npz holds states (T+1, N, 6), controls (T, N, 4) and grip (N,); the JSON sidecar holds
generator, scenario parameters, model, parameter digest, versions, git commit and the
tolerance with its unit and reason. tests/test_ode_golden.py replays the stored controls
open-loop and compares every state at every step.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import numpy as np

from pia.checkpoint import git_commit
from pia.dynamics import ode, ode_simplified
from pia.dynamics._car import LOW_SPEED, STATE_FIELDS
from pia.dynamics._scenarios import (
    FIELD_ATOL,
    GOLDEN_RTOL,
    SCENARIOS,
    replay,
    run_scenario,
    trajectory_mismatch,
)
from pia.params import F3

ROOT = Path(__file__).resolve().parents[1]
GOLDEN_DIR = ROOT / "golden" / "ode"
MODELS = {"ode": ode, "ode_simplified": ode_simplified}
FORMAT = "pia-golden-ode-v1"
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")


def sidecar(model_name: str, scenario, shapes: dict) -> dict:
    return {
        "format": FORMAT,
        "generator": "reference/golden_ode.py --regen",
        "model": model_name,
        "scenario": scenario.to_dict(),
        "params": "pia.params.F3",
        "params_digest": F3.digest(),
        "low_speed": LOW_SPEED.__dict__,
        "arrays": shapes,
        "units": {
            "states": dict(zip(STATE_FIELDS, STATE_UNITS, strict=True)),
            "controls": "[delta_cmd rad (steering wheel), throttle -, brake -, gear -]",
            "grip": "-",
        },
        "tolerance": {
            "atol": dict(zip(STATE_FIELDS, FIELD_ATOL, strict=True)),
            "rtol": GOLDEN_RTOL,
            "unit": "per state field: m, m, rad, m/s, m/s, rad/s; rtol dimensionless",
            "reason": "open-loop replay of the same float64 code; only last-ulp differences of "
            "transcendentals between NumPy builds, grown over the horizon, are tolerated",
        },
        "versions": {"python": platform.python_version(), "numpy": np.__version__},
        "git_commit": git_commit(ROOT),
    }


def regen() -> None:
    for model_name, model in MODELS.items():
        out_dir = GOLDEN_DIR / model_name
        out_dir.mkdir(parents=True, exist_ok=True)
        for sc in SCENARIOS:
            run = run_scenario(model, sc)
            np.savez_compressed(out_dir / f"{sc.name}.npz", **run)
            shapes = {k: list(v.shape) for k, v in run.items()}
            meta = sidecar(model_name, sc, shapes)
            (out_dir / f"{sc.name}.json").write_text(json.dumps(meta, indent=2) + "\n")
            print(f"wrote {out_dir.relative_to(ROOT)}/{sc.name}.npz {shapes['states']}")


def check() -> int:
    failures = 0
    for model_name, model in MODELS.items():
        for sc in SCENARIOS:
            path = GOLDEN_DIR / model_name / f"{sc.name}.npz"
            with np.load(path, allow_pickle=False) as z:
                states, controls, grip = z["states"], z["controls"], z["grip"]
            msg = trajectory_mismatch(
                states, replay(model, states, controls, grip), f"{model_name}/{sc.name}"
            )
            print(msg or f"ok {model_name}/{sc.name}")
            failures += msg is not None
    return failures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regen", action="store_true", help="overwrite the golden files")
    args = ap.parse_args()
    if args.regen:
        regen()
    else:
        sys.exit(1 if check() else 0)


if __name__ == "__main__":
    main()
