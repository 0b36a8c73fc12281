"""JIT-compiled Newton projection for the per-step queries (NumPy in, NumPy out).

The environment projects every car onto two curves every step; in NumPy that is many small
passes over memory, under `jax.jit` one fused loop. It mirrors `ClosedCurve.locate` (the
float64 reference used while building tracks), and a test checks that they agree. Arrays
are passed as arguments, never closed over, so a compilation is shared between tracks with
the same number of grid points.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np


def _wrap(a):
    return (a + jnp.pi) % (2.0 * jnp.pi) - jnp.pi


@partial(jax.jit, static_argnames=("iterations",))
def _locate(curve_xy, heading, kappa, length, pts, s0, iterations: int):
    """Frenet (s, offset) of pts (N, 2) on a uniform closed curve; see ClosedCurve.locate."""
    m = curve_xy.shape[0]
    ds = length / m

    def frame(s):
        u = jnp.mod(s, length) / ds
        i = jnp.floor(u).astype(jnp.int32)
        f = u - i
        i = jnp.mod(i, m)
        j = jnp.mod(i + 1, m)
        c = curve_xy[i] + f[:, None] * (curve_xy[j] - curve_xy[i])
        h = heading[i] + f * _wrap(heading[j] - heading[i])
        k = kappa[i] + f * (kappa[j] - kappa[i])
        return c, jnp.cos(h), jnp.sin(h), k

    def newton(_, s):
        c, tx, ty, k = frame(s)
        ex = pts[:, 0] - c[:, 0]
        ey = pts[:, 1] - c[:, 1]
        offset = tx * ey - ty * ex
        along = tx * ex + ty * ey
        metric = jnp.maximum(1.0 - k * offset, 0.2)
        return s + jnp.clip(along / metric, -30.0, 30.0)

    s = jax.lax.fori_loop(0, iterations, newton, s0)
    c, tx, ty, _ = frame(s)
    offset = tx * (pts[:, 1] - c[:, 1]) - ty * (pts[:, 0] - c[:, 0])
    s = jnp.mod(s, length)
    return jnp.where(s >= length, 0.0, s), offset


def device_arrays(curve) -> tuple:
    """float32 device copies of a curve's grid (cached on the immutable curve)."""
    cached = curve.__dict__.get("_device")
    if cached is None:
        cached = (
            jnp.asarray(curve.xy, dtype=jnp.float32),
            jnp.asarray(curve.heading_rad, dtype=jnp.float32),
            jnp.asarray(curve.curvature_1pm, dtype=jnp.float32),
            jnp.float32(curve.length_m),
        )
        object.__setattr__(curve, "_device", cached)
    return cached


SMALL_BATCH = 256  # below this many points NumPy (ClosedCurve.locate) beats a JAX dispatch


def locate(curve, pts: np.ndarray, s0: np.ndarray, iterations: int = 3):
    """Newton projection onto a ClosedCurve: the jitted kernel, or NumPy for small batches."""
    if pts.shape[0] <= SMALL_BATCH:
        return curve.locate(pts, s0, iterations=iterations)
    s, d = _locate(
        *device_arrays(curve),
        pts.astype(np.float32),
        s0.astype(np.float32),
        iterations,
    )
    return np.asarray(s, dtype=np.float64), np.asarray(d, dtype=np.float64)


@jax.jit
def _curvature_ahead(kappa, length, s, distances):
    m = kappa.shape[0]
    u = jnp.mod(s[:, None] + distances[None, :], length) * (m / length)  # (N, K)
    i = jnp.floor(u).astype(jnp.int32)
    f = u - i
    i = jnp.mod(i, m)
    return kappa[i] + f * (kappa[jnp.mod(i + 1, m)] - kappa[i])


def curvature_ahead(curve, s_m: np.ndarray, distances_m: np.ndarray) -> np.ndarray:
    """(N, K) curvature of a ClosedCurve at s (N,) + distances (K,), wrapping; the jitted
    twin of ClosedCurve.curvature_at (NumPy for small batches)."""
    if s_m.shape[0] <= SMALL_BATCH:
        return curve.curvature_at(s_m[:, None] + distances_m[None, :])
    _, _, kappa, length = device_arrays(curve)
    out = _curvature_ahead(kappa, length, s_m.astype(np.float32), distances_m.astype(np.float32))
    return np.asarray(out, dtype=np.float64)
