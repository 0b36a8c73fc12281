"""The env's fused step (pia/env/fused_step.py: the ODE period, its telemetry and the track
queries in one jitted call) equals the spec path: the NumPy ODE, its telemetry and the
track's own queries."""

from __future__ import annotations

import numpy as np
import pytest

from pia.dynamics.ode import OdeDynamics
from pia.env.core import wheel_body
from pia.env.driver import ReferenceDriver
from pia.env.racing import RacingEnv, make_core
from pia.params import F3
from pia.track import load_track

STATE_ATOL = np.array([1e-9, 1e-9, 1e-11, 1e-10, 1e-10, 1e-11])  # as tests/test_ode_jax.py


def test_fused_step_equals_dynamics_then_telemetry_then_queries():
    track = load_track("redwood")
    core = make_core(4, track, "ode")
    fs, dyn = core.params.fused_step, core.params.dynamics
    assert fs is not None
    rng = np.random.default_rng(0)
    s = rng.uniform(0, track.length_m, 4)
    xy, yaw = track.centerline.point_at(s), track.heading_at(s)
    x = np.column_stack([xy, yaw, rng.uniform(0.5, 60, 4), rng.normal(0, 1, 4),
                         rng.normal(0, 0.3, 4)])  # fmt: skip
    u = np.column_stack([rng.uniform(-2, 2, 4), rng.uniform(0, 1, 4), [0, 0, 0.5, 1],
                         [1, 2, 4, 6]])  # fmt: skip
    g = np.array([1.0, 0.86, 0.94, 1.0])
    body = wheel_body(F3.lf_m, F3.lr_m, 1.6)
    x1, tel, q = fs(x, u, g, s, body)
    want = dyn.step(x, u, g)
    assert np.all(np.abs(x1 - want) <= STATE_ATOL)
    ref = dyn.telemetry(want, u, g)
    for name in ("x_m", "y_m", "yaw_rad", "vx_mps", "vy_mps", "yaw_rate_radps",
                 "steer_wheel_deg", "slip_angle_deg"):  # fmt: skip
        np.testing.assert_allclose(getattr(tel, name), getattr(ref, name), atol=1e-9, rtol=0)
    for name, tol in (("ax_g", 1e-9), ("ay_g", 1e-9), ("rpm", 1e-6), ("gear", 0),
                      ("force_feedback", 1e-11)):  # fmt: skip
        np.testing.assert_allclose(getattr(tel, name), getattr(ref, name), atol=tol, rtol=0)
    p = track.project(np.column_stack([ref.x_m, ref.y_m]), s)
    np.testing.assert_allclose(q.s_m, p.s_m, atol=1e-8, rtol=0)
    np.testing.assert_allclose(q.raceline_offset_m, p.raceline_offset_m, atol=1e-8, rtol=0)


@pytest.mark.parametrize("name,start", [("oval", "line"), ("alder", "mixed")])
def test_env_on_the_fused_step_drives_as_on_the_spec(name, start):
    """The reference driver's first 500 steps on both layers: the same observations to
    1e-5 (scaled units), rewards to 1e-9, the same laps, wheels and end."""
    fast, spec = (RacingEnv(track=name, queries=q, start=start) for q in ("auto", "reference"))
    assert fast.core.params.fused_step is not None and spec.core.params.fused_step is None
    driver = ReferenceDriver(spec.core.track)
    o1, o2 = fast.reset(seed=5)[0], spec.reset(seed=5)[0]
    np.testing.assert_array_equal(o1, o2)  # reset: both on the spec (no hint yet)
    for t in range(500):
        action = driver.act(spec.core)[0]
        (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = fast.step(action), spec.step(action)
        np.testing.assert_allclose(o1, o2, atol=1e-5, rtol=0, err_msg=f"step {t}")
        assert abs(r1 - r2) < 1e-9, t
        keys = ("lap_count", "wheels_out", "reason")
        assert (te1, tr1, *(i1[k] for k in keys)) == (te2, tr2, *(i2[k] for k in keys)), t
        if te1 or tr1:
            break
    assert i1["distance_m"] > 100.0  # the driver drove: the comparison covered motion


def test_a_state_that_is_not_finite_is_named_by_the_dynamics():
    core = make_core(1, load_track("oval"), "ode")
    core.reset()
    dyn = core.state.dyn.copy()
    dyn[0, 4] = np.nan
    core.state = core.state._replace(dyn=dyn)
    with pytest.raises(ValueError, match="vy"):
        core.step(np.zeros((1, 3)))


def test_only_a_dynamics_with_a_jax_model_is_fused():
    track = load_track("oval")
    assert make_core(1, track, "ode_simplified").params.fused_step is None
    assert make_core(1, track, "ode_simplified").params.fused is not None  # queries still
    assert make_core(1, track, OdeDynamics(params=F3)).params.fused_step is not None
    assert make_core(1, track, "ode", queries="reference").params.fused_step is None
