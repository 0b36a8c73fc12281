"""Delta-action integration (ACGym section 2), clipping, absolute mode, and the 125 layout."""

from __future__ import annotations

import numpy as np
import pytest

from pia.env import actions as act
from pia.env import observation as ob

CFG = act.ActionConfig()


def test_delta_integration_rates_and_limits():
    held = np.tile(act.INITIAL_HELD, (1, 1))  # [0 deg, -1, -1]
    held = act.integrate(held, np.array([[1.0, 1.0, 0.5]]), CFG)
    np.testing.assert_allclose(held, [[36.0, -1.0 + 0.48, -1.0 + 0.24]])
    for _ in range(10):  # saturates at the 240 deg lock and at +1 pedal
        held = act.integrate(held, np.array([[1.0, 1.0, -1.0]]), CFG)
    np.testing.assert_allclose(held, [[240.0, 1.0, -1.0]])
    ctrl = act.to_control(held, np.array([3.0]))
    np.testing.assert_allclose(ctrl, [[np.deg2rad(240.0), 1.0, 0.0, 3.0]])


def test_full_pedal_travel_takes_five_steps():
    held = act.INITIAL_HELD[None].copy()
    steps = 0
    while held[0, 1] < 1.0:
        held = act.integrate(held, np.array([[0.0, 1.0, 0.0]]), CFG)
        steps += 1
    assert steps == 5  # 2 / 0.48 = 4.2 steps (ACGym)


def test_out_of_range_actions_are_clipped_and_nonfinite_rejected():
    a = act.validate(np.array([[3.0, -7.0, 0.5]]), 1)
    np.testing.assert_array_equal(a, [[1.0, -1.0, 0.5]])
    np.testing.assert_array_equal(act.validate(np.array([0.1, 0.2, 0.3]), 1), [[0.1, 0.2, 0.3]])
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="non-finite action"):
            act.validate(np.array([[0.0, bad, 0.0]]), 1)
    with pytest.raises(ValueError, match="shape"):
        act.validate(np.zeros((2, 2)), 2)


def test_absolute_actions():
    cfg = act.ActionConfig(relative=False)
    held = act.integrate(act.INITIAL_HELD[None], np.array([[-0.5, 0.0, 1.0]]), cfg)
    np.testing.assert_allclose(held, [[-120.0, 0.0, 1.0]])
    np.testing.assert_allclose(act.to_control(held, np.ones(1))[0, 1:3], [0.5, 1.0])


def test_to_action_inverts_integration_within_one_step():
    held = np.array([[10.0, -0.2, -1.0]])
    target = np.array([[30.0, 0.1, -0.9]])
    a = act.to_action(target, held, CFG)
    np.testing.assert_allclose(act.integrate(held, a, CFG), target)


def test_layout_is_acgym_125():
    assert len(ob.LAYOUT) == ob.OBS_DIM == 125
    names = [c.name for c in ob.LAYOUT]
    assert names[:3] == ["speed", "gap", "LastFF"] and names[25] == "out_of_track"
    assert names[38:41] == ["steer@t-3", "steer@t-2", "steer@t-1"]
    assert names[47:50] == ["steer", "accStatus", "brakeStatus"]
    assert names[50] == "speed@t-3" and names[100] == "speed@t-1" and names[124] == "ray_10@t-1"
    both = np.concatenate([ob.GEOMETRY_INDICES, ob.DYNAMICS_INDICES])
    np.testing.assert_array_equal(np.sort(both), np.arange(125))
    # geometry: gap, rays, out flag, curvature, and gap + rays of the 3 past frames
    assert len(ob.GEOMETRY_INDICES) == (1 + 11) + 1 + 12 + 3 * (1 + 11)
    assert ob.SCALES[26] == 0.1 and ob.SCALES[14] == 200.0 and ob.SCALES[38] == 450.0
    assert ob.LAYOUT_NAME == "acgym-125-v1"


def test_assemble_scales_and_zero_history():
    n = 2
    frame = np.tile(np.arange(1.0, 26.0), (n, 1))
    obs = ob.assemble(
        frame, np.array([False, True]), np.full((n, 12), 0.02), np.array([[90.0, 0.5, 0.25]] * n),
        np.ones((n, 3, 3)), np.ones((n, 3, 25)), np.array([2, 3]),
    )  # fmt: skip
    np.testing.assert_allclose(obs[:, 0], 1.0 / 80)
    np.testing.assert_allclose(obs[:, 25], [0.0, 1.0])
    np.testing.assert_allclose(obs[:, 26:38], 0.2)
    np.testing.assert_allclose(obs[:, 47:50], [[0.2, 0.5, 0.25]] * 2)
    assert np.all(obs[0, 38:47] == 0) and np.all(obs[0, 50:] == 0)  # history 2 < 3
    np.testing.assert_allclose(obs[1, 38:41], 1 / 450)
    np.testing.assert_allclose(obs[1, 50:75], 1.0 / ob.SCALES[:25])
