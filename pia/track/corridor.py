"""Border rays by walking the track corridor: exact ray/border intersections in O(quads
crossed), JIT-compiled.

The track between two borders is cut by "gates" (segments along the centerline normal from
the left to the right border) into quads. A ray starting inside quad k leaves it through
the left border chord, the right border chord (done: that is the hit) or a gate (continue
in the next or previous quad). Gates are placed so that each border chord stays within
`tolerance_m` of the border (chord length sqrt(8 R tol) for a border of radius R, at most
`max_gap_m`), so a 200 m ray along a straight crosses a handful of quads, not hundreds of
grid cells. A ray that reaches max_range_m stops there. At a self-crossing (Suzuka's
bridge) the walk stays on the ray's own level of the track.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, partial

import jax
import jax.numpy as jnp
import numpy as np

GATE_TOL_M = 5e-3  # ray origins closer to a gate are moved this far onto one side of it
FIRST_CALL_QUADS = 4  # ~90 % of rays end within 4 quads (alder, random cars)
QUADS_PER_CALL = 12  # quads walked per later call before the unfinished rays are compacted
SMALL_BATCH_RAYS = 0  # NumPy walk below this many rays (measured: JAX wins even for 1 car)
CHUNK_RAYS = 1 << 17  # rays walked together: large enough to amortise dispatch, cache-sized


@dataclass(frozen=True, eq=False)
class Corridor:
    """Gates along the track: their centerline arclength and border end points."""

    gate_s_m: np.ndarray
    """(G,) centerline arclength of each gate, increasing from 0."""
    left_xy: np.ndarray
    """(G, 2) left end of each gate (on the left border)."""
    right_xy: np.ndarray
    """(G, 2) right end of each gate."""
    length_m: float
    """Centerline length (the gate after the last is gate 0 again)."""

    @classmethod
    def build(
        cls,
        s_m: np.ndarray,
        left_xy: np.ndarray,
        right_xy: np.ndarray,
        curvature_1pm: np.ndarray,
        width_left_m: np.ndarray,
        width_right_m: np.ndarray,
        length_m: float,
        tolerance_m: float = 0.025,
        max_gap_m: float = 30.0,
    ) -> Corridor:
        """Gates on the centerline grid (M,) so that border chords deviate < tolerance_m."""
        # Border curvature: the left border of a curve with curvature k at offset w_l has
        # curvature k / (1 - k w_l) (and the right one k / (1 + k w_r)).
        k_left = np.abs(curvature_1pm / np.maximum(1.0 - curvature_1pm * width_left_m, 0.05))
        k_right = np.abs(curvature_1pm / np.maximum(1.0 + curvature_1pm * width_right_m, 0.05))
        k_border = np.maximum(np.maximum(k_left, k_right), 1e-9)
        allowed = np.minimum(np.sqrt(8.0 * tolerance_m / k_border), max_gap_m)  # (M,)
        ds = length_m / s_m.shape[0]
        m = s_m.shape[0]
        # A chord is allowed to be as long as the tightest point it spans permits.
        window = int(np.ceil(max_gap_m / ds)) + 1
        tight = np.minimum.reduce([np.roll(allowed, -j) for j in range(window)])
        gates = [0]
        i = 0
        while True:
            step = max(1, int(np.floor(tight[i] / ds)))
            i += step
            if i >= m:
                break
            gates.append(i)
        idx = np.asarray(gates)
        return cls(s_m[idx].copy(), left_xy[idx].copy(), right_xy[idx].copy(), float(length_m))

    @cached_property
    def gate_normals(self) -> np.ndarray:
        """(G, 2) unit normal of each gate line, pointing along the track (to the next gate)."""
        along = self.right_xy - self.left_xy
        normal = np.stack([-along[:, 1], along[:, 0]], axis=-1)
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
        mid = 0.5 * (self.left_xy + self.right_xy)
        ahead = np.roll(mid, -1, axis=0) - mid
        return normal * np.sign(np.sum(normal * ahead, axis=-1, keepdims=True))

    def start_quads(
        self,
        xy: np.ndarray,
        dx: np.ndarray,
        dy: np.ndarray,
        quad: np.ndarray,
        tol_m: float = GATE_TOL_M,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Start quad (N * K,) and origin (N * K, 2) of the K rays of each of N cars at xy
        (N, 2), directions dx, dy (N * K,), car-major; `quad` (N,) from the centerline s.

        Gates are straight lines between the borders' grid points, so an off-centre car near
        a gate can lie just across it, in the neighbouring quad: two passes of a side test
        find the quad that holds the car. The walk treats every gate hit as an exit, so the
        rays of a car closer than `tol_m` to a gate start `tol_m` from it, on the side each
        ray points into (a ray is then at most `tol_m` off; float32 positions of a few km
        resolve ~0.5 mm). Per car, then per ray only for the (rare) cars next to a gate."""
        g = self.gate_s_m.shape[0]
        n = xy.shape[0]
        k = dx.shape[0] // max(n, 1)
        normal = self.gate_normals
        q = np.asarray(quad, dtype=np.int64) % g

        def dist(p, gate):  # signed distance to the gate line, > 0 ahead of it
            return np.sum((p - self.left_xy[gate]) * normal[gate], axis=-1)

        for _ in range(2):
            q1 = (q + 1) % g
            q = np.where(dist(xy, q) < 0.0, (q - 1) % g, np.where(dist(xy, q1) >= 0.0, q1, q))
        quad_r = np.repeat(q, k)
        origin_r = np.repeat(np.asarray(xy, dtype=np.float64), k, axis=0)
        near_cars = (np.abs(dist(xy, q)) < tol_m) | (np.abs(dist(xy, (q + 1) % g)) < tol_m)
        if not near_cars.any():
            return quad_r, origin_r
        rays = (np.flatnonzero(near_cars)[:, None] * k + np.arange(k)[None]).reshape(-1)
        p, qr = origin_r[rays], quad_r[rays]
        for gate, next_gate in ((qr, False), ((qr + 1) % g, True)):
            d = dist(p, gate)
            near = np.abs(d) < tol_m
            forward = dx[rays] * normal[gate, 0] + dy[rays] * normal[gate, 1] >= 0.0
            shift = np.where(near, np.where(forward, tol_m, -tol_m) - d, 0.0)
            p = p + shift[:, None] * normal[gate]
            if next_gate:
                qr = np.where(near & forward, gate, qr)
            else:
                qr = np.where(near & ~forward, (gate - 1) % g, qr)
        origin_r[rays], quad_r[rays] = p, qr
        return quad_r, origin_r

    @cached_property
    def _device_gates(self) -> tuple[jax.Array, jax.Array]:
        """Gate ends as float32 device arrays, padded to a power of two so that tracks of
        similar size share a compilation."""
        g = self.gate_s_m.shape[0]
        size = 1 << int(np.ceil(np.log2(g)))
        left = np.zeros((size, 2), np.float32)
        right = np.zeros((size, 2), np.float32)
        left[:g] = self.left_xy
        right[:g] = self.right_xy
        return jnp.asarray(left), jnp.asarray(right)

    def ray_distances(
        self,
        xy: np.ndarray,
        s_m: np.ndarray,
        yaw_rad: np.ndarray,
        angles_rad: np.ndarray,
        max_range_m: float,
        max_quads: int = 256,
    ) -> np.ndarray:
        """(N, K) distance along yaw + angles (K,) from xy (N, 2) (at centerline s (N,)) to
        the first border, capped at max_range_m. Points must be on the track."""
        n = xy.shape[0]
        k = angles_rad.shape[0]
        quad = np.searchsorted(self.gate_s_m, np.mod(s_m, self.length_m), side="right") - 1
        theta = (yaw_rad[:, None] + angles_rad[None, :]).reshape(-1)
        dx, dy = np.cos(theta), np.sin(theta)
        quad, origin = self.start_quads(xy, dx, dy, quad)
        if n * k <= SMALL_BATCH_RAYS:
            out = walk_numpy(
                self.left_xy,
                self.right_xy,
                origin[:, 0],
                origin[:, 1],
                dx,
                dy,
                quad,
                max_range_m,
                max_quads,
            )
            return out.reshape(n, k)
        ox = origin[:, 0].astype(np.float32)
        oy = origin[:, 1].astype(np.float32)
        dx, dy = dx.astype(np.float32), dy.astype(np.float32)
        q = quad.astype(np.int32)
        t_in = np.zeros(n * k, dtype=np.float32)
        result = np.full(n * k, max_range_m, dtype=np.float32)
        g = self.gate_s_m.shape[0]
        left, right = self._device_gates
        for start in range(0, n * k, CHUNK_RAYS):
            stop = min(start + CHUNK_RAYS, n * k)
            self._walk_rays(
                np.arange(start, stop),
                left,
                right,
                g,
                ox,
                oy,
                dx,
                dy,
                q,
                t_in,
                result,
                max_range_m,
                max_quads,
            )
        return np.minimum(result, max_range_m).astype(np.float64).reshape(n, k)

    @staticmethod
    def _walk_rays(
        active, left, right, g, ox, oy, dx, dy, q, t_in, result, max_range_m, max_quads
    ) -> None:
        """Walk the rays `active` (indices), writing into q, t_in and result in place."""
        walked = 0
        # Most rays end within a few quads; the rest are compacted (padded to a power of
        # two, again to bound the number of compilations) and walked on.
        while active.size and walked < max_quads:
            quads = FIRST_CALL_QUADS if walked == 0 else QUADS_PER_CALL
            m = active.size
            pad = max(1 << int(np.ceil(np.log2(m))), 16)
            sel = np.r_[active, np.full(pad - m, active[0])]
            q_out, t_out, still, res = _walk(
                left,
                right,
                np.int32(g),
                ox[sel],
                oy[sel],
                dx[sel],
                dy[sel],
                q[sel],
                t_in[sel],
                np.float32(max_range_m),
                quads,
            )
            q_out, t_out, still, res = (np.asarray(a)[:m] for a in (q_out, t_out, still, res))
            result[active] = res
            q[active] = q_out
            t_in[active] = t_out
            active = active[still]
            walked += quads
        result[active] = t_in[active]  # walk budget spent: where the ray got to


