"""Equivalence: the JAX transcription (pia/dynamics/ode_jax.py) against the NumPy spec
(pia/dynamics/ode_spec.py; the fast NumPy layer is held to the same spec by
tests/test_ode_spec.py), float64, across random states and controls (STYLE.md #9)."""

import numpy as np
import pytest

from pia.dynamics import ode_jax, ode_spec
from pia.dynamics.ode import OdeDynamics
from pia.params import F3
from tests.test_ode_spec import OTHER_CAR  # E, S_h, S_v non-zero on both axles

# Tolerances: both are float64 evaluations of the same formulas in a different operation
# order (rounding ~1e-16 relative); RK4 over 50 periods of a stable car amplifies that to
# ~1e-13 m on positions of ~200 m. 1e-9 leaves room and still catches any formula change
# (a 1e-6 change in one coefficient moves the state by > 1e-6).
ATOL = np.array([1e-9, 1e-9, 1e-11, 1e-10, 1e-10, 1e-11])  # m, m, rad, m/s, m/s, rad/s


def random_batch(seed: int, n: int = 400):
    """States from standstill to 70 m/s (some reversing, some sliding), controls partly out
    of range (clipped by both), gears 0..7 (rounded and clipped), grip 0.8..1."""
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 6))
    x[:, :2] = rng.uniform(-100, 100, (n, 2))
    x[:, 2] = rng.uniform(-3, 3, n)
    x[:, 3] = np.concatenate([rng.uniform(-2, 4, n // 4), rng.uniform(4, 70, n - n // 4)])
    x[:, 4] = rng.uniform(-3, 3, n)
    x[:, 5] = rng.uniform(-1, 1, n)
    u = np.stack([rng.uniform(-3, 3, n), rng.uniform(-0.2, 1.2, n), rng.uniform(-0.2, 1.2, n),
                  rng.integers(0, 8, n)], 1).astype(float)  # fmt: skip
    return x, u, rng.uniform(0.8, 1.0, n)


def assert_states_close(a, b, what):
    err = np.abs(a - b)
    bad = err > ATOL
    if bad.any():
        i, j = np.argwhere(bad)[0]
        pytest.fail(f"{what}: state field {j} of car {i} differs by {err[i, j]:.3g} "
                    f"(tol {ATOL[j]:.0e}); max per field {err.max(axis=0)}")  # fmt: skip


@pytest.mark.parametrize("car", [F3, OTHER_CAR], ids=["F3", "other"])
@pytest.mark.parametrize("seed", [0, 1])
def test_one_step_equals_numpy(car, seed):
    x, u, g = random_batch(seed)
    assert_states_close(ode_jax.step(car, x, u, g), ode_spec.step(x, u, car, g), "one step")


@pytest.mark.parametrize("car", [F3, OTHER_CAR], ids=["F3", "other"])
def test_rollout_50_steps_equals_numpy(car):
    x, u, g = random_batch(2, 200)
    rng = np.random.default_rng(3)
    us = np.broadcast_to(u, (50,) + u.shape).copy()
    us[..., 0] += 0.3 * rng.standard_normal(us.shape[:2])  # time-varying steering
    xs = ode_jax.rollout(car, x, us, g)
    xn = x
    for t in range(50):
        xn = ode_spec.step(xn, us[t], car, g)
        assert_states_close(xs[t + 1], xn, f"step {t + 1}")


def test_parameters_matter():
    """Guard against a transcription that ignores a parameter: changing any fitted one
    changes the 1 s trajectory of a cornering, braking car by far more than ATOL."""
    x, u, g = random_batch(4, 64)
    x[:, 3] = np.abs(x[:, 3]) + 20.0
    us = np.broadcast_to(u, (25,) + u.shape)
    base = ode_jax.rollout(F3, x, us, g)[-1]
    p0 = ode_jax.from_car(F3)
    for name in ("drag_coeff", "downforce_coeff", "brake_front_n", "long_capacity_rear"):
        p = p0._replace(**{name: getattr(p0, name) * 1.1})
        assert np.abs(ode_jax.rollout(p, x, us, g)[-1] - base).max() > 1e-3, name


TELEMETRY_ATOL = {"ax_g": 1e-10, "ay_g": 1e-10, "rpm": 1e-7, "force_feedback": 1e-12}
"""Per-field tolerances where the default 1e-9 (m, rad, m/s, deg) does not fit the unit."""


@pytest.mark.parametrize("car", [F3, OTHER_CAR], ids=["F3", "other"])
def test_telemetry_equals_the_numpy_ode(car):
    """`telemetry_t` (the fused env step's telemetry) against the NumPy ODE's, field by
    field, at states from rest to 70 m/s (the low-speed blend and the ellipse included)."""
    x, u, g = random_batch(3)
    jax_tel = ode_jax.telemetry(car, x, u, g)
    ref = OdeDynamics(params=car).telemetry(x, u, g)
    slip = dict(zip(("slip_fl_deg", "slip_fr_deg", "slip_rl_deg", "slip_rr_deg"),
                    np.asarray(ref.slip_angle_deg).T, strict=True))  # fmt: skip
    for k, name in enumerate(ode_jax.TELEMETRY_FIELDS):
        want = slip[name] if name in slip else np.asarray(getattr(ref, name))
        np.testing.assert_allclose(jax_tel[:, k], want, rtol=0,
                                   atol=TELEMETRY_ATOL.get(name, 1e-9), err_msg=name)  # fmt: skip
    assert np.abs(jax_tel[:, 14]).max() > 0.99  # some front tyres at their capacity


def test_large_batches_of_the_dynamics_step_in_jax_and_equal_numpy():
    """OdeDynamics.step runs ode_jax from JAX_MIN_BATCH cars (the fast layer), equal to the
    NumPy step to ATOL, with the NumPy path's input checks; below it, and with
    jax_min_batch = None, it is the NumPy step bit for bit."""
    from pia.dynamics import ode

    x, u, grip = random_batch(7, 300)
    dyn, numpy_only = OdeDynamics(OTHER_CAR), OdeDynamics(OTHER_CAR)
    numpy_only.jax_min_batch = None
    reference = numpy_only.step(x, u, grip)
    np.testing.assert_array_equal(reference, ode.step(x, u, OTHER_CAR, grip))
    fast = dyn.step(x, u, grip)
    assert_states_close(fast, reference, "JAX batch")
    assert not np.array_equal(fast, reference)  # it did run the other kernel
    assert fast.flags.writeable and fast.dtype == np.float64
    small = ode.JAX_MIN_BATCH - 1
    np.testing.assert_array_equal(dyn.step(x[:small], u[:small], grip[:small]), reference[:small])
    x[5, 3] = np.inf
    with pytest.raises(ValueError, match="vx_mps"):
        dyn.step(x, u, grip)
