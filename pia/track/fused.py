"""Fast layer: one step's track queries for a few cars in one jitted float64 call.

Every env step asks the track five things about each car: where it is along the centerline
and the racing line (`Track.project` from last step's s), the 11 border rays
(`Track.ray_distances`), the racing-line curvature ahead (`Track.raceline_curvature_ahead`)
and how many wheels are off the track (`Track.contains`, through the env's margin test).
In NumPy (the spec of each query, pia/track/geometry.py, curves.py, corridor.py) a single car
pays NumPy's per-call overhead ~1,500 times a step (~5 ms); the batched JAX kernels pay one
dispatch per kernel call, and the ray walk several. Here the same formulas, in the same
order, run as one XLA program per step in float64, so one car costs one dispatch; the Newton
projection and the curvature look-ahead are pia.track.kernels' own functions and each quad
of the walk is corridor.walk_quad, inlined into this program.

Equal to the spec (tests/test_track_fused.py): projection, curvature and wheel counts to
float64 rounding (1e-9 m), rays to 1e-6 m of `walk_numpy`, the float64 NumPy walk (the
batched float32 kernel is within ~1e-3 m of it); where they disagree beyond that, the spec
is right. Used by the env core for up to `FUSED_MAX_CARS` cars (`queries="auto"`), never for
the first projection of an episode (no hint: the global search stays NumPy).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pia.jax_x64 import x64
from pia.track import kernels
from pia.track.corridor import GATE_TOL_M, walk_quad

FUSED_MAX_CARS = 8
"""Largest batch the env core hands to the fused queries by default: above it the batched
kernels' per-call cost is spread over enough cars (bench/bench_env.py measures both)."""
MAX_QUADS = 256
"""Corridor quads a ray may cross (as Corridor.ray_distances)."""
QUADS_PER_TRIP = 4
"""Quads walked per trip of the walk's loop (unrolled: on a CPU a loop trip costs more than
the arithmetic of one quad; a ray that ends mid-trip just stops changing)."""
NEWTON_ITERATIONS = 3
"""Newton steps of every projection (as Track.project and Track.contains)."""


class StepQueries(NamedTuple):
    """What the env core reads of the track in one step, per car (N,) unless noted."""

    s_m: np.ndarray
    """Centerline arclength (Projection.s_m)."""
    center_offset_m: np.ndarray
    raceline_s_m: np.ndarray
    raceline_offset_m: np.ndarray
    rays_m: np.ndarray
    """(N, K) border distances along yaw + the ray angles, 0 off the track."""
    curvature_1pm: np.ndarray
    """(N, J) racing-line curvature at raceline_s + the look-ahead distances."""
    wheels_out: np.ndarray
    """Wheels (of the P wheel offsets) off the track, int."""


class _Curve(NamedTuple):
    """A ClosedCurve's grid as pia.track.kernels' jitted queries take it (float64 here)."""

    xy: jax.Array  # (M, 2)
    heading: jax.Array  # (M,)
    kappa: jax.Array  # (M,)
    length: jax.Array  # ()


class _Tables(NamedTuple):
    """Every array the queries read, float64 device copies (a pytree: one jit argument)."""

    center: _Curve
    line: _Curve
    widths_xp: jax.Array  # PeriodicInterp's extended table
    width_left: jax.Array
    width_right: jax.Array
    width_period: jax.Array
    map_xp: jax.Array  # Raceline.s_from_center's table
    map_fp: jax.Array
    map_c0: jax.Array
    map_period: jax.Array
    gate_s: jax.Array  # (G,)
    gates: jax.Array  # (G, 6) rows [left x, y, right x, y, normal x, y]
    angles: jax.Array  # (K,)
    max_ray: jax.Array  # ()
    ahead: jax.Array  # (J,)
    margin: jax.Array  # () the wheel test's margin


def _curve(c) -> _Curve:
    arrays = (c.xy, c.heading_rad, c.curvature_1pm, c.length_m)
    return _Curve(*(jnp.asarray(a, jnp.float64) for a in arrays))


# -- the spec's formulas, in jnp (names as in curves.py, geometry.py, corridor.py) ---------
def _locate(c: _Curve, x, y, s):
    """ClosedCurve.locate of points (x, y) (any shape) from s: the kernels' Newton projection
    (pia.track.kernels._locate, inlined into this program), in float64."""
    pts = jnp.stack([x.reshape(-1), y.reshape(-1)], axis=-1)
    s, offset = kernels._locate(*c, pts, s.reshape(-1), NEWTON_ITERATIONS)
    return s.reshape(x.shape), offset.reshape(x.shape)


def _widths(t: _Tables, s):
    x = jnp.mod(s, t.width_period)
    return jnp.interp(x, t.widths_xp, t.width_left), jnp.interp(x, t.widths_xp, t.width_right)


