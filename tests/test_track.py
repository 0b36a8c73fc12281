"""Track geometry on analytic tracks with closed-form answers (circle, stadium), plus the
query contract: wrap continuity, hints, lap crossing, bad input, JAX == NumPy projection."""

import numpy as np
import pytest

from pia.track import circle_track, stadium_track
from pia.track.kernels import locate

R_M, W_M = 100.0, 12.0
RAY_ANGLES = np.deg2rad(np.linspace(-90.0, 90.0, 11))


@pytest.fixture(scope="module")
def circle():
    return circle_track(R_M, W_M)


@pytest.fixture(scope="module")
def stadium():
    return stadium_track(300.0, 60.0, 12.0)


def circle_ray_m(point, theta, radii, cap=200.0):
    """Distance from point along theta to the first of the circles (radii), closed form."""
    d = np.array([np.cos(theta), np.sin(theta)])
    best = cap
    for r in radii:
        b = point @ d
        disc = b * b - (point @ point - r * r)
        if disc < 0:
            continue
        for t in (-b - np.sqrt(disc), -b + np.sqrt(disc)):
            if t > 1e-9:
                best = min(best, t)
    return best


def test_circle_length_and_curvature(circle):
    # Tolerance 1e-3 relative: the spline through 2 m chords of a circle.
    assert circle.length_m == pytest.approx(2 * np.pi * R_M, rel=1e-5)
    np.testing.assert_allclose(circle.curvature_1pm, 1.0 / R_M, rtol=1e-3)
    np.testing.assert_allclose(
        np.linalg.norm(circle.left_border_xy, axis=1), R_M - W_M / 2, atol=1e-3
    )
    np.testing.assert_allclose(
        np.linalg.norm(circle.right_border_xy, axis=1), R_M + W_M / 2, atol=1e-3
    )


def test_circle_projection_offsets_and_s(circle):
    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * np.pi, 500)
    rad = rng.uniform(R_M - 5.5, R_M + 5.5, 500)
    xy = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    proj = circle.project(xy, None)
    # Anticlockwise from (R, 0): s = R * angle; left of travel = towards the centre.
    ds = np.abs(
        (proj.s_m - R_M * ang + circle.length_m / 2) % circle.length_m - circle.length_m / 2
    )
    assert ds.max() < 0.01, f"s off by up to {ds.max():.4f} m"
    np.testing.assert_allclose(proj.center_offset_m, R_M - rad, atol=2e-3)
    # A circle's minimum-curvature line is a circle: constant offset from the centerline.
    assert np.ptp(proj.center_offset_m - proj.raceline_offset_m) < 0.02


def test_circle_rays_closed_form(circle):
    rng = np.random.default_rng(1)
    n = 200
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = rng.uniform(R_M - 5.0, R_M + 5.0, n)
    xy = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    yaw = ang + np.pi / 2 + rng.normal(0, 0.2, n)
    rays = circle.ray_distances(xy, yaw, RAY_ANGLES, 200.0)
    expected = np.array(
        [
            [circle_ray_m(xy[i], yaw[i] + a, (R_M - W_M / 2, R_M + W_M / 2)) for a in RAY_ANGLES]
            for i in range(n)
        ]
    )
    err = np.abs(rays - expected)
    # Borders are chords within 0.025 m of the circle: a ray meeting the border at a
    # shallow angle phi is off by up to ~0.025 / sin(phi), so the bound is on percentiles.
    i, k = np.unravel_index(np.argmax(err), err.shape)
    p95 = np.percentile(err, 95)
    assert p95 < 0.1, f"95th percentile ray error {p95:.3f} m (worst: car {i} ray {k})"
    assert np.median(err) < 0.03, f"median ray error {np.median(err):.3f} m"


