"""The fused per-step track queries (pia/track/fused.py, the fast layer) equal the track's
own queries (the spec) at stated tolerances, and the env runs either."""

from __future__ import annotations

import numpy as np
import pytest

from pia.env import observation as ob
from pia.env.core import WHEEL_TEST_MARGIN_M, _wheels_out, wheel_body, wheel_positions
from pia.env.driver import ReferenceDriver
from pia.env.racing import RacingEnv, make_core
from pia.params import F3
from pia.track import corridor, load_track
from pia.track.fused import FUSED_MAX_CARS, FusedQueries

TRACKS = ("oval", "redwood", "alder")
TRACK_WIDTH_M = 1.6
S_TOL_M = 1e-9  # projections: the same float64 formulas, rounding only
RAY_TOL_M = 1e-6  # rays against the float64 NumPy walk (corridor.walk_numpy)


def _queries(track) -> FusedQueries:
    return FusedQueries(
        track, ob.RAY_ANGLES_RAD, ob.MAX_RAY_M, ob.CURVATURE_AHEAD_M, WHEEL_TEST_MARGIN_M
    )


def _cars(track, rng, n: int, reach: float = 1.05):
    """n car poses on (and, with reach > 1, just off) the track, and a hint near each."""
    s0 = rng.uniform(0, track.length_m, n)
    wl, wr = track.widths_at(s0)
    off = rng.uniform(-1, 1, n) * np.minimum(wl, wr) * reach
    c, h = track.centerline.point_at(s0), track.centerline.heading_at(s0)
    xy = c + off[:, None] * np.stack([-np.sin(h), np.cos(h)], -1)
    return xy, h + rng.normal(0, 0.3, n), s0 + rng.normal(0, 2.0, n)


def _spec(track, xy, yaw, hint, monkeypatch):
    """The env's queries through the track's own methods, rays by the float64 NumPy walk."""
    monkeypatch.setattr(corridor, "SMALL_BATCH_RAYS", 1 << 30)
    p = track.project(xy, hint)
    rays = track.ray_distances(xy, yaw, ob.RAY_ANGLES_RAD, ob.MAX_RAY_M, s_hint_m=p.s_m)
    curv = track.raceline_curvature_ahead(p.raceline_s_m, ob.CURVATURE_AHEAD_M)
    wheels = wheel_positions(xy[:, 0], xy[:, 1], yaw, F3.lf_m, F3.lr_m, TRACK_WIDTH_M)
    return p, rays, curv, _wheels_out(track, wheels, p.s_m, p.center_offset_m)


