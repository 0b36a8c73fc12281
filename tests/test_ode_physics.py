"""Physics sanity of the full ODE against the F3 car's published figures (Appendix B.4:
top speed "around 230" / "approximately 250" km/h) and what a racing engineer expects.
Windows come from issue 2; the measured values are printed (pytest -s) for the report."""

from __future__ import annotations

import numpy as np
import pytest

from pia.dynamics import gearbox, ode, ode_simplified
from pia.dynamics.registry import make_dynamics

KMH = 1.0 / 3.6
G = 9.81


def full_throttle_run(model, seconds: float) -> tuple[np.ndarray, float]:
    """Standing start, full throttle, rpm shift rule; returns vx per period and final gear."""
    x = np.zeros((1, 6))
    gear = np.ones(1, dtype=np.int64)
    vx = []
    for _ in range(int(seconds / 0.04)):
        gear = gearbox.shift(gear, ode.engine_rpm(x[:, 3], gear), np.ones(1))
        x = model.step(x, np.array([[0.0, 1.0, 0.0, gear[0]]]))
        vx.append(x[0, 3])
    return np.array(vx), int(gear[0])


@pytest.fixture(scope="module")
def launch():
    return full_throttle_run(ode, 40.0)  # top speed settles to < 0.01 m/s per s by 40 s


def test_zero_to_100_kmh(launch):
    vx, _ = launch
    t_100 = 0.04 * (1 + np.argmax(vx >= 100 * KMH))
    print(f"\n0-100 km/h: {t_100:.2f} s")
    assert 2.5 <= t_100 <= 4.5


def test_top_speed_with_shift_rule(launch):
    vx, gear = launch
    top_kmh = vx.max() / KMH
    settle = (vx[-1] - vx[-26]) / 1.0  # m/s gained in the last second
    print(f"\ntop speed: {top_kmh:.1f} km/h in gear {gear} (last-second gain {settle:.3f} m/s)")
    assert abs(settle) < 0.05, "not yet at top speed"
    assert gear == 6
    assert 225.0 <= top_kmh <= 255.0


def test_braking_deceleration_from_60_mps():
    dyn = make_dynamics("ode")
    x = dyn.initial_state(0.0, 0.0, 0.0, 60.0)
    u = np.array([[0.0, 0.0, 1.0, 6.0]])
    peak_g = -dyn.telemetry(x, u, np.ones(1)).ax_g[0]
    t = 0
    while x[0, 3] > 5.0:
        x = dyn.step(x, u, np.ones(1))
        t += 1
    mean_g = (60.0 - x[0, 3]) / (0.04 * t) / G
    print(f"\nbraking from 60 m/s: {peak_g:.2f} g initially, {mean_g:.2f} g mean to 5 m/s")
    assert 1.5 <= peak_g <= 3.0
    assert 1.5 <= mean_g <= 3.0


def steady_lateral_g(model, speed_mps: float = 40.0, grip: float = 1.0) -> float:
    """Max steady |a_y| at `speed_mps` over a sweep of steering angles (throttle holds speed)."""
    steer = np.linspace(0.1, 4.0, 40)  # steering wheel, rad
    n = steer.size
    dyn = make_dynamics("ode" if model is ode else "ode_simplified")
    x = dyn.initial_state(np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, speed_mps))
    gear = np.full(n, 4)
    for _ in range(200):  # 8 s
        throttle = np.clip(0.3 + 0.5 * (speed_mps - x[:, 3]), 0.0, 1.0)
        u = np.stack([steer, throttle, np.zeros(n), gear], axis=-1)
        x_prev, x = x, dyn.step(x, u, np.full(n, grip))
    tel = dyn.telemetry(x, u, np.full(n, grip))
    steady = (np.abs(x[:, 3] - speed_mps) < 1.0) & (np.abs(x[:, 5] - x_prev[:, 5]) < 1e-3)
    assert steady.sum() > n // 2, "the sweep did not settle"
    return float(np.abs(tel.ay_g[steady]).max())


def test_steady_lateral_acceleration_at_40_mps():
    ay = steady_lateral_g(ode)
    print(f"\nsteady lateral at 40 m/s: {ay:.2f} g (full ODE)")
    assert ay >= 1.5
    # grip scales it: the dusty surface gives less
    assert steady_lateral_g(ode, grip=0.86) < ay


def test_simplified_model_has_less_grip_at_speed():
    # no downforce in F.9: less lateral grip than the full model at 40 m/s, but still > 1 g
    ay = steady_lateral_g(ode_simplified)
    print(f"\nsteady lateral at 40 m/s: {ay:.2f} g (simplified ODE)")
    assert 1.0 <= ay < steady_lateral_g(ode)