def test_circle_rays_exact_from_centerline(circle):
    rays = circle.ray_distances(np.array([[R_M, 0.0]]), np.array([np.pi / 2]), RAY_ANGLES)
    expected = [
        circle_ray_m(np.array([R_M, 0.0]), np.pi / 2 + a, (94.0, 106.0)) for a in RAY_ANGLES
    ]
    np.testing.assert_allclose(rays[0], expected, atol=0.1)  # chords: 0.025 m / sin(angle)
    assert rays[0, 0] == pytest.approx(W_M / 2, abs=0.01)  # -90 deg: straight to the right
    assert rays[0, -1] == pytest.approx(W_M / 2, abs=0.01)


def test_ray_cap_and_outside(stadium):
    # Middle of the lower straight, looking along it: the cap; off track: 0.
    xy = np.array([[0.0, 0.0], [0.0, -20.0]])
    rays = stadium.ray_distances(xy, np.zeros(2), np.array([0.0, np.pi / 2]), max_range_m=100.0)
    assert rays[0, 0] == pytest.approx(100.0)
    assert rays[0, 1] == pytest.approx(6.0, abs=0.01)
    np.testing.assert_array_equal(rays[1], 0.0)


def test_circle_contains(circle):
    pts = np.array([[[R_M + 5.95, 0.0], [R_M + 6.05, 0.0], [R_M - 5.95, 0.0], [R_M - 6.05, 0.0]]])
    np.testing.assert_array_equal(circle.contains(pts, np.array([0.0]))[0], [1, 0, 1, 0])
    np.testing.assert_array_equal(circle.contains(pts, None)[0], [1, 0, 1, 0])


def test_stadium_length_curvature_and_offsets(stadium):
    assert stadium.length_m == pytest.approx(2 * 300.0 + 2 * np.pi * 60.0, rel=1e-4)
    s = stadium.s_m
    on_straight = (s < 140) | ((s > 160 + np.pi * 60) & (s < 440 + np.pi * 60))
    assert np.abs(stadium.curvature_1pm[on_straight]).max() < 1e-4
    mid_arc = (s > 150 + 10) & (s < 150 + np.pi * 60 - 10)
    np.testing.assert_allclose(stadium.curvature_1pm[mid_arc], 1 / 60.0, rtol=2e-2)
    proj = stadium.project(np.array([[10.0, 3.0], [-20.0, -4.0]]), None)
    np.testing.assert_allclose(proj.s_m, [10.0, stadium.length_m - 20.0], atol=1e-3)
    np.testing.assert_allclose(proj.center_offset_m, [3.0, -4.0], atol=1e-3)


def test_wrap_continuity_with_hint(stadium):
    # A car driving across the start line (x = 0): s runs L - 2.25 ... L - 0.25, 0.25 ...
    # 1.75 in 0.5 m steps, with no jump, and the crossing is half-way through step 4.
    x = np.linspace(-2.25, 1.75, 9)
    xy = np.stack([x, np.full_like(x, 1.0)], axis=1)
    s_prev = stadium.length_m - 2.5
    out = []
    for p in xy:
        s_prev = float(stadium.project(p[None], np.array([s_prev])).s_m[0])
        out.append(s_prev)
    unwrapped = np.unwrap(np.array(out), period=stadium.length_m)
    np.testing.assert_allclose(np.diff(unwrapped), 0.5, atol=1e-3)
    frac = stadium.lap_crossing(np.array(out[:-1]), np.array(out[1:]))
    crossed = np.flatnonzero(~np.isnan(frac))
    assert crossed.tolist() == [4], f"lap crossing flagged at steps {crossed}"
    assert frac[4] == pytest.approx(0.5, abs=1e-3)


def test_lap_crossing_only_forwards(circle):
    length = circle.length_m
    frac = circle.lap_crossing(
        np.array([length - 1.0, 1.0, 10.0, length - 3.0]), np.array([3.0, length - 1.0, 12.0, 1.0])
    )
    assert frac[0] == pytest.approx(0.25)
    assert np.isnan(frac[1]) and np.isnan(frac[2])  # backwards, no crossing
    assert frac[3] == pytest.approx(0.75)


