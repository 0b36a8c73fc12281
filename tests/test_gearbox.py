"""The rpm-based automatic shift rule (pia.dynamics.gearbox)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pia.dynamics import gearbox, ode
from pia.params import F3


def test_thresholds_shift_up_and_down_one_gear():
    gear = np.array([1, 3, 6, 1, 4, 2])
    rpm = np.array([7000.0, 7400.0, 7500.0, 3000.0, 4500.0, 5000.0])
    np.testing.assert_array_equal(gearbox.shift(gear, rpm), [2, 4, 6, 1, 3, 2])


def test_no_upshift_off_throttle():
    gear, rpm = np.array([2, 2]), np.array([7200.0, 7200.0])
    np.testing.assert_array_equal(gearbox.shift(gear, rpm, np.array([0.0, 0.8])), [2, 3])


def test_gears_are_rounded_and_clipped():
    out = gearbox.shift(np.array([0.0, 2.6, 9.0]), np.full(3, 5000.0))
    np.testing.assert_array_equal(out, [1, 3, 6])
    assert out.dtype == np.int64


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="rpm"):
        gearbox.shift(np.array([1]), np.array([np.nan]))
    with pytest.raises(ValueError, match="gear"):
        gearbox.shift(np.array([np.inf]), np.array([3000.0]))
    with pytest.raises(ValueError, match="downshift_rpm"):
        gearbox.shift(np.array([1]), np.array([3000.0]), upshift_rpm=4000, downshift_rpm=5000)


def test_hysteresis_no_hunting():
    # after an upshift at the threshold the rpm lands above the downshift threshold (all gears)
    ratios = np.asarray(F3.gear_ratios)
    landing = gearbox.UPSHIFT_RPM * ratios[1:] / ratios[:-1]
    assert landing.min() > gearbox.DOWNSHIFT_RPM
    after_down = gearbox.DOWNSHIFT_RPM * ratios[:-1] / ratios[1:]
    assert after_down.max() < gearbox.UPSHIFT_RPM


def test_upshift_point_is_past_the_wheel_force_crossover():
    # at UPSHIFT_RPM the next gear already gives at least ~the same wheel force (Table 5)
    ratios = np.asarray(F3.gear_ratios)
    rpm = gearbox.UPSHIFT_RPM
    t_now = np.interp(rpm, F3.torque_map_rpm, F3.torque_map_nm) * ratios[:-1]
    t_next = np.interp(rpm * ratios[1:] / ratios[:-1], F3.torque_map_rpm, F3.torque_map_nm)
    assert np.all(t_next * ratios[1:] >= 0.99 * t_now)


def test_golden_acceleration_run_is_the_shift_rule_through_every_gear():
    # the golden full-throttle run (pia.golden.ode) records the gear the rule chose
    path = Path(__file__).resolve().parents[1] / "golden" / "ode" / "ode" / "acceleration.npz"
    with np.load(path, allow_pickle=False) as z:
        states, controls = z["states"], z["controls"]
    gears = controls[:, 0, 3].astype(np.int64)
    changes = [int(g) for i, g in enumerate(gears) if i == 0 or g != gears[i - 1]]
    assert changes == [1, 2, 3, 4, 5, 6]
    # and every recorded gear is what shift() gives from the previous gear and the state
    rpm = ode.engine_rpm(states[1:-1, 0, 3], gears[:-1])
    np.testing.assert_array_equal(gearbox.shift(gears[:-1], rpm, controls[1:, 0, 1]), gears[1:])


def test_start_gear_is_one_rule_for_env_target_and_scenarios():
    """The lowest gear below 6500 rpm, strictly (a car exactly at 6500 rpm in 1st starts in
    2nd), the top gear above; the env core, the target simulator's initial_state and the
    golden scenarios all start cars by this one function (they had three copies, one with
    <= instead of <)."""
    from pia.dynamics.target import IDX, TargetDynamics
    from pia.dynamics.target.scenarios import start_gear as scenario_gear

    ratios = np.asarray(F3.gear_ratios) * F3.final_drive
    at_6500 = 6500.0 / ratios[0] * F3.wheel_radius_m / (60.0 / (2.0 * np.pi))  # m/s
    speeds = np.array([0.0, 5.0, at_6500 * (1 - 1e-9), at_6500, 40.0, 80.0, 200.0])
    gears = gearbox.start_gear(F3, speeds)
    assert gears[0] == gears[1] == gears[2] == 1 and gears[3] == 2 and gears[-1] == 6
    assert np.all(np.diff(gears) >= 0)
    assert scenario_gear is gearbox.start_gear
    target = TargetDynamics()
    z = np.zeros_like(speeds)
    state = target.initial_state(z, z, z, speeds)
    np.testing.assert_array_equal(state[:, IDX["gear_engaged"]], gears)