def walk_numpy(left, right, ox, oy, dx, dy, quad, max_range_m, max_quads=256) -> np.ndarray:
    """NumPy float64 reference of the corridor walk (same steps as `_walk`), used for small
    batches, where JAX dispatch costs more than the work, and to test the kernel."""
    g = left.shape[0]
    n = ox.shape[0]
    result = np.full(n, float(max_range_m))
    t_in = np.zeros(n)
    q = quad.astype(np.int64).copy()
    active = np.arange(n)
    eps = 1e-4
    for _ in range(max_quads):
        if active.size == 0:
            break
        a = active
        qa, q1 = q[a], (q[a] + 1) % g
        args = (ox[a], oy[a], dx[a], dy[a])
        t_left = _hit(*args, left[qa, 0], left[qa, 1], left[q1, 0], left[q1, 1], np)
        t_right = _hit(*args, right[qa, 0], right[qa, 1], right[q1, 0], right[q1, 1], np)
        t_fwd = _hit(*args, left[q1, 0], left[q1, 1], right[q1, 0], right[q1, 1], np)
        t_back = _hit(*args, left[qa, 0], left[qa, 1], right[qa, 0], right[qa, 1], np)
        ti = t_in[a]
        t_border = np.minimum(
            np.where(t_left > ti - eps, t_left, np.inf),
            np.where(t_right > ti - eps, t_right, np.inf),
        )
        t_fwd = np.where(t_fwd > ti + eps, t_fwd, np.inf)
        t_back = np.where(t_back > ti + eps, t_back, np.inf)
        t_gate = np.minimum(t_fwd, t_back)
        t_exit = np.minimum(t_border, t_gate)
        lost = ~np.isfinite(t_exit)
        finished = (t_border <= t_gate) | lost | (t_exit >= max_range_m)
        result[a[finished]] = np.where(lost, ti, t_exit)[finished]
        go = ~finished
        q[a[go]] = np.where(t_fwd <= t_back, q1, (qa - 1) % g)[go]
        t_in[a[go]] = t_exit[go]
        active = a[go]
    result[active] = t_in[active]
    return np.minimum(result, max_range_m)