def _start_quads(t: _Tables, x, y, dx, dy, quad):
    """Corridor.start_quads for the K rays (N, K) of cars at (x, y) (N,) in quads (N,)."""
    g = t.gate_s.shape[0]

    def dist(px, py, row):  # signed distance to a gate line (a `gates` row), > 0 ahead
        return (px - row[..., 0]) * row[..., 4] + (py - row[..., 1]) * row[..., 5]

    q = jnp.mod(quad, g)
    for _ in range(2):
        q1 = jnp.mod(q + 1, g)
        q = jnp.where(dist(x, y, t.gates[q]) < 0.0, jnp.mod(q - 1, g),
                      jnp.where(dist(x, y, t.gates[q1]) >= 0.0, q1, q))  # fmt: skip
    shape = dx.shape
    px, py = jnp.broadcast_to(x[:, None], shape), jnp.broadcast_to(y[:, None], shape)
    qr = jnp.broadcast_to(q[:, None], shape)
    # Rays of a car within GATE_TOL_M of a gate start GATE_TOL_M from it, on the side they
    # point into (a car away from both gates is unchanged: `near` is False for its rays).
    for gate, next_gate in ((qr, False), (jnp.mod(qr + 1, g), True)):
        row = t.gates[gate]
        d = dist(px, py, row)
        near = jnp.abs(d) < GATE_TOL_M
        forward = dx * row[..., 4] + dy * row[..., 5] >= 0.0
        shift = jnp.where(near, jnp.where(forward, GATE_TOL_M, -GATE_TOL_M) - d, 0.0)
        px, py = px + shift * row[..., 4], py + shift * row[..., 5]
        if next_gate:
            qr = jnp.where(near & forward, gate, qr)
        else:
            qr = jnp.where(near & ~forward, jnp.mod(gate - 1, g), qr)
    return qr, px, py


def _walk(t: _Tables, ox, oy, dx, dy, quad):
    """corridor.walk_numpy (float64): distance of each ray to the first border."""
    g = t.gate_s.shape[0]

    def cond(state):
        it, _, _, active, _ = state
        return (it < MAX_QUADS) & jnp.any(active)

    def body(state):
        for _ in range(QUADS_PER_TRIP):
            state = quad_step(state)
        return state

    def quad_step(state):
        it, q, t_in, active, result = state
        q1 = jnp.mod(q + 1, g)
        a, b = t.gates[q], t.gates[q1]  # this quad's gates: [left x, y, right x, y, ...]
        gate0 = (a[..., 0], a[..., 1], a[..., 2], a[..., 3])
        gate1 = (b[..., 0], b[..., 1], b[..., 2], b[..., 3])
        rays = (ox, oy, dx, dy)
        return it + 1, *walk_quad(rays, q, q1, g, gate0, gate1, t_in, active, result, t.max_ray)

    init = (0, quad, jnp.zeros_like(ox), jnp.ones(ox.shape, bool), jnp.full_like(ox, t.max_ray))
    _, _, t_in, active, result = jax.lax.while_loop(cond, body, init)
    return jnp.minimum(jnp.where(active, t_in, result), t.max_ray)


def step_queries(t: _Tables, cars, wheel_body):
    """Every query of one env step for cars (4, N) = [x, y, yaw, last step's s (the
    hint)]: (N, 5 + K + J) = [s, offset, raceline s, raceline offset, wheels out, rays,
    curvatures]."""
    x, y, yaw, s_hint = cars
    # Track.project: centerline from the hint, the racing line from the mapped s
    s, d = _locate(t.center, x, y, s_hint)
    q = jnp.mod(s - t.map_c0, t.map_period)
    rs0 = jnp.mod(jnp.interp(q, t.map_xp, t.map_fp), t.line.length)
    rs, rd = _locate(t.line, x, y, rs0)
    # Track.ray_distances(s_hint_m=s): projects again from s, then walks the corridor
    s2, d2 = _locate(t.center, x, y, s)
    wl2, wr2 = _widths(t, s2)
    quad = jnp.searchsorted(t.gate_s, jnp.mod(s2, t.center.length), side="right") - 1
    theta = yaw[:, None] + t.angles[None, :]
    dx, dy = jnp.cos(theta), jnp.sin(theta)
    qr, ox, oy = _start_quads(t, x, y, dx, dy, quad.astype(jnp.int32))
    rays = _walk(t, ox, oy, dx, dy, qr)
    rays = jnp.where(((d2 <= wl2) & (d2 >= -wr2))[:, None], rays, 0.0)
    # Track.raceline_curvature_ahead
    curv = kernels._curvature_ahead(t.line.kappa, t.line.length, rs, t.ahead)
    # the env's wheel test (core._wheels_out): only cars near a border are tested
    c, sn = jnp.cos(yaw)[:, None], jnp.sin(yaw)[:, None]
    bx, by = wheel_body[:, 0][None], wheel_body[:, 1][None]
    wx, wy = x[:, None] + c * bx - sn * by, y[:, None] + sn * bx + c * by  # (N, P)
    wl, wr = _widths(t, s)
    near = (d > wl - t.margin) | (d < -wr + t.margin)
    sw, dw = _locate(t.center, wx, wy, jnp.broadcast_to(s[:, None], wx.shape))
    wlw, wrw = _widths(t, sw)
    out = jnp.sum(~((dw <= wlw) & (dw >= -wrw)), axis=1)
    wheels_out = jnp.where(near, out, 0).astype(jnp.float64)
    # one output array: a host transfer costs more than these few numbers
    return jnp.concatenate([jnp.stack([s, d, rs, rd, wheels_out], axis=1), rays, curv], axis=1)


