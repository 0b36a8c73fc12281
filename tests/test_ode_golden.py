"""Golden trajectories of both ODEs (golden/ode/, `cli.py golden ode --regen`): replay the
stored controls open loop and compare every state at every step (pia.golden.compare)."""

from __future__ import annotations

import pytest

from pia import golden
from pia.dynamics._scenarios import SCENARIO_NAMES
from pia.golden import ode as go
from pia.params import F3


@pytest.mark.parametrize("scenario", SCENARIO_NAMES)
@pytest.mark.parametrize("model", go.MODELS)
def test_golden_trajectory(model, scenario):
    meta, stored = golden.load(f"ode/{model}/{scenario}")
    assert meta["case"]["model"] == model and meta["case"]["scenario"]["name"] == scenario
    assert meta["case"]["params_digest"] == F3.digest(), "golden made with other parameters"
    report = golden.compare_file(meta, stored, go.replay(model, stored))
    assert report is None, report


def test_golden_comparison_can_fail_and_says_where():
    meta, stored = golden.load("ode/ode/slalom")
    # a 1 % stronger throttle command from step 100 on must be caught, at step 101
    bumped = dict(stored, controls=stored["controls"].copy())
    c = bumped["controls"]
    c[100:, :, 1] = (c[100:, :, 1] * 1.01 + 1e-3).clip(max=1.0)
    report = golden.compare_file(meta, stored, go.replay("ode", bumped))
    assert report is not None
    first = report.splitlines()[0]
    assert first.startswith("golden/ode/ode/slalom.npz: states:position: "), report
    assert "(|diff| <= 1e-06 + 1e-09 |golden| m)" in first, report
    assert "first at index (101, 0, 0) (step 101, car 0, field 0 (X_m))" in first, report
    assert "worst at index" in first
    # the other model does not reproduce this model's trajectory either
    assert golden.compare_file(meta, stored, go.replay("ode_simplified", stored))
