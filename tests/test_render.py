"""rgb_array rendering in NumPy: the winding-number fill against a brute-force reference,
what lands on which pixel (asphalt, grass, car, its heading, a crash), the vector env's
whole-track view, and gymnasium's check_env with its render checks and matplotlib blocked."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pia.env import render
from pia.env.canvas import SUPERSAMPLE, Canvas, View, ring_edges, strip_edges, winding
from pia.env.racing import RacingEnv
from pia.env.vector import RacingVectorEnv
from pia.track import circle_track

ROOT = Path(__file__).resolve().parents[1]


def brute_force_winding(edges_uv: np.ndarray, height: int, width: int) -> np.ndarray:
    """Winding number of every pixel centre, one pixel against every edge (O(H W E)):
    edges crossing the pixel's row, left of it, counted +1 downwards and -1 upwards."""
    v, u = np.mgrid[0:height, 0:width] + 0.5  # (H, W)
    p, q = edges_uv[:, 0], edges_uv[:, 1]  # (E, 2)
    lo, hi = np.minimum(p[:, 1], q[:, 1]), np.maximum(p[:, 1], q[:, 1])
    crosses = (lo <= v[..., None]) & (v[..., None] < hi)  # (H, W, E)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = p[:, 0] + (v[..., None] - p[:, 1]) / (q[:, 1] - p[:, 1]) * (q[:, 0] - p[:, 0])
    left = crosses & (x < u[..., None])
    sign = np.where(q[:, 1] > p[:, 1], 1, -1)
    return (left * sign).sum(axis=-1)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(3, 9),
    st.integers(1, 3),
)
def test_winding_equals_brute_force_on_random_polygons(seed, vertices, rings):
    """Random (self-intersecting, overlapping, partly off-image) rings: every pixel's winding
    number equals the brute-force count."""
    rng = np.random.default_rng(seed)
    h, w = 23, 31
    ring = rng.uniform([-8.0, -8.0], [w + 8.0, h + 8.0], (rings, vertices, 2))
    edges = ring_edges(ring).reshape(-1, 2, 2)
    got = winding(edges, h, w)
    want = brute_force_winding(edges, h, w)
    bad = np.argwhere(got != want)
    assert not len(bad), f"{len(bad)} pixels differ, first {tuple(bad[0])}"


def test_winding_signs_strip_and_overlap():
    square = np.array([[2.0, 2.0], [8.0, 2.0], [8.0, 8.0], [2.0, 8.0]])  # (4, 2) in pixels
    w = winding(ring_edges(square), 10, 10)
    # Anticlockwise in (u, v) with v pointing down: -1 inside (6 x 6 centres), 0 outside.
    assert set(np.unique(w[2:8, 2:8])) == {-1} and (w.sum() == -36)
    assert (winding(ring_edges(square[::-1]), 10, 10) == -w).all()  # orientation flips sign
    # A strip (annulus) between two squares: the hole is outside.
    inner = np.array([[4.0, 4.0], [6.0, 4.0], [6.0, 6.0], [4.0, 6.0]])
    ann = winding(strip_edges(square, inner), 10, 10)
    assert (ann[4:6, 4:6] == 0).all() and (ann[2:4, 2:8] != 0).all()
    # Overlapping parts of one strip (a self-crossing track) add up instead of cancelling.
    both = winding(np.concatenate([ring_edges(square), ring_edges(square + 1.0)]), 10, 10)
    assert (both[3:8, 3:8] == -2).all()


def test_canvas_coverage_is_antialiased():
    """An edge through pixel centres half covers them (SUPERSAMPLE 2: 2 of 4 sub-samples)."""
    assert SUPERSAMPLE == 2
    view = View(x0_m=0.0, y1_m=4.0, px_per_m=1.0, height=4, width=4)
    canvas = Canvas(view, (0, 0, 0))
    rect = np.array([[0.0, 0.0], [2.5, 0.0], [2.5, 4.0], [0.0, 4.0]])  # x in [0, 2.5] m
    canvas.fill(ring_edges(rect), (200, 100, 0))
    img = canvas.image()
    assert (img[:, :2, 0] == 200).all() and (img[:, 2, 0] == 100).all() and (img[:, 3] == 0).all()
    assert (img[:, 2, 1] == 50).all()