_queries = jax.jit(step_queries)


class FusedQueries:
    """The per-step track queries of a pia.track.Track for a few cars, one jitted call.

    `angles_rad` (K,) and `max_ray_m`: the rays; `ahead_m` (J,): the curvature look-ahead;
    `margin_m`: cars further inside both borders than this skip the wheel test (count 0).
    The tables are built once (device copies); each call is one dispatch."""

    def __init__(self, track, angles_rad, max_ray_m: float, ahead_m, margin_m: float):
        from pia.track.curves import PeriodicInterp

        widths = PeriodicInterp(track.s_m, (track.width_left_m, track.width_right_m),
                                track.length_m)  # fmt: skip
        rl, cor = track.raceline, track.corridor
        f64 = partial(jnp.asarray, dtype=jnp.float64)
        with x64():
            self.tables = _Tables(
                center=_curve(track.centerline), line=_curve(rl.curve),
                widths_xp=f64(widths.xp), width_left=f64(widths.fps[0]),
                width_right=f64(widths.fps[1]), width_period=f64(widths.period),
                map_xp=f64(np.r_[rl.center_s_m - rl.center_s_m[0], rl.center_period_m]),
                map_fp=f64(np.r_[rl.own_s_m, rl.own_s_m[0] + rl.length_m]),
                map_c0=f64(rl.center_s_m[0]), map_period=f64(rl.center_period_m),
                gate_s=f64(cor.gate_s_m),
                gates=f64(np.column_stack([cor.left_xy, cor.right_xy, cor.gate_normals])),
                angles=f64(angles_rad), max_ray=f64(max_ray_m), ahead=f64(ahead_m),
                margin=f64(margin_m),
            )  # fmt: skip

    @staticmethod
    def supports(track) -> bool:
        """Whether `track` has the tables these queries read (a pia.track.Track does)."""
        return all(hasattr(track, a) for a in ("centerline", "corridor", "width_left_m"))

    def __call__(self, x_m, y_m, yaw_rad, s_hint_m, wheel_body_m) -> StepQueries:
        """The queries of cars at (x, y, yaw) (N,), searched from their last s (N,), with
        wheels at `wheel_body_m` (P, 2) in the body frame (forward, left), m."""
        cars = np.stack([x_m, y_m, yaw_rad, s_hint_m]).astype(np.float64)
        n = cars.shape[1]
        with x64():
            out = _queries(self.tables, pad_cars(cars, axis=1), np.asarray(wheel_body_m, float))
            return self.unpack(np.asarray(out)[:n])

    def unpack(self, out: np.ndarray) -> StepQueries:
        """StepQueries from `step_queries`' packed rows (N, 5 + K + J)."""
        k = self.tables.angles.shape[0]
        s, d, rs, rd, wheels = out[:, :5].T
        return StepQueries(
            s, d, rs, rd, out[:, 5 : 5 + k], out[:, 5 + k :], wheels.astype(np.int64)
        )


def pad_cars(a: np.ndarray, axis: int = 0) -> np.ndarray:
    """`a` with its car axis padded to FUSED_MAX_CARS by repeating car 0.

    Always the same number of rows: one compiled program for every batch, so a car's
    numbers do not depend on how many cars share the call (XLA rounds a batch of 1 and a
    batch of 4 differently), and a vector env equals single envs."""
    n = a.shape[axis]
    if n > FUSED_MAX_CARS:
        raise ValueError(f"{n} cars: the fused queries take at most {FUSED_MAX_CARS}")
    first = np.take(a, [0], axis=axis)
    return np.concatenate([a, np.repeat(first, FUSED_MAX_CARS - n, axis=axis)], axis=axis)