def test_curvature_ahead_wraps(stadium):
    rs = np.array([0.0, stadium.raceline.length_m - 10.0])
    ahead = stadium.raceline_curvature_ahead(rs, np.array([0.0, 25.0, 275.0]))
    assert ahead.shape == (2, 3)
    np.testing.assert_allclose(ahead[1, 1], stadium.raceline.curve.curvature_at(np.array([15.0])))
    assert ahead[0, 2] > 0  # 275 m ahead is in the first (left) turn of this stadium


def test_heading_at(circle):
    s = np.array([0.0, np.pi / 2 * R_M])
    np.testing.assert_allclose(circle.heading_at(s), [np.pi / 2, -np.pi], atol=1e-3)


def test_jax_projection_matches_numpy(stadium):
    rng = np.random.default_rng(2)
    s = rng.uniform(0, stadium.length_m, 300)
    xy = stadium.centerline.point_at(s) + rng.normal(0, 3.0, (300, 2))
    s_np, d_np = stadium.centerline.locate(xy, s + 1.0, iterations=3)
    s_jx, d_jx = locate(stadium.centerline, xy, s + 1.0, iterations=3)
    gap = np.abs((s_np - s_jx + stadium.length_m / 2) % stadium.length_m - stadium.length_m / 2)
    # float32 in the kernel: arclength up to ~1e3 m carries ~1e-4 m rounding.
    assert gap.max() < 2e-3, f"s differs by {gap.max():.2e} m"
    np.testing.assert_allclose(d_jx, d_np, atol=2e-3)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_bad_input_is_named(circle, bad):
    with pytest.raises(ValueError, match="xy contains NaN or inf"):
        circle.project(np.array([[R_M, bad]]))
    with pytest.raises(ValueError, match="shape"):
        circle.ray_distances(np.zeros(3), np.zeros(1), RAY_ANGLES)


def test_arrays_are_read_only(circle):
    with pytest.raises(ValueError):
        circle.xy[0, 0] = 1.0
    with pytest.raises(ValueError):
        circle.raceline.curvature_1pm[0] = 1.0


def test_cli_track_summary_and_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from cli import main

    out_png = tmp_path / "hazel.png"
    assert main(["track", "hazel", "--plot", str(out_png)]) == 0
    text = capsys.readouterr().out
    assert "lap length" in text and "tightest corner radius" in text
    assert out_png.stat().st_size > 10_000


def test_corridor_jax_walk_matches_numpy(stadium):
    from pia.track.corridor import walk_numpy

    rng = np.random.default_rng(3)
    n = 400  # > SMALL_BATCH_RAYS / 11, so ray_distances takes the JAX path
    s = rng.uniform(0, stadium.length_m, n)
    xy = stadium.centerline.point_at(s) + rng.normal(0, 2.0, (n, 2))
    yaw = stadium.heading_at(s) + rng.normal(0, 0.3, n)
    proj = stadium.project(xy, s)
    fast = stadium.ray_distances(xy, yaw, RAY_ANGLES, 200.0, s_hint_m=proj.s_m)
    cor = stadium.corridor
    quad = np.searchsorted(cor.gate_s_m, proj.s_m, side="right") - 1
    theta = (yaw[:, None] + RAY_ANGLES[None]).ravel()
    ref = walk_numpy(
        cor.left_xy,
        cor.right_xy,
        np.repeat(xy[:, 0], 11),
        np.repeat(xy[:, 1], 11),
        np.cos(theta),
        np.sin(theta),
        np.repeat(quad, 11),
        200.0,
    ).reshape(n, 11)
    inside = stadium.contains(xy[:, None, :], proj.s_m)[:, 0]
    # float32 kernel vs float64 reference: positions ~1e2-1e3 m carry ~1e-4 m rounding,
    # amplified by 1/sin(angle) for shallow hits.
    err = np.abs(fast - ref)[inside]
    assert np.percentile(err, 99) < 0.01, f"99th percentile {np.percentile(err, 99):.4f} m"


