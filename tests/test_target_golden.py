"""Golden trajectories of the target simulator (golden/target/, `cli.py golden target
--regen`), and the guarantee that it is not the ODE."""

from __future__ import annotations

import numpy as np
import pytest

from pia import golden
from pia.dynamics.ode import OdeDynamics
from pia.dynamics.target import TargetDynamics
from pia.dynamics.target import scenarios as sc
from pia.dynamics.target.model import IDX
from pia.golden import target as gt


@pytest.fixture(scope="module")
def fleet() -> tuple[dict, dict[str, np.ndarray]]:
    return golden.load("target/fleet")


def test_sidecar_describes_the_file(fleet):
    meta, stored = fleet
    assert meta["case"]["params_digest"] == TargetDynamics().params_digest(), (
        "parameters changed since the golden file was written: review, then "
        "python cli.py golden target --regen --accept-changes"
    )
    assert [c["name"] for c in meta["case"]["cars"]] == list(gt.NAMES)
    assert meta["arrays"]["states"]["labels"]["car"] == list(gt.NAMES)


def test_replay_matches_golden(fleet):
    meta, stored = fleet
    report = golden.compare_file(meta, stored, gt.replay(stored))
    assert report is None, report


def test_mismatch_reports_where_and_by_how_much(fleet):
    meta, stored = fleet
    states = stored["states"].copy()
    states[7, 2, IDX["vy_mps"]] += 1e-3
    report = golden.compare_file(meta, stored, {"states": states})
    others = states[..., 2:].size  # every field but x_m, y_m
    assert report == (
        f"golden/target/fleet.npz: states:other: 1 of {others} values out of tolerance (|diff| <= "
        "1e-07 + 1e-09 |golden| each field's unit (suffix of its label); gears: gear numbers); "
        f"first at index (7, 2, {IDX['vy_mps']}) (step 7, car 2 (cornering), field "
        f"{IDX['vy_mps']} (vy_mps)): got {states[7, 2, IDX['vy_mps']]!r}, golden "
        f"{stored['states'][7, 2, IDX['vy_mps']]!r} (|diff| 0.001 > 1e-07); worst at index "
        f"(7, 2, {IDX['vy_mps']}) (step 7, car 2 (cornering), field {IDX['vy_mps']} (vy_mps)): "
        "|diff| 0.001"
    ), report


def test_target_differs_measurably_from_the_ode(fleet):
    """The golden controls replayed on the ODE from the same pose and speed end elsewhere.

    The gap is the point of the target simulator (issue 5): if it ever became a copy of the
    ODE this fails. Thresholds: 1 m of position or 0.5 m/s of speed after 20 s on every
    scenario that moves (the standstill car stays at rest in both).
    """
    _, stored = fleet
    s0 = stored["states"][0]
    ode = OdeDynamics()
    x0 = ode.initial_state(
        s0[:, IDX["x_m"]], s0[:, IDX["y_m"]], s0[:, IDX["yaw_rad"]], s0[:, IDX["vx_mps"]]
    )
    ode_states = sc.replay(ode, x0, stored["controls"], stored["grip"])  # (T+1, N, 6)
    tgt = stored["states"]
    dpos = np.hypot(ode_states[-1, :, 0] - tgt[-1, :, 0], ode_states[-1, :, 1] - tgt[-1, :, 1])
    dspeed = np.abs(
        np.hypot(ode_states[:, :, 3], ode_states[:, :, 4])
        - np.hypot(tgt[:, :, IDX["vx_mps"]], tgt[:, :, IDX["vy_mps"]])
    ).max(axis=0)
    for i, name in enumerate(gt.NAMES):
        if name == "standstill":
            assert dpos[i] < 1e-9
            continue
        assert dpos[i] > 1.0 or dspeed[i] > 0.5, (
            f"{name}: target within {dpos[i]:.3f} m / {dspeed[i]:.3f} m/s of the ODE"
        )
