"""The target simulator as a Dynamics: shapes, input checks, batched == single, JAX == NumPy,
long random runs, latency and sensor noise."""

from __future__ import annotations

import numpy as np
import pytest

from pia.dynamics.ode import OdeDynamics
from pia.dynamics.registry import make_dynamics
from pia.dynamics.target import TargetDynamics
from pia.dynamics.target.model import IDX, STATE_DIM, STATE_FIELDS


def random_controls(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4) controls over the whole accepted range and beyond (clipped by the model)."""
    return np.stack(
        [
            rng.uniform(-5.0, 5.0, n),
            rng.uniform(-0.2, 1.2, n),
            rng.uniform(-0.2, 1.2, n) * (rng.random(n) < 0.3),
            rng.integers(0, 8, n).astype(float),
        ],
        axis=1,
    )


def start(dyn: TargetDynamics, speeds) -> np.ndarray:
    v = np.asarray(speeds, dtype=np.float64)
    z = np.zeros_like(v)
    return dyn.initial_state(z + 10.0, z - 5.0, z + 0.3, v)


def test_registry_and_shapes():
    dyn = make_dynamics("target")
    assert isinstance(dyn, TargetDynamics) and dyn.name == "target"
    assert dyn.state_dim == STATE_DIM == len(STATE_FIELDS)
    s = start(dyn, [0.0, 20.0, 60.0])
    assert s.shape == (3, STATE_DIM) and s.dtype == np.float64
    tel = dyn.telemetry(s, np.zeros((3, 4)) + [0, 0, 0, 1], 1.0)
    np.testing.assert_allclose(tel.speed_mps, [0.0, 20.0, 60.0])
    np.testing.assert_allclose(tel.x_m, 10.0)
    assert tel.slip_angle_deg.shape == (3, 4)
    p = dyn.params
    rpm = np.array([[0.0], [20.0], [60.0]]) * np.asarray(p.gear_ratios) * p.final_drive
    rpm *= 60.0 / (2.0 * np.pi * p.wheel_radius_m)  # C.5, (3, 6)
    expected = [int(np.argmax(row < 6500.0)) + 1 for row in rpm]
    assert list(tel.gear) == expected, "start gear: the lowest below 6500 rpm (as the env)"
    # free rolling: every wheel's surface speed equals the car's speed
    k = dyn._k
    omega = s[:, IDX["omega_fl_radps"] : IDX["omega_rr_radps"] + 1]
    np.testing.assert_allclose(omega * k.radius_m, np.array([[0.0], [20.0], [60.0]]) + 0 * omega)


def test_bad_inputs_are_named():
    dyn = TargetDynamics(backend="numpy")
    s = start(dyn, [10.0, 20.0])
    u = np.tile([[0.0, 0.5, 0.0, 2.0]], (2, 1))
    bad = u.copy()
    bad[1, 1] = np.nan
    with pytest.raises(ValueError, match="'throttle'.*batch index 1"):
        dyn.step(s, bad, 1.0)
    bad_s = s.copy()
    bad_s[0, IDX["omega_rl_radps"]] = np.inf
    with pytest.raises(ValueError, match="'omega_rl_radps'"):
        dyn.step(bad_s, u, 1.0)
    fast = s.copy()
    fast[1, IDX["vx_mps"]] = 400.0
    with pytest.raises(ValueError, match="'vx_mps' = 400 at batch index 1"):
        dyn.step(fast, u, 1.0)
    with pytest.raises(ValueError, match="control must have shape"):
        dyn.step(s, u[:, :3], 1.0)
    with pytest.raises(ValueError, match="state must have shape"):
        dyn.step(s[:, :10], u, 1.0)
    with pytest.raises(ValueError, match="grip"):
        dyn.step(s, u, np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="grip"):
        dyn.step(s, u, np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match="speed_mps"):
        dyn.initial_state(np.zeros(1), np.zeros(1), np.zeros(1), np.array([np.nan]))
    for kwargs in ({"noise_std": -1.0}, {"latency": 2}, {"backend": "torch"}):
        with pytest.raises(ValueError):
            TargetDynamics(**kwargs)


def test_state_limits_name_the_first_field_then_its_first_row():
    """Two fields out of range: the message names the first in STATE_LIMITS order (vx before
    the wheel speeds), at that field's first offending row; gears outside 1..6 are refused."""
    dyn = TargetDynamics(backend="numpy")
    s = start(dyn, [10.0, 20.0, 30.0])
    u = np.tile([[0.0, 0.5, 0.0, 2.0]], (3, 1))
    bad = s.copy()
    bad[0, IDX["omega_fr_radps"]] = 5000.0
    bad[2, IDX["vx_mps"]] = -350.0
    with pytest.raises(ValueError, match="'vx_mps' = -350 at batch index 2"):
        dyn.step(bad, u, 1.0)
    bad[2, IDX["vx_mps"]] = 30.0
    with pytest.raises(ValueError, match="'omega_fr_radps' = 5000 at batch index 0"):
        dyn.step(bad, u, 1.0)
    gear = s.copy()
    gear[1, IDX["gear_target"]] = 7.0
    with pytest.raises(ValueError, match="gear fields"):
        dyn.telemetry(gear, u, 1.0)