def test_curvature_ahead_jax_matches_numpy(stadium):
    rs = np.random.default_rng(4).uniform(0, stadium.raceline.length_m, 1000)  # JAX path
    dist = 25.0 * np.arange(12)
    fast = stadium.raceline_curvature_ahead(rs, dist)
    ref = stadium.raceline.curve.curvature_at(rs[:, None] + dist[None])
    # float32 arclength (~1e-4 m) times the curvature slope: far below 1e-5 1/m.
    np.testing.assert_allclose(fast, ref, atol=1e-5)


def _chord_rays(corridor, xy, theta, cap=200.0):
    """Brute force over the corridor's own border chords: the exact answer the walk must
    reproduce (so the chord approximation of the border does not enter the comparison)."""
    segs = []
    for b in (corridor.left_xy, corridor.right_xy):
        segs.append(np.stack([b, np.roll(b, -1, axis=0)], axis=1))
    a, b = np.concatenate(segs)[:, 0], np.concatenate(segs)[:, 1]
    out = np.full(theta.shape, cap)
    for i, (p, th) in enumerate(zip(xy, theta, strict=True)):
        d, e, w = np.array([np.cos(th), np.sin(th)]), b - a, a - p
        den = d[0] * e[:, 1] - d[1] * e[:, 0]
        ok = np.abs(den) > 1e-12
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / np.where(ok, den, 1.0)
        u = (w[:, 0] * d[1] - w[:, 1] * d[0]) / np.where(ok, den, 1.0)
        hit = ok & (u >= 0) & (u <= 1) & (t > 0)
        if hit.any():
            out[i] = min(cap, t[hit].min())
    return out


@pytest.mark.parametrize("name", ["stadium", "circle"])
def test_rays_from_points_on_and_near_gates(name, circle, stadium):
    """Ray origins on a gate, or a hair either side of it, off the centre line: the walk must
    start in the quad the ray points into (a wrong start quad returned 0 m before the fix:
    the oval's start line lies on gate 0, so every standing start saw zero-length rays)."""
    track = {"circle": circle, "stadium": stadium}[name]
    c = track.corridor
    rng = np.random.default_rng(3)
    n = 400
    gate = rng.integers(0, c.gate_s_m.shape[0], n)
    frac = rng.uniform(0.1, 0.9, n)  # across the gate, off the centre line
    mid = 0.5 * (c.left_xy + c.right_xy)
    ahead = np.roll(mid, -1, axis=0) - mid  # along the track, roughly normal to each gate
    normal = (ahead / np.linalg.norm(ahead, axis=1, keepdims=True))[gate]
    off = rng.choice([-1e-2, -1e-3, -1e-5, 0.0, 1e-5, 1e-3, 1e-2], n)
    xy = c.left_xy[gate] + frac[:, None] * (c.right_xy[gate] - c.left_xy[gate])
    xy = xy + off[:, None] * normal
    yaw = rng.uniform(-np.pi, np.pi, n)
    rays = track.ray_distances(xy, yaw, RAY_ANGLES)
    theta = (yaw[:, None] + RAY_ANGLES[None]).reshape(-1)
    expected = _chord_rays(c, np.repeat(xy, len(RAY_ANGLES), axis=0), theta).reshape(rays.shape)
    err = np.abs(rays - expected)
    # float32 walk + origins moved up to GATE_TOL_M (5 mm) off a gate; grazing rays amplify
    assert np.percentile(err, 99) < 0.05 and np.median(err) < 1e-3, (np.median(err), err.max())
    assert not np.any((rays < 1e-6) & (expected > 0.1)), "a ray stopped at its origin"