@pytest.fixture(scope="module")
def circle():
    return circle_track(100.0, 12.0)


def pixel(view: View, xy) -> tuple[int, int]:
    u, v = view.to_px(np.asarray(xy, np.float64))
    return int(v), int(u)  # (row, col)


def test_topdown_pixels_track_grass_car_heading(circle):
    env = RacingEnv(track=circle, render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (480, 480, 3) and img.dtype == np.uint8
    tel = env.core.state.tel
    x, y, yaw = float(tel.x_m[0]), float(tel.y_m[0]), float(tel.yaw_rad[0])
    view = View.centred(np.array([x, y]), 120.0, 480)
    assert view.px_per_m == 4.0
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    xy = np.array([x, y])
    r_car = np.hypot(x, y)

    def colour(point):
        return tuple(int(c) for c in img[pixel(view, point)])

    assert colour(xy) == render.CAR
    assert colour(xy + 2.7 * fwd) == render.CAR  # the nose points along the heading
    assert colour(xy - 2.7 * fwd) != render.CAR  # the tail ends 1.65 m behind the CoG
    # Grass beyond the outer border (radius 106 m) and inside the inner one (94 m).
    out = xy * (106.0 + 4.0) / r_car
    assert colour(out) == render.GRASS and colour(xy * (94.0 - 4.0) / r_car) == render.GRASS
    # Asphalt 3 m outwards of the car (between the racing line and the border line).
    assert colour(xy * (r_car + 3.0) / r_car) == render.ASPHALT
    assert r_car + 3.0 < 106.0 - render.BORDER_LINE_M - 0.5
    # White border line 0.3 m inside the outer border.
    assert colour(xy * (106.0 - 0.3) / r_car) == render.LINE_WHITE
    env.core.state.reason[0] = 1  # a crash turns the car red
    assert tuple(int(c) for c in env.render()[pixel(view, xy)]) == render.CAR_CRASHED


def test_vector_env_renders_whole_track_with_every_car(circle):
    env = RacingVectorEnv(3, track=circle, start="random", render_mode="rgb_array")
    env.reset(seed=1)
    img = env.render()
    assert img.shape == (480, 480, 3)
    is_car = (img == np.array(render.CAR, np.uint8)).all(axis=-1)
    lo, hi = render.track_layers(circle).bbox_m + np.array([[-1.0], [1.0]]) * render.MARGIN_M
    view = View.centred(0.5 * (lo + hi), float(np.max(hi - lo)), 480)
    tel = env.core.state.tel
    for k in range(3):
        r, c = pixel(view, [tel.x_m[k], tel.y_m[k]])
        assert is_car[r - 1 : r + 2, c - 1 : c + 2].any(), f"car {k} not drawn at {(r, c)}"


def test_check_env_renders_without_matplotlib():
    """gymnasium's check_env renders every advertised mode; with matplotlib made unimportable
    (as in a core install) it must pass, and matplotlib must never be imported."""
    script = textwrap.dedent(
        """
        import sys
        sys.modules["matplotlib"] = None  # any `import matplotlib` now raises ImportError
        import warnings
        import gymnasium
        from gymnasium.utils.env_checker import check_env
        import pia
        from pia.track import circle_track
        env = gymnasium.make("pia/Racing-v0", track=circle_track(100.0, 12.0),
                             render_mode="rgb_array", max_episode_steps=50)
        with warnings.catch_warnings():
            warnings.filterwarnings("error", ".*render")  # a render warning fails the test
            check_env(env.unwrapped)
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (480, 480, 3) and frame.dtype.name == "uint8", frame.shape
        assert sys.modules["matplotlib"] is None
        print("ok")
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]