@pytest.mark.parametrize("backend", ["numpy", "jax"])
def test_commands_beyond_their_range_act_as_the_bound(backend):
    """Steering past the lock, pedals outside [0, 1] and a fractional or too-high gear are
    clipped (and the gear rounded) before the model: the same next state as the bound."""
    dyn = TargetDynamics(backend=backend)
    lock = dyn.target_params.steer_lock_rad
    s = start(dyn, [15.0, 15.0])
    wild = np.array([[3.0 * lock, 1.7, -0.4, 2.6], [-9.0, -1.0, 2.0, 11.0]])
    tame = np.array([[lock, 1.0, 0.0, 3.0], [-lock, 0.0, 1.0, 6.0]])
    np.testing.assert_array_equal(dyn.step(s, wild, 0.9), dyn.step(s, tame, 0.9))


@pytest.mark.parametrize("backend", ["numpy", pytest.param("jax", marks=pytest.mark.slow)])
def test_batched_equals_single(backend):
    """8 different cars stepped together equal each stepped alone (40 steps, 1.6 s)."""
    dyn = TargetDynamics(backend=backend)
    rng = np.random.default_rng(1)
    s_batch = start(dyn, [0.0, 3.0, 10.0, 25.0, 40.0, 55.0, 65.0, 70.0])
    singles = [s_batch[i : i + 1] for i in range(8)]
    grip = np.array([1.0, 0.94, 0.86, 1.0, 1.0, 0.94, 0.86, 1.0])
    for _ in range(40):
        u = random_controls(rng, 8)
        s_batch = dyn.step(s_batch, u, grip)
        singles = [dyn.step(singles[i], u[i : i + 1], grip[i]) for i in range(8)]
    diff = np.abs(s_batch - np.concatenate(singles))
    # XLA may vectorise sin/exp differently per batch size: round-off only, amplified by
    # 40 chaotic steps; NumPy is exact here
    tol = 0.0 if backend == "numpy" else 1e-8
    worst = np.unravel_index(np.argmax(diff), diff.shape)
    assert diff.max() <= tol, f"car {worst[0]} field {STATE_FIELDS[worst[1]]}: {diff.max():.3g}"


def test_jax_equals_numpy():
    """The jitted step runs the NumPy equations: 100 random steps (4 s) agree."""
    ref, fast = TargetDynamics(backend="numpy"), TargetDynamics(backend="jax")
    rng = np.random.default_rng(2)
    a = b = start(ref, [0.0, 3.0, 10.0, 25.0, 40.0, 55.0, 65.0, 70.0])
    for _ in range(100):
        u = random_controls(rng, 8)
        a, b = ref.step(a, u, 0.94), fast.step(b, u, 0.94)
    scale = np.maximum(np.abs(a), 1.0)
    rel = np.abs(a - b) / scale
    worst = np.unravel_index(np.argmax(rel), rel.shape)
    # tolerance: float64 round-off (1e-16) grown through 800 substeps of a chaotic system
    assert rel.max() < 1e-7, f"car {worst[0]} field {STATE_FIELDS[worst[1]]}: {rel.max():.3g}"


def test_random_controls_15000_steps_stay_finite():
    """15,000 steps (one full 600 s episode) of random controls, 8 cars, gears included."""
    dyn = TargetDynamics()
    rng = np.random.default_rng(3)
    s = start(dyn, [0.0, 3.0, 10.0, 25.0, 40.0, 55.0, 65.0, 70.0])
    us = random_controls(rng, 15000 * 8).reshape(15000, 8, 4)
    vmax = 0.0
    for t in range(15000):
        s = dyn.step(s, us[t], 1.0)
        if t % 500 == 0:
            assert np.isfinite(s).all(), f"non-finite state at step {t}"
            vmax = max(vmax, np.abs(s[:, IDX["vx_mps"]]).max())
    assert np.isfinite(s).all()
    assert vmax < 80.0, f"speed {vmax:.1f} m/s beyond any F3 top speed"
    wheel = s[:, IDX["omega_fl_radps"] : IDX["omega_rr_radps"] + 1]
    assert np.abs(wheel).max() < 500.0, "wheel speed ran away"