def _check(q, spec):
    p, rays, curv, out = spec
    np.testing.assert_allclose(q.s_m, p.s_m, atol=S_TOL_M, rtol=0)
    np.testing.assert_allclose(q.center_offset_m, p.center_offset_m, atol=S_TOL_M, rtol=0)
    np.testing.assert_allclose(q.raceline_s_m, p.raceline_s_m, atol=S_TOL_M, rtol=0)
    np.testing.assert_allclose(q.raceline_offset_m, p.raceline_offset_m, atol=S_TOL_M, rtol=0)
    np.testing.assert_allclose(q.rays_m, rays, atol=RAY_TOL_M, rtol=0)
    np.testing.assert_allclose(q.curvature_1pm, curv, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(q.wheels_out, out)


@pytest.mark.parametrize("name", TRACKS)
def test_fused_queries_equal_the_spec(name, monkeypatch):
    track = load_track(name)
    fq, rng = _queries(track), np.random.default_rng(7)
    body = wheel_body(F3.lf_m, F3.lr_m, TRACK_WIDTH_M)
    wheels_off = 0
    for _ in range(6):
        xy, yaw, hint = _cars(track, rng, FUSED_MAX_CARS)
        q = fq(xy[:, 0], xy[:, 1], yaw, hint, body)
        spec = _spec(track, xy, yaw, hint, monkeypatch)
        _check(q, spec)
        wheels_off += int(spec[3].sum())
    assert wheels_off > 0  # some cars had wheels off: the wheel test was exercised


def test_fused_rays_of_cars_on_a_gate(monkeypatch):
    """Cars on a gate line (the start-quad shift of Corridor.start_quads) and off the
    track (rays 0) give the spec's rays."""
    track = load_track("redwood")
    cor = track.corridor
    gates = np.arange(0, len(cor.gate_s_m), max(len(cor.gate_s_m) // 8, 1))[:FUSED_MAX_CARS]
    f = np.linspace(0.2, 0.8, len(gates))[:, None]
    xy = cor.left_xy[gates] + f * (cor.right_xy[gates] - cor.left_xy[gates])
    yaw = track.heading_at(cor.gate_s_m[gates])
    xy[0] += 50.0 * np.array([np.cos(yaw[0] + np.pi / 2), np.sin(yaw[0] + np.pi / 2)])  # off
    hint = cor.gate_s_m[gates]
    q = _queries(track)(xy[:, 0], xy[:, 1], yaw, hint, wheel_body(F3.lf_m, F3.lr_m, 1.6))
    _check(q, _spec(track, xy, yaw, hint, monkeypatch))
    assert np.all(q.rays_m[0] == 0.0) and np.all(q.rays_m[1:] > 0.0)


def test_a_car_gets_the_same_numbers_alone_and_in_a_batch():
    track = load_track("alder")
    fq = _queries(track)
    xy, yaw, hint = _cars(track, np.random.default_rng(3), FUSED_MAX_CARS)
    body = wheel_body(F3.lf_m, F3.lr_m, TRACK_WIDTH_M)
    batch = fq(xy[:, 0], xy[:, 1], yaw, hint, body)
    for i in (0, 5):
        alone = fq(xy[i : i + 1, 0], xy[i : i + 1, 1], yaw[i : i + 1], hint[i : i + 1], body)
        for a, b in zip(alone, batch, strict=True):
            np.testing.assert_array_equal(a[0], b[i])
    with pytest.raises(ValueError, match="at most"):
        n = FUSED_MAX_CARS + 1
        fq(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), body)


@pytest.mark.parametrize("name", ("oval", "alder"))
def test_env_on_fused_queries_drives_as_on_the_spec(name):
    """The reference driver's episode start on both layers: the same observations to the
    rays' float32 rounding (the spec's ray kernel), the same laps and end."""
    envs = [RacingEnv(track=name, queries=q, start="mixed") for q in ("fused", "reference")]
    assert envs[0].core.params.fused is not None and envs[1].core.params.fused is None
    driver = ReferenceDriver(envs[0].core.track)
    outs = [env.reset(seed=4)[0] for env in envs]
    for t in range(400):
        action = driver.act(envs[1].core)[0]
        steps = [env.step(action) for env in envs]
        (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = steps
        np.testing.assert_allclose(o1, o2, atol=1e-5, rtol=0, err_msg=f"step {t}")
        assert (te1, tr1, i1["lap_count"], i1["wheels_out"]) == (te2, tr2, i2["lap_count"],
                                                                i2["wheels_out"])  # fmt: skip
        assert abs(r1 - r2) < 1e-9
        if te1 or tr1:
            break
    assert outs[0].shape == (ob.OBS_DIM,)


def test_queries_choice_is_checked():
    track = load_track("oval")
    with pytest.raises(ValueError, match="queries='bogus'"):
        make_core(1, track, "ode", queries="bogus")
    assert make_core(1, track, "ode").params.fused is not None  # auto: fused for one car
    assert make_core(FUSED_MAX_CARS + 1, track, "ode").params.fused is None
    with pytest.raises(ValueError, match="at most"):
        make_core(FUSED_MAX_CARS + 1, track, "ode", queries="fused")


def test_fused_needs_a_pia_track():
    class Bare:  # what the core needs of a track, without the tables the fused layer reads
        def __init__(self, track):
            for a in ("length_m", "raceline", "start_xy", "start_heading_rad", "project",
                      "ray_distances", "contains", "raceline_curvature_ahead"):  # fmt: skip
                setattr(self, a, getattr(track, a))

    bare = Bare(load_track("oval"))
    with pytest.raises(ValueError, match="needs a pia.track.Track"):
        make_core(1, bare, "ode", queries="fused")
    assert make_core(1, bare, "ode").params.fused is None
