"""Physics sanity of the target simulator: figures a racing engineer would check for an F3.

Ranges come from the paper (Appendix B.4: ~230-250 km/h top speed, 570 kg, 246 bhp) and
from typical Formula 3 data (0-100 km/h in 3-5 s, 2-3 g braking from top speed, 1.2-1.8 g
at low speed rising to 2-3.5 g with downforce). They are ranges, not our outputs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pia.dynamics.protocol import CONTROL_DT_S
from pia.dynamics.target import TargetDynamics
from pia.dynamics.target import scenarios as sc
from pia.dynamics.target.model import IDX, constants, steer_angles
from pia.dynamics.target.params import TARGET
from pia.params import F3

KMH = 1 / 3.6


STEER = np.linspace(0.1, 3.0, 16)
"""Steering-wheel angles of the constant-speed sweep, rad."""
SWEEP = [(grip, v) for grip in (1.0, 0.86) for v in (60.0, 120.0, 200.0)]
"""(grip, km/h) of the six sweeps: optimal and dusty surface (Appendix B.2)."""


@pytest.fixture(scope="module")
def dyn() -> TargetDynamics:
    return TargetDynamics()


@pytest.fixture(scope="module")
def fleet(dyn) -> sc.Run:
    """Every scenario of this file in one batched run of 30 s (one jit shape, one loop).

    Cars: 0 launch from rest; 1 flat out from 225 km/h; 2-3 full brake from 250 / 100 km/h;
    4-7 standstill (no input; brake + full lock; full throttle + full lock; throttle blips);
    8.. six constant-speed steering sweeps of 16 cars (SWEEP x STEER).
    """
    blips = np.zeros((750, 4, 3))
    blips[:, 1, 0], blips[:, 1, 2] = 4.0, 1.0
    blips[:, 2, 0], blips[:, 2, 1] = 4.0, 1.0
    blips[::25, 3, 1] = 1.0
    sweep_v = np.repeat([v * KMH for _, v in SWEEP], len(STEER))
    groups = [
        (2, sc.constant(0.0, 1.0, 0.0)),
        (2, sc.constant(0.0, 0.0, 1.0)),
        (4, sc.scripted(blips)),
        (len(sweep_v), sc.cruise(sweep_v, np.tile(STEER, len(SWEEP)))),
    ]
    speed = np.concatenate([[0.0, 225 * KMH, 250 * KMH, 100 * KMH], np.zeros(4), sweep_v])
    grip = np.concatenate([np.ones(8), np.repeat([g for g, _ in SWEEP], len(STEER))])
    return sc.run(dyn, speed, sc.fleet(groups), 750, grip)


def test_top_speed_and_acceleration(fleet):
    v_kmh = fleet.speed_mps[:, :2] / KMH
    t = fleet.time_s
    assert 220.0 < v_kmh[:, 1].max() < 255.0, f"top speed {v_kmh[:, 1].max():.1f} km/h"
    t100 = t[np.argmax(v_kmh[:, 0] >= 100.0)]
    assert 3.0 < t100 < 5.0, f"0-100 km/h in {t100:.2f} s (F3: 3-5 s)"
    assert fleet.gear[-1, 1] == 6, "never reached 6th gear"
    assert fleet.rpm[:, :2].max() <= F3.rpm_max, f"rpm {fleet.rpm.max():.0f} above the limiter"


def test_braking_from_top_speed(fleet):
    ax = fleet.ax_g[1:13, 2].mean()  # first 0.5 s
    assert -3.0 < ax < -2.0, f"braking at 250 km/h {ax:.2f} g (F3 with downforce: 2-3 g)"


def test_braking_to_a_stop_never_reverses(fleet):
    vx = fleet.states[:150, 2:4, IDX["vx_mps"]]  # (150, 2): 6 s
    assert vx.min() > -1e-6, f"car rolled backwards, min vx {vx.min():.3g} m/s"
    assert np.all(fleet.states[150:, 2:4, IDX["vx_mps"]] < 1e-3), "not at rest after 6 s"
    omega = fleet.states[-1, 3, IDX["omega_fl_radps"] : IDX["omega_rr_radps"] + 1]
    assert np.all(omega == 0.0), f"braked wheels not locked at rest: {omega}"
    # locking at low speed: the front wheels stop turning while the car still moves
    om_f = fleet.states[:, 3, IDX["omega_fl_radps"]]
    assert np.any((om_f == 0.0) & (fleet.states[:, 3, IDX["vx_mps"]] > 5.0)), "fronts never lock"


def test_standstill_is_stable(fleet):
    r = fleet.speed_mps[:, 4:8]  # (T+1, 4)
    assert np.isfinite(fleet.states).all()
    for car in (0, 1):
        assert np.abs(r[:, car]).max() < 1e-9, f"standstill car {car} crept from rest"
    # full throttle at full lock: wheelspin and a donut, bounded, never stuck
    assert r[-50:, 2].max() > 2.0, "full throttle at full lock did not move the car"
    assert r.max() < 30.0, f"runaway from standstill: {r.max():.1f} m/s"


def sweep(fleet: sc.Run, grip: float, v_kmh: float) -> tuple[np.ndarray, np.ndarray]:
    """(steady lateral g of the cars that held their speed, their car indices)."""
    i = 8 + SWEEP.index((grip, v_kmh)) * len(STEER)
    cars = np.arange(i, i + len(STEER))
    at_175 = fleet.speed_mps[175, cars] / KMH  # steady state after 7 s
    held = np.abs(at_175 - v_kmh) < 5.0
    return fleet.ay_g[150:176, cars].mean(axis=0)[held], cars[held]


def test_lateral_g_in_f3_range(fleet):
    ay = {v: sweep(fleet, 1.0, v)[0].max() for v in (60.0, 120.0, 200.0)}
    assert 1.2 < ay[60.0] < 1.8, f"max lateral g at 60 km/h {ay[60.0]:.2f}"
    assert 2.0 < ay[200.0] < 3.5, f"max lateral g at 200 km/h {ay[200.0]:.2f}"
    assert ay[60.0] < ay[120.0] < ay[200.0], f"downforce does not add grip: {ay}"


def test_surface_grip_scales_tyre_friction(fleet):
    for v in (60.0, 120.0, 200.0):
        ratio = sweep(fleet, 0.86, v)[0].max() / sweep(fleet, 1.0, v)[0].max()
        assert 0.80 < ratio < 0.95, f"dusty/optimal lateral g at {v} km/h = {ratio:.3f}"


def test_force_feedback_and_slip_angles_in_a_left_turn(dyn, fleet):
    _, cars = sweep(fleet, 1.0, 60.0)
    t = 175
    tel = dyn.telemetry(fleet.states[t, cars], fleet.controls[t - 1, cars], 1.0)
    ff = tel.force_feedback
    assert np.all(ff > 0.0), "left turn must give positive force feedback"
    assert ff[-1] < ff.max() - 0.05, "force feedback must go light past the grip limit"
    slip = tel.slip_angle_deg  # (cars, 4)
    assert np.all(slip[:, 2:] > 0.0), "rear slip angles of a left turn must be positive"
    assert np.all(slip[:, 0] != slip[:, 1]), "front wheels report the same slip angle"


def test_steering_rate_limit_and_ackermann():
    dyn = TargetDynamics(backend="numpy")
    s = dyn.initial_state(np.zeros(1), np.zeros(1), np.zeros(1), np.array([20.0]))
    u = np.array([[4.0, 0.3, 0.0, 2.0]])
    tel = dyn.telemetry(dyn.step(s, u, 1.0), u, 1.0)
    expected = np.rad2deg(TARGET.steer_rate_radps * CONTROL_DT_S)
    assert tel.steer_wheel_deg[0] == pytest.approx(expected, rel=1e-9)
    k = constants(F3, TARGET)
    d = steer_angles(np, np.array([2.0, -2.0]), k)  # (2, 4)
    assert d[0, 0] > d[0, 1] > 0.0, "left turn: the inner (left) wheel must steer more"
    assert d[1, 1] < d[1, 0] < 0.0, "right turn: the inner (right) wheel must steer more"
    k0 = constants(F3, dataclasses.replace(TARGET, ackermann=0.0))
    d0 = steer_angles(np, np.array([2.0]), k0)
    assert d0[0, 0] == d0[0, 1], "ackermann=0 must be parallel steer"


def test_shift_interrupts_torque():
    """One period with an upshift 2 -> 3 gains less speed than one already in 3rd."""
    dyn = TargetDynamics(backend="numpy")
    s = dyn.initial_state(np.zeros(2), np.zeros(2), np.zeros(2), np.full(2, 20.0))
    s[:, IDX["gear_engaged"]] = s[:, IDX["gear_target"]] = [2.0, 3.0]
    u = np.tile([[0.0, 1.0, 0.0, 3.0]], (2, 1))
    s1 = dyn.step(s, u, 1.0)
    assert np.all(s1[:, IDX["gear_engaged"]] == 3.0), "shift not completed within a period"
    gain = s1[:, IDX["vx_mps"]] - s[:, IDX["vx_mps"]]
    assert gain[0] < 0.5 * gain[1], f"no torque interruption: dv {gain}"


def test_rev_limiter_and_engine_braking():
    dyn = TargetDynamics(backend="numpy")
    r = sc.run(dyn, np.array([10.0]), sc.constant(0.0, 1.0, 0.0), 1)
    s = r.states[-1]
    u = np.array([[0.0, 1.0, 0.0, 1.0]])
    rpm = []
    for _ in range(60):  # 2.4 s flat out, held in first gear
        s = dyn.step(s, u, 1.0)
        rpm.append(dyn.telemetry(s, u, 1.0).rpm[0])
    assert F3.rpm_max - 300.0 < max(rpm) <= F3.rpm_max + 50.0, f"limiter: max {max(rpm):.0f} rpm"
    # lifting at 200 km/h decelerates harder with engine braking than without
    no_drag = TargetDynamics(backend="numpy", target_params=dataclasses.replace(
        TARGET, engine_brake_idle_nm=0.0, engine_brake_slope_nmprpm=0.0))  # fmt: skip
    ax = [
        sc.run(d, np.array([200 * KMH]), sc.constant(0.0, 0.0, 0.0), 10).ax_g[2:, 0].mean()
        for d in (dyn, no_drag)
    ]
    assert ax[0] < ax[1] - 0.02, f"engine braking missing: {ax[0]:.3f} vs {ax[1]:.3f} g"