def test_jax_telemetry_of_its_own_step_and_of_other_states():
    """The jax step's result is read-only and its telemetry is the one computed with it; a
    changed copy is a new state (recomputed, equal to NumPy's telemetry there) and is checked
    like any input."""
    ref, fast = TargetDynamics(backend="numpy"), TargetDynamics(backend="jax")
    u = np.tile([[0.3, 0.8, 0.0, 3.0]], (2, 1))
    s = fast.step(start(fast, [20.0, 40.0]), u, 1.0)
    with pytest.raises(ValueError):
        s[0, IDX["x_m"]] = 1.0  # read-only: the telemetry it came with cannot go stale
    moved = s.copy()
    moved[:, IDX["x_m"]] += 5.0
    for f in ("x_m", "vx_mps", "ay_g", "rpm"):
        np.testing.assert_allclose(
            getattr(fast.telemetry(s, u, 1.0), f),
            getattr(ref.telemetry(s, u, 1.0), f),
            rtol=1e-12,
            err_msg=f,
        )
        np.testing.assert_allclose(
            getattr(fast.telemetry(moved, u, 1.0), f),
            getattr(ref.telemetry(moved, u, 1.0), f),
            rtol=1e-12,
            err_msg=f,
        )
    moved[1, IDX["vx_mps"]] = 999.0
    with pytest.raises(ValueError, match="'vx_mps' = 999 at batch index 1"):
        fast.telemetry(moved, u, 1.0)
    with pytest.raises(ValueError, match="grip"):
        fast.telemetry(s, u, 0.0)  # the control and grip are checked on the fast path too


def test_latency_reports_the_previous_step():
    now, late = TargetDynamics(backend="numpy"), TargetDynamics(backend="numpy", latency=1)
    s0 = start(now, [20.0, 40.0])
    u = np.tile([[1.0, 1.0, 0.0, 3.0]], (2, 1))
    s1 = now.step(s0, u, 1.0)
    s2 = now.step(s1, u, 1.0)
    t_late, t_prev = late.telemetry(s2, u, 1.0), now.telemetry(s1, u, 1.0)
    for f in ("x_m", "vx_mps", "ay_g", "rpm", "slip_angle_deg", "force_feedback"):
        np.testing.assert_array_equal(getattr(t_late, f), getattr(t_prev, f), err_msg=f)
    assert not np.array_equal(now.telemetry(s2, u, 1.0).x_m, t_late.x_m)


def test_sensor_noise_is_seeded_and_scaled():
    s = start(TargetDynamics(), np.full(4000, 30.0))
    u = np.tile([[0.0, 0.5, 0.0, 3.0]], (4000, 1))
    clean = TargetDynamics(backend="numpy").telemetry(s, u, 1.0)
    a = TargetDynamics(noise_std=2.0, seed=7).telemetry(s, u, 1.0)
    b = TargetDynamics(noise_std=2.0, seed=7).telemetry(s, u, 1.0)
    c = TargetDynamics(noise_std=2.0, seed=8).telemetry(s, u, 1.0)
    np.testing.assert_array_equal(a.vx_mps, b.vx_mps)
    assert not np.array_equal(a.vx_mps, c.vx_mps)
    np.testing.assert_array_equal(a.x_m, clean.x_m)  # pose is not a sensor
    err = a.vx_mps - clean.vx_mps
    expected = 2.0 * TargetDynamics().target_params.noise_speed_mps
    assert abs(err.std() / expected - 1.0) < 0.05, f"vx noise std {err.std():.4f}"
    assert abs(err.mean()) < 4 * expected / np.sqrt(4000)


def test_digest_names_the_model_and_its_settings():
    digests = {
        TargetDynamics().params_digest(),
        TargetDynamics(latency=1).params_digest(),
        TargetDynamics(noise_std=1.0).params_digest(),
        OdeDynamics().params_digest(),
    }
    assert len(digests) == 4
    assert TargetDynamics(backend="numpy").params_digest() == TargetDynamics().params_digest()
