"""Property tests (Hypothesis) for the track loader: a random centerline, smooth or noisy or
degenerate, either loads as a track that satisfies its geometric invariants or fails with a
TrackGeometryError naming the input; never a raw numpy error.

Invariants of a loaded track: positive finite length; borders that do not cross (checked by
brute force over every pair of segments, independently of pia.track.validate; only the small
loops of tolerated hairpin pinches, within 10 m along the track, are let through); every
centerline point inside the corridor; the projection of a centerline point is that point
(s within 1 cm, offset within 1 cm: float32 JAX kernel for more than 256 points).

Default tier: a dozen examples per test (~10 s); `--slow`: 200.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

from pia.track import Track, TrackGeometryError

TOL_M = 0.01  # projection tolerance: float32 positions of ~1 km resolve ~0.1 mm, Newton 3 steps


def hypothesis_settings(request, fast: int = 12, slow: int = 200) -> settings:
    """Few deterministic examples by default, many under --slow (tests/conftest.py)."""
    return settings(
        max_examples=slow if request.config.getoption("--slow") else fast,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


@st.composite
def smooth_loops(draw):
    """A star-shaped loop r(theta) = R (1 + sum a_k cos(k theta + phi_k)) with random widths
    and point noise: most load, some fold or overlap (wide, noisy, tight)."""
    radius = draw(st.floats(10.0, 150.0))
    n = draw(st.integers(16, 240))
    ks = draw(st.lists(st.floats(-0.15, 0.15), min_size=3, max_size=3))
    phases = draw(st.lists(st.floats(0.0, 2 * np.pi), min_size=3, max_size=3))
    theta = 2 * np.pi * np.arange(n) / n
    r = radius * (
        1
        + sum(
            a * np.cos((k + 2) * theta + p) for k, (a, p) in enumerate(zip(ks, phases, strict=True))
        )
    )
    pts = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pts = pts + rng.normal(0.0, draw(st.sampled_from([0.0, 0.0, 0.1, 1.0, 5.0])), pts.shape)
    half = draw(st.floats(1.5, 40.0))
    wave = draw(st.floats(0.0, 0.5)) * np.sin(theta * draw(st.integers(1, 5)))
    wr, wl = half * (1 + wave), half * (1 - 0.5 * wave) * draw(st.floats(0.5, 1.5))
    if draw(st.booleans()):  # clockwise
        pts, wr, wl = pts[::-1].copy(), wl[::-1].copy(), wr[::-1].copy()
    return pts, wr, wl


@st.composite
def degenerate_loops(draw):
    """Inputs with one defect each: collinear, repeated, NaN/inf, non-positive widths, too
    few points, too small, closed, wrong shapes, huge widths."""
    pts, wr, wl = draw(smooth_loops())
    n = len(pts)
    i = draw(st.integers(0, n - 1))
    kind = draw(
        st.sampled_from(
            ["line", "repeat", "nan", "inf", "width0", "widthneg", "few", "tiny", "closed",
             "shape", "huge", "widthnan", "wshape"]
        )
    )  # fmt: skip
    note(f"defect {kind} at {i}")
    if kind == "line":
        t = np.sort(draw(st.lists(st.floats(-500, 500), min_size=n, max_size=n, unique=True)))
        pts = np.stack([t, 0.3 * t + 7.0], axis=1)
    elif kind == "repeat":
        pts = np.insert(pts, i, pts[i], axis=0)[:n]
    elif kind in ("nan", "inf"):
        pts[i, draw(st.integers(0, 1))] = np.nan if kind == "nan" else -np.inf
    elif kind in ("width0", "widthneg", "widthnan"):
        wr[i] = {"width0": 0.0, "widthneg": -draw(st.floats(1e-6, 50.0)), "widthnan": np.nan}[kind]
    elif kind == "few":
        k = draw(st.integers(1, 15))
        pts, wr, wl = pts[:: max(1, n // k)][:k], wr[:k], wl[:k]
    elif kind == "tiny":
        pts = pts * draw(st.floats(1e-6, 0.05))
    elif kind == "closed":
        pts, wr, wl = np.vstack([pts, pts[:1]]), np.r_[wr, wr[0]], np.r_[wl, wl[0]]
    elif kind == "shape":
        pts = pts[:, :1]
    elif kind == "huge":
        wr = wr * draw(st.floats(10.0, 1e6))
    elif kind == "wshape":
        wl = wl[:-1]
    return pts, wr, wl


def brute_force_border_crossings(track: Track, skip_m: float = 10.0) -> list[tuple[int, int]]:
    """Every pair of crossing border segments (over both borders), except pairs on the same
    border within skip_m of each other along the track; O(M^2) in chunks."""
    borders = np.concatenate([track.left_border_xy, track.right_border_xy])  # (2M, 2)
    m = track.xy.shape[0]
    side = np.repeat([0, 1], m)
    s = np.tile(track.s_m, 2)
    a = borders
    b = np.concatenate(
        [np.roll(track.left_border_xy, -1, 0), np.roll(track.right_border_xy, -1, 0)]
    )
    out = []
    for lo in range(0, 2 * m, 256):
        p = np.arange(lo, min(lo + 256, 2 * m))[:, None]  # (C, 1)
        q = np.arange(2 * m)[None, :]  # (1, 2M)

        def orient(u, v, w):
            return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (
                w[..., 0] - u[..., 0]
            )

        d1, d2 = orient(a[q], b[q], a[p]), orient(a[q], b[q], b[p])
        d3, d4 = orient(a[p], b[p], a[q]), orient(a[p], b[p], b[q])
        hit = (d1 * d2 < 0) & (d3 * d4 < 0)
        ds = np.abs(s[p] - s[q])
        ds = np.minimum(ds, track.length_m - ds)
        hit &= ~((side[p] == side[q]) & (ds < skip_m)) & (p < q)
        out += [(int(i), int(j)) for i, j in zip(*np.nonzero(hit), strict=True)]
    return out


def check_or_named_error(pts, wr, wl) -> Track | None:
    try:
        track = Track.from_centerline("random", pts, wr, wl)
    except TrackGeometryError as err:
        assert str(err).startswith("array input: "), str(err)
        note(str(err))
        return None
    assert np.isfinite(track.length_m) and track.length_m > 0.0
    crossings = brute_force_border_crossings(track)
    assert not crossings, f"borders cross at segment pairs {crossings[:5]}"
    pts_in = track.xy[:, None, :]  # (M, 1, 2)
    assert track.contains(pts_in, track.s_m).all()
    proj = track.project(track.xy, track.s_m)
    gap = np.abs((proj.s_m - track.s_m + track.length_m / 2) % track.length_m - track.length_m / 2)
    assert gap.max() < TOL_M and np.abs(proj.center_offset_m).max() < TOL_M
    free = track.project(track.xy)  # global: the clearance grid (no self-crossing here)
    gap = np.abs((free.s_m - track.s_m + track.length_m / 2) % track.length_m - track.length_m / 2)
    assert gap.max() < TOL_M, f"global projection off by {gap.max():.3g} m"
    return track


def test_random_smooth_loops_load_or_fail_by_name(request):
    loaded = []

    @hypothesis_settings(request)
    @given(smooth_loops())
    def check(loop):
        loaded.append(check_or_named_error(*loop) is not None)

    check()
    assert any(loaded), "no random loop loaded: the generator only makes bad tracks"


def test_random_degenerate_loops_fail_by_name(request):
    @hypothesis_settings(request)
    @given(degenerate_loops())
    def check(loop):
        check_or_named_error(*loop)

    check()


@pytest.mark.parametrize("ratio", [0.5, 0.9, 1.1, 2.0])
def test_width_against_radius_boundary(ratio):
    # A circle of radius 20 m and half-width ratio x 20 m: it loads below the radius and
    # folds above it (1.1: the inner border runs 2 pi 20 x 0.1 = 12.6 m backwards).
    radius = 20.0
    if ratio > 1.0:
        with pytest.raises(TrackGeometryError, match="exceeds the curvature radius 20 m"):
            Track.circle(radius, 2 * radius * ratio)
    else:
        track = check_or_named_error(*circle_input(radius, ratio * radius))
        assert track is not None and track.length_m == pytest.approx(2 * np.pi * radius, rel=1e-3)


def circle_input(radius_m: float, half_width_m: float):
    theta = 2 * np.pi * np.arange(64) / 64
    pts = radius_m * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    return pts, np.full(64, half_width_m), np.full(64, half_width_m)
