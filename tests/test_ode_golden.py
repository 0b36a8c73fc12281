"""Golden trajectories of both ODEs (golden/ode/, written by `reference/golden_ode.py --regen`):
replay the stored controls open-loop and compare every state at every step."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pia.dynamics import ode, ode_simplified
from pia.dynamics._scenarios import SCENARIO_NAMES, replay, trajectory_mismatch
from pia.params import F3

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "ode"
MODELS = {"ode": ode, "ode_simplified": ode_simplified}


def load(model_name: str, scenario: str):
    path = GOLDEN / model_name / f"{scenario}.npz"
    meta = json.loads(path.with_suffix(".json").read_text())
    with np.load(path, allow_pickle=False) as z:
        return meta, z["states"], z["controls"], z["grip"]


@pytest.mark.parametrize("scenario", SCENARIO_NAMES)
@pytest.mark.parametrize("model_name", sorted(MODELS))
def test_golden_trajectory(model_name, scenario):
    meta, states, controls, grip = load(model_name, scenario)
    assert meta["model"] == model_name and meta["scenario"]["name"] == scenario
    assert meta["params_digest"] == F3.digest(), "golden made with other parameters: --regen"
    assert list(states.shape) == meta["arrays"]["states"]
    msg = trajectory_mismatch(states, replay(MODELS[model_name], states, controls, grip),
                              f"{model_name}/{scenario}")  # fmt: skip
    assert msg is None, msg


def test_golden_comparison_can_fail_and_says_where():
    _, states, controls, grip = load("ode", "slalom")
    # a 1 % stronger throttle command from step 100 on must be caught, at step 101
    bumped = controls.copy()
    bumped[100:, :, 1] = np.minimum(bumped[100:, :, 1] * 1.01 + 1e-3, 1.0)
    msg = trajectory_mismatch(states, replay(ode, states, bumped, grip), "ode/slalom")
    assert msg is not None and "first at step 101, car 0, X_m" in msg, msg
    assert "worst at step" in msg
    # the other model does not reproduce this model's trajectory either
    assert trajectory_mismatch(states, replay(ode_simplified, states, controls, grip), "x")


def test_golden_sidecars_carry_provenance_and_tolerance():
    for model_name in MODELS:
        for scenario in SCENARIO_NAMES:
            meta = load(model_name, scenario)[0]
            assert meta["generator"].startswith("reference/golden_ode.py")
            tol = meta["tolerance"]
            assert set(tol) >= {"atol", "rtol", "unit", "reason"}
            assert {"python", "numpy"} <= set(meta["versions"])
