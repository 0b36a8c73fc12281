"""Robustness: random controls (full lock, pedals, standstill) keep the ODEs finite (the
full model's spec and fast layer, and the simplified model)."""

from __future__ import annotations

import numpy as np
import pytest

from pia.dynamics import gearbox, ode, ode_simplified, ode_spec


def random_drive(model, n_cars: int, n_steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.zeros((n_cars, 6))
    x[:, 3] = rng.uniform(0.0, 75.0, n_cars)
    x[: n_cars // 8, 3] = 0.0  # some start at standstill
    gear = np.ones(n_cars, dtype=np.int64)
    for t in range(n_steps):
        lock = rng.choice([-8.0, 0.0, 8.0], n_cars) * (rng.uniform(size=n_cars) < 0.5)
        steer = np.where(lock != 0.0, lock, rng.uniform(-8.0, 8.0, n_cars))
        throttle = rng.choice([0.0, 1.0], n_cars) * (t % 200 < 150)
        brake = rng.uniform(size=n_cars) * (rng.uniform(size=n_cars) < 0.3)
        gear = gearbox.shift(gear, ode.engine_rpm(x[:, 3], gear), throttle)
        u = np.stack([steer, throttle, brake, gear.astype(np.float64)], axis=-1)
        grip = rng.choice([1.0, 0.94, 0.86], n_cars)
        x = model.step(x, u, grip=grip)
        assert np.isfinite(x).all(), f"non-finite state at step {t}"
    return x


@pytest.mark.parametrize("model", [ode, ode_spec, ode_simplified], ids=lambda m: m.__name__)
def test_15000_random_car_steps_stay_finite(model):
    x = random_drive(model, n_cars=60, n_steps=250, seed=1)
    assert np.abs(x[:, 3:]).max() < 200.0  # no blow-up to absurd speeds or yaw rates


@pytest.mark.slow
@pytest.mark.parametrize("model", [ode, ode_simplified], ids=lambda m: m.__name__)
def test_15000_sequential_random_steps_stay_finite(model):
    x = random_drive(model, n_cars=16, n_steps=15_000, seed=2)
    assert np.abs(x[:, 3:]).max() < 200.0