def _hit(ox, oy, dx, dy, ax, ay, bx, by, xp=jnp):
    """Ray parameter t where o + t d meets segment a-b, +inf if it does not (u outside)."""
    ex = bx - ax
    ey = by - ay
    den = dx * ey - dy * ex
    wx = ax - ox
    wy = ay - oy
    safe = xp.where(xp.abs(den) < 1e-12, 1e-12, den)
    t = (wx * ey - wy * ex) / safe
    u = (wx * dy - wy * dx) / safe
    ok = (xp.abs(den) >= 1e-12) & (u >= -1e-6) & (u <= 1.0 + 1e-6)
    return xp.where(ok, t, xp.inf)


def walk_quad(rays, q, q1, g, gate0, gate1, t_in, active, result, max_range):
    """One quad of the corridor walk (jnp), for the float32 kernel below and the fused
    float64 layer (pia/track/fused.py): rays (ox, oy, dx, dy) in quads q (next gate q1 of
    g), the quad's gates gate0 / gate1 as (left x, y, right x, y); the ray parameter where
    each active ray entered (t_in) and the results so far. Returns (q, t_in, still walking,
    result): a ray ends at a border, at max_range or at a numerical dead end (where it is)."""
    lx0, ly0, rx0, ry0 = gate0
    lx1, ly1, rx1, ry1 = gate1
    eps = 1e-4
    t_left = _hit(*rays, lx0, ly0, lx1, ly1)
    t_right = _hit(*rays, rx0, ry0, rx1, ry1)
    t_fwd = _hit(*rays, lx1, ly1, rx1, ry1)
    t_back = _hit(*rays, lx0, ly0, rx0, ry0)
    big = jnp.inf
    t_border = jnp.minimum(
        jnp.where(t_left > t_in - eps, t_left, big),
        jnp.where(t_right > t_in - eps, t_right, big),
    )
    t_fwd = jnp.where(t_fwd > t_in + eps, t_fwd, big)
    t_back = jnp.where(t_back > t_in + eps, t_back, big)
    t_gate = jnp.minimum(t_fwd, t_back)
    exit_border = t_border <= t_gate
    t_exit = jnp.minimum(t_border, t_gate)
    lost = ~jnp.isfinite(t_exit)  # numerical dead end: report where the ray is
    finished = active & (exit_border | lost | (t_exit >= max_range))
    result = jnp.where(finished, jnp.where(lost, t_in, t_exit), result)
    forward = t_fwd <= t_back
    go = active & ~finished
    q = jnp.where(go, jnp.where(forward, q1, jnp.mod(q - 1, g)), q)
    t_in = jnp.where(go, t_exit, t_in)
    return q, t_in, go, result


@partial(jax.jit, static_argnames=("max_quads",))
def _walk(left, right, g, ox, oy, dx, dy, quad, t_start, max_range, max_quads: int):
    """Walk every ray through at most max_quads quads: (quad, t, still walking, result)."""

    def cond(state):
        it, _, _, active, _ = state
        return (it < max_quads) & jnp.any(active)

    def body(state):
        it, q, t_in, active, result = state
        q1 = jnp.mod(q + 1, g)
        gate0 = (left[q, 0], left[q, 1], right[q, 0], right[q, 1])
        gate1 = (left[q1, 0], left[q1, 1], right[q1, 0], right[q1, 1])
        rays = (ox, oy, dx, dy)
        return it + 1, *walk_quad(rays, q, q1, g, gate0, gate1, t_in, active, result, max_range)

    state = (0, quad, t_start, jnp.ones_like(ox, dtype=bool), jnp.zeros_like(ox) + max_range)
    _, q, t_in, active, result = jax.lax.while_loop(cond, body, state)
    return q, t_in, active, jnp.minimum(result, max_range)
