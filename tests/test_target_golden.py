"""Golden trajectories of the target simulator, and the guarantee that it is not the ODE."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from pia.dynamics import target_scenarios as sc
from pia.dynamics.ode import OdeDynamics
from pia.dynamics.target import TargetDynamics
from pia.dynamics.target_model import IDX

ROOT = Path(__file__).resolve().parents[1]


def _generator():
    spec = importlib.util.spec_from_file_location(
        "golden_target", ROOT / "reference/golden_target.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


gt = _generator()


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    return gt.load()


def test_sidecar_describes_the_file(golden):
    meta = json.loads(gt.GOLDEN.with_suffix(".json").read_text())
    assert meta["format"] == gt.FORMAT
    assert meta["arrays"]["states"] == list(golden["states"].shape)
    assert meta["params_digest"] == TargetDynamics().params_digest(), (
        "parameters changed since the golden file was written: review, then "
        "python reference/golden_target.py --regen"
    )
    assert [c["name"] for c in meta["cars"]] == [s[0] for s in gt.SCENARIOS]
    assert {"atol", "rtol", "unit", "reason"} <= set(meta["tolerance"])


def test_replay_matches_golden(golden):
    msg = gt.mismatch(golden["states"], gt.replay(golden))
    assert msg is None, msg


def test_mismatch_reports_where_and_by_how_much(golden):
    states = golden["states"].copy()
    states[7, 2, IDX["vy_mps"]] += 1e-3
    msg = gt.mismatch(golden["states"], states)
    assert msg is not None and "vy_mps" in msg and "step 7 car 2" in msg and "cornering" in msg


def test_target_differs_measurably_from_the_ode(golden):
    """The golden controls replayed on the ODE from the same pose and speed end elsewhere.

    The gap is the point of the target simulator (issue 5): if it ever became a copy of the
    ODE this fails. Thresholds: 1 m of position or 0.5 m/s of speed after 20 s on every
    scenario that moves (the standstill car stays at rest in both).
    """
    s0 = golden["states"][0]
    ode = OdeDynamics()
    x0 = ode.initial_state(
        s0[:, IDX["x_m"]], s0[:, IDX["y_m"]], s0[:, IDX["yaw_rad"]], s0[:, IDX["vx_mps"]]
    )
    ode_states = sc.replay(ode, x0, golden["controls"], golden["grip"])  # (T+1, N, 6)
    tgt = golden["states"]
    dpos = np.hypot(ode_states[-1, :, 0] - tgt[-1, :, 0], ode_states[-1, :, 1] - tgt[-1, :, 1])
    dspeed = np.abs(
        np.hypot(ode_states[:, :, 3], ode_states[:, :, 4])
        - np.hypot(tgt[:, :, IDX["vx_mps"]], tgt[:, :, IDX["vy_mps"]])
    ).max(axis=0)
    for i, (name, *_) in enumerate(gt.SCENARIOS):
        if name == "standstill":
            assert dpos[i] < 1e-9
            continue
        assert dpos[i] > 1.0 or dspeed[i] > 0.5, (
            f"{name}: target within {dpos[i]:.3f} m / {dspeed[i]:.3f} m/s of the ODE"
        )
